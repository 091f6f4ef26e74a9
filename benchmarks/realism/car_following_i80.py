"""20 s car following on the NGSIM I-80 leader-follower pairs: the standard table for saved models and the baselines.

Protocol (:func:`sb3_psgail.evaluation.long_horizon.evaluate_car_following`): each pair's follower controlled from
0.5 s after its first frame, its leader replaying, 20 s, deterministic. Writes ``car_following_i80.json`` (the table,
the rates and diagnostics at 5 / 10 / 20 s, provenance), ``over_time.csv`` and ``fig2_over_time.png`` to
``--output``.

    nice -n 10 env OMP_NUM_THREADS=1 python benchmarks/realism/car_following_i80.py \\
        --models benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip \\
                 benchmarks/results/reproduce_small_v2_full/models/gail_seed0.zip \\
        --output benchmarks/results/car_following_i80_v0
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ for provenance
from provenance import git, machine_info

from sb3_psgail.cli.evaluation_commands import load_method
from sb3_psgail.data import load_scenes
from sb3_psgail.evaluation import car_following_summary, evaluate_car_following, rates_over_time
from sb3_psgail.sim.simulator import Simulator

DEFAULT_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_i80_pairs"
#: diagnostics reported at 5 / 10 / 20 s
AT_COLUMNS = (
    "speed_error_mean", "speed_error_rms", "collision_rate", "offroad_rate", "lane_offset_error_rms",
    "gap_to_leader_median", "logged_gap_to_leader_median",
)  # fmt: skip


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="*", default=[], help="saved model zips (PSGAIL / GAIL)")
    parser.add_argument("--baselines", nargs="*", default=["constant_velocity", "idm_mobil"], help="baselines by name")
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="folder of the pair files")
    parser.add_argument("--horizon-s", type=float, default=20.0)
    parser.add_argument("--output", default="benchmarks/results/car_following_i80_v0")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    t0, cpu0 = time.perf_counter(), time.process_time()
    commit, dirty = git("rev-parse", "HEAD"), bool(git("status", "--porcelain", "--untracked-files=no"))  # at the start
    scenes = load_scenes(args.data, ignore_unknown=True)
    sim = Simulator(scenes)
    table, at, over, walls = {}, {}, [], {}
    for spec in [*args.models, *args.baselines]:
        method, name = load_method(spec)
        label = Path(spec).stem if spec.endswith(".zip") else name
        t = time.perf_counter()
        df = evaluate_car_following(method, simulator=sim, horizon_s=args.horizon_s, method=label)
        walls[label] = time.perf_counter() - t
        table[label] = car_following_summary(df, (5.0, 10.0, args.horizon_s))
        ot = rates_over_time(df)
        over.append(ot)
        pick = ot.set_index("time_s").loc[[5.0, 10.0, args.horizon_s], list(AT_COLUMNS)]
        at[label] = {f"{h:g}s": row.to_dict() for h, row in pick.iterrows()}
        print(label, {k: round(v, 3) for k, v in table[label].items()}, flush=True)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    every = pd.concat(over, ignore_index=True)
    every.to_csv(out / "over_time.csv", index=False)
    try:
        from sb3_psgail.evaluation import plot_rates_over_time

        plot_rates_over_time(every, out / "fig2_over_time.png", title="20 s car following on the I-80 pairs")
    except ImportError as err:
        print(f"no figure ({err})")
    print(pd.DataFrame(table).T.round(3).to_string())
    payload = {
        "command": "python " + " ".join([sys.argv[0], *(argv if argv is not None else sys.argv[1:])]),
        "commit": commit,
        "dirty": dirty,
        "machine": machine_info(torch=torch.__version__, torch_threads=torch.get_num_threads(), pandas=pd.__version__),
        "args": vars(args),
        "data": {"folder": args.data, "n_pairs": len(scenes), "files": sorted(s.scene_id for s in scenes)},
        "wall_s": {**walls, "total": time.perf_counter() - t0},
        "cpu_s_total": time.process_time() - cpu0,  # this process's CPU time: the wall time depends on the load
        "table": table,
        "at": at,
    }
    (out / "car_following_i80.json").write_text(json.dumps(payload, indent=2))
    print(f"wrote {out / 'car_following_i80.json'}")
    return payload


if __name__ == "__main__":
    main()
