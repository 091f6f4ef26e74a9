"""The paper's Fig. 3 design on synthetic long roads: RMSE and emergent rates at 20 s against 1 / 10 / 50 / 100
controlled vehicles, for saved models and the baselines (constant velocity, IDM + MOBIL).

The road is the synthetic generator's :meth:`~sb3_psgail.data.synthetic.SyntheticConfig.large` preset (five lanes
and an on-ramp whose merge makes stop-and-go), lengthened to ``--road-length`` and ``--duration``. Every method is
swept with :func:`sb3_psgail.evaluation.long_horizon.n_controlled_sweep` on one simulator and one seed, so all see the
same instances. Writes ``fig3_long_roads.json`` (tables + provenance), ``fig3_long_roads.csv`` and
``fig3_long_roads.png`` to ``--output``.

    nice -n 10 env OMP_NUM_THREADS=1 python benchmarks/realism/fig3_long_roads.py \\
        --models benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip \\
                 benchmarks/results/reproduce_small_v2_full/models/gail_seed0.zip \\
        --output benchmarks/results/fig3_long_roads_v0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ for provenance
from provenance import git, machine_info

from sb3_psgail.cli.evaluation_commands import load_method
from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes
from sb3_psgail.evaluation.long_horizon import n_controlled_sweep
from sb3_psgail.sim.simulator import Simulator


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="*", default=[], help="saved model zips (PSGAIL / GAIL)")
    parser.add_argument("--baselines", nargs="*", default=["constant_velocity", "idm_mobil"], help="baselines by name")
    parser.add_argument("--n-controlled", nargs="+", type=int, default=[1, 10, 50, 100])
    parser.add_argument("--horizon-s", type=float, default=20.0)
    parser.add_argument("--n-trajectories", type=int, default=100, help="about this many trajectories per count")
    parser.add_argument("--min-rollouts", type=int, default=2, help="the fewest instances per count")
    parser.add_argument("--road-length", type=float, default=2000.0, help="m")
    parser.add_argument("--duration", type=float, default=90.0, help="s")
    parser.add_argument("--data-seed", type=int, default=0, help="seed of the synthetic traffic")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampled instances")
    parser.add_argument("--output", default="benchmarks/results/fig3_long_roads_v0")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    t0, cpu0 = time.perf_counter(), time.process_time()
    commit, dirty = git("rev-parse", "HEAD"), bool(git("status", "--porcelain", "--untracked-files=no"))  # at the start
    config = SyntheticConfig.large(road_length=args.road_length, duration=args.duration, seed=args.data_seed)
    with tempfile.TemporaryDirectory(prefix="fig3_long_roads_") as tmp:
        scenes = synthetic_scenes(config, cache_dir=tmp)
    sim = Simulator(scenes)
    horizon = round(args.horizon_s / sim.dt)
    data_s = time.perf_counter() - t0
    speed = np.where(scenes[0].present, scenes[0].speed, np.nan)
    data = {
        "generator": "SyntheticConfig.large",
        "config": {k: v for k, v in dataclasses.asdict(config).items() if not isinstance(v, dict)},
        "num_vehicles": int(scenes[0].num_vehicles),
        "num_frames": int(scenes[0].num_frames),
        "max_vehicles_in_a_window": sim.max_window_count(horizon, 5),
        "mean_speed_m_s": float(np.nanmean(speed)),
        "speed_p10_p90_m_s": [float(v) for v in np.nanpercentile(speed, [10, 90])],
        "generate_s": data_s,
    }
    print(
        f"road: {data['num_vehicles']} vehicles, {data['num_frames']} frames, up to {data['max_vehicles_in_a_window']} "
        f"in a {args.horizon_s:g} s window; mean speed {data['mean_speed_m_s']:.1f} m/s ({data_s:.0f} s)",
        flush=True,
    )
    methods = [load_method(m) for m in args.models] + [load_method(b) for b in args.baselines]
    tables, walls = [], {}
    for (method, name), spec in zip(methods, [*args.models, *args.baselines], strict=True):
        label = Path(spec).stem if spec.endswith(".zip") else name
        t = time.perf_counter()
        table = n_controlled_sweep(
            method, None, args.n_controlled, horizon_s=args.horizon_s, n_trajectories=args.n_trajectories,
            min_rollouts=args.min_rollouts, simulator=sim, method=label, seed=args.seed,
        )  # fmt: skip
        walls[label] = time.perf_counter() - t
        tables.append(table)
        print(table.round(3).to_string(index=False), f"\n({walls[label]:.0f} s)", flush=True)
    every = pd.concat(tables, ignore_index=True)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    every.to_csv(out / "fig3_long_roads.csv", index=False)
    try:
        from sb3_psgail.evaluation.plots import plot_n_controlled_sweep

        plot_n_controlled_sweep(
            every, out / "fig3_long_roads.png",
            title=f"Synthetic {args.road_length / 1000:g} km road with an on-ramp: RMSE and rates at {args.horizon_s:g} s",
        )  # fmt: skip
    except ImportError as err:
        print(f"no figure ({err})")
    payload = {
        "command": "python " + " ".join([sys.argv[0], *(argv if argv is not None else sys.argv[1:])]),
        "commit": commit,
        "dirty": dirty,
        "machine": machine_info(torch=torch.__version__, torch_threads=torch.get_num_threads(), pandas=pd.__version__),
        "args": vars(args),
        "data": data,
        "wall_s": {**walls, "total": time.perf_counter() - t0},
        "cpu_s_total": time.process_time() - cpu0,  # this process's CPU time: the wall time depends on the load
        "results": every.to_dict(orient="records"),
    }
    (out / "fig3_long_roads.json").write_text(json.dumps(payload, indent=2))
    print(f"wrote {out / 'fig3_long_roads.json'} ({payload['wall_s']['total']:.0f} s)")
    return payload


if __name__ == "__main__":
    main()
