"""Where and when do the drivers collide and leave the road on the synthetic long road with 100 agents?

The long-horizon benchmark's synthetic evaluation (generator seed 1, 2 km, 100 controlled of the vehicles present,
the others replaying the generated log, 20 s, 4 rollouts, seed 0), split by second of the rollout, by position along
the road, by the controlled vehicle's lane offset, and against the same vehicles in the log (``logged_*`` columns).

Run (repository root)::

    OMP_NUM_THREADS=1 python benchmarks/realism/synthetic_collisions.py \
        --models psgail=benchmarks/results/long_horizon_v4/models/psgail_seed0.zip --out /tmp/synthetic_collisions.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh


def breakdown(df: Any) -> dict[str, Any]:
    """Rates per second, per 250 m of road and in the log, of one evaluation's rows."""
    col = df["is_colliding"].to_numpy(bool)
    off = df["is_offroad"].to_numpy(bool)
    t = np.ceil(df["time_s"].to_numpy() - 1e-9).astype(int)
    x = df["x"].to_numpy()
    out: dict[str, Any] = {
        "collision_rate": float(col.mean()),
        "offroad_rate": float(off.mean()),
        "logged_collision_rate": float(df["logged_is_colliding"].to_numpy(bool).mean()),
        "logged_offroad_rate": float(df["logged_is_offroad"].to_numpy(bool).mean()),
        "colliding_also_in_log": float((col & df["logged_is_colliding"].to_numpy(bool)).sum() / max(col.sum(), 1)),
        "per_second": {
            "t_s": sorted(set(t.tolist())),
            "collision": [float(col[t == s].mean()) for s in sorted(set(t.tolist()))],
            "offroad": [float(off[t == s].mean()) for s in sorted(set(t.tolist()))],
        },
    }
    edges = np.arange(np.floor(x.min() / 250) * 250, x.max() + 250, 250)
    b = np.digitize(x, edges)
    out["per_250m"] = {
        "x_from_m": [float(edges[i - 1]) for i in sorted(set(b.tolist()))],
        "steps": [int((b == i).sum()) for i in sorted(set(b.tolist()))],
        "collision": [float(col[b == i].mean()) for i in sorted(set(b.tolist()))],
        "offroad": [float(off[b == i].mean()) for i in sorted(set(b.tolist()))],
    }
    dist = df["distance_to_nearest_object"].to_numpy()
    out["speed_of_colliding_mean"] = float(df["speed"].to_numpy()[col].mean()) if col.any() else None
    out["logged_speed_of_colliding_mean"] = float(df["logged_speed"].to_numpy()[col].mean()) if col.any() else None
    out["nearest_object_median_m"] = float(np.median(dist))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="", help="comma-separated name=model.zip (constant velocity and IDM always run)")
    p.add_argument("--out", required=True)
    args = p.parse_args()

    import torch as th

    from sb3_psgail.adversarial.checkpoint import load_model
    from sb3_psgail.evaluation import BASELINES, evaluate

    th.set_num_threads(1)
    val = lh.validation(with_synthetic=True)
    methods: dict[str, Any] = {"constant_velocity": BASELINES["constant_velocity"](), "idm_mobil": BASELINES["idm_mobil"]()}
    for item in [v for v in args.models.split(",") if v]:
        name, _, path = item.partition("=")
        methods[name] = load_model(path, device="cpu")  # the class the zip records
    result: dict[str, Any] = {"command": " ".join(sys.argv), "provenance": lh.provenance(), "results": {}}
    for name, m in methods.items():
        df = evaluate(m, None, n_controlled=100, n_rollouts=4, horizon=200, seed=0, simulator=val.synthetic, method=name)
        r = breakdown(df)
        result["results"][name] = r
        print(name, {k: v for k, v in r.items() if isinstance(v, float)}, flush=True)
    lh.write_json(Path(args.out), result)


if __name__ == "__main__":
    main()
