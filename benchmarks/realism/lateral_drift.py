"""Do the drivers drift sideways, and which way? The signed lateral error over the rollout, on every road.

Each model drives the held-out recordings of ``held_out_margins.py``'s default set, deterministically: the I-80
validation pairs at 20 s (the follower controlled), the five US-101 validation scenes at 5 s (every vehicle
controlled, 100 sampled windows) and, with ``--synthetic-seeds``, synthetic long roads the training never saw at
20 s with 100 agents. Once per second it reports the **signed lateral error**, the offset of the simulated position
from the logged one across the logged heading (positive: left of the log), its mean absolute value, and the fraction
of vehicles more than half a lane (1.8 m) to the side. A driver without a side bias has a signed mean near zero on
every road; a bias shows as a mean that grows with time in the same direction on every road.

Also per road: the mean turn rate of the simulated vehicles and of the log (rad/s, positive left), and the fraction
of collision onsets (a vehicle's first colliding step) where the vehicle is more than 1.8 m to the side of its log.

Run (repository root)::

    OMP_NUM_THREADS=1 python benchmarks/realism/lateral_drift.py --synthetic-seeds 2,3,4 \
        --models psgail_seed0=benchmarks/results/long_horizon_v6_recdisc4/models/psgail_seed0.zip \
        --out benchmarks/results/lateral_drift
    python benchmarks/realism/lateral_drift.py --out benchmarks/results/lateral_drift --table-only
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh
from us101_collision_events import onset_rows

#: half a lane: a vehicle this far to the side of its log has a wheel in the next lane. Units: m
SIDE_M = 1.8


def signed_lateral_error(df: pd.DataFrame) -> np.ndarray:
    """Offset of each simulated position from the logged one, across the logged heading (positive: to the left).

    :param df: rows of :func:`sb3_psgail.evaluation.evaluate` (``x``, ``y``, ``logged_x``, ``logged_y``,
        ``logged_heading``)
    :return: (num_rows,) signed lateral error. Units: m
    """
    dx = df["x"].to_numpy() - df["logged_x"].to_numpy()
    dy = df["y"].to_numpy() - df["logged_y"].to_numpy()
    h = df["logged_heading"].to_numpy()
    return -dx * np.sin(h) + dy * np.cos(h)


def drift(df: pd.DataFrame) -> dict[str, Any]:
    """Per second of the rollout: mean signed and absolute lateral error and the share beyond :data:`SIDE_M`;
    the mean turn rates; the share of collision onsets beyond :data:`SIDE_M`."""
    lat = signed_lateral_error(df)
    step = df["step"].to_numpy()
    marks = np.arange(10, int(step.max()) + 1, 10)
    onsets = onset_rows(df)
    onset_lat = signed_lateral_error(onsets) if len(onsets) else np.zeros(0)
    return {
        "t_s": [float(s) / 10 for s in marks],
        "signed_m": [float(lat[step == s].mean()) for s in marks],
        "abs_m": [float(np.abs(lat[step == s]).mean()) for s in marks],
        "beyond_half_lane": [float((np.abs(lat[step == s]) > SIDE_M).mean()) for s in marks],
        "turn_rate_mean": float(df["angular_speed"].mean()),
        "logged_turn_rate_mean": float(df["logged_angular_speed"].mean()),
        "collision_onsets": len(onsets),
        "onsets_beyond_half_lane": float((np.abs(onset_lat) > SIDE_M).mean()) if len(onsets) else float("nan"),
        "collision_rate": float(df["is_colliding"].mean()),
    }


def table(out: dict[str, Any]) -> str:
    """Markdown: per road, each method's signed / absolute lateral error at the last second and the onsets' share."""
    lines = [
        "| method | road | signed lateral error at the end [m] | mean \\|error\\| [m] | beyond half a lane | "
        "turn rate [mrad/s] (log) | collision onsets | of them beyond half a lane |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, roads in out["methods"].items():
        for road, r in roads.items():
            turn = f"{1e3 * r['turn_rate_mean']:+.2f} ({1e3 * r['logged_turn_rate_mean']:+.2f})"
            lines.append(
                f"| {name} | {road} ({r['t_s'][-1]:g} s) | {r['signed_m'][-1]:+.2f} | {r['abs_m'][-1]:.2f} | "
                f"{r['beyond_half_lane'][-1]:.3f} | {turn} | {r['collision_onsets']} | {r['onsets_beyond_half_lane']:.2f} |"
            )
    lines += ["", f"Command: `{out['command']}`"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="", help="NAME=ZIP,... (constant velocity and IDM + MOBIL always run)")
    p.add_argument("--synthetic-seeds", default="", help="generator seeds of synthetic long roads, e.g. 2,3,4")
    p.add_argument("--synthetic-rollouts", type=int, default=8, help="windows of 100 agents per synthetic road")
    lh.add_output_args(p, "drift.json")
    args = p.parse_args(argv)
    if lh.rewrite_table(args, "drift.json", table):
        return
    if args.synthetic_rollouts < 1:
        p.error(f"--synthetic-rollouts must be >= 1, got {args.synthetic_rollouts}")

    import torch as th

    from sb3_psgail.evaluation import BASELINES, evaluate
    from sb3_psgail.sim.simulator import Simulator

    th.set_num_threads(1)
    models = lh.parse_models([m for m in args.models.split(",") if m])
    methods: dict[str, Any] = {"constant_velocity": BASELINES["constant_velocity"](), "idm_mobil": BASELINES["idm_mobil"]()}
    methods.update({name: cls.load(path, device="cpu") for name, (cls, path) in models.items()})
    val = lh.validation(False)
    seeds = [int(k) for k in args.synthetic_seeds.split(",") if k.strip()]
    synth = Simulator([s for k in seeds for s in lh.load_synthetic(k)]) if seeds else None
    out: dict[str, Any] = {"command": " ".join(["python", *sys.argv]), "provenance": lh.provenance(), "methods": {}}
    for name, m in methods.items():
        t0 = time.perf_counter()
        runs = {
            "i80": evaluate(m, None, instances=lh.i80_instances(val.i80, 200), horizon=200, simulator=val.i80),
            "us101": evaluate(m, None, n_controlled="all", n_rollouts=100, horizon=50, seed=0, simulator=val.us101),
        }
        if synth is not None:
            runs["synthetic"] = evaluate(
                m,
                None,
                n_controlled=100,
                n_rollouts=args.synthetic_rollouts * len(seeds),
                horizon=200,
                seed=0,
                simulator=synth,
            )
        out["methods"][name] = {road: drift(df) for road, df in runs.items()}
        ends = {road: round(r["signed_m"][-1], 3) for road, r in out["methods"][name].items()}
        print(name, f"{time.perf_counter() - t0:.0f} s", "signed lateral error at the end", ends, flush=True)
    lh.write_json(args.out / "drift.json", out)
    (args.out / "table.md").write_text(table(out))


if __name__ == "__main__":
    main()
