"""Where do learned traffic's collisions come from? Traffic collision rates by the vehicle's steps under the traffic.

The sanity row of ``ego_traffic_table.py`` (the ego replays its own log, every other vehicle is driven by the
traffic) counts every colliding traffic vehicle-step. This splits those steps by how long the vehicle has been driven
by the traffic in the episode (1 = its first step) and by whether it was present at the episode's start or entered
later, for log replay and each learned traffic, on the same episodes (same split, horizon, priming and seed as the
sanity row).

Run (repository root)::

    OMP_NUM_THREADS=1 python benchmarks/realism/traffic_collision_age.py \
        --models psgail=benchmarks/results/long_horizon_v4/models/psgail_seed0.zip --out /tmp/age.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh
from ego_traffic_table import evaluation_env, split

#: the age buckets (steps driven by the traffic), upper bounds inclusive
BUCKETS = (1, 2, 5, 10, 20, 40)


def bucket_of(age: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(BUCKETS), age, side="left")


def collision_by_age(scenes: list[Any], traffic: Any, args: argparse.Namespace, simulator: Any) -> dict[str, Any]:
    """Colliding and total traffic vehicle-steps per age bucket, for vehicles present at the start and entering."""
    env = evaluation_env(scenes, traffic, args, True, simulator)  # the sanity row's episodes
    env.reset()
    n = args.n_envs
    shape = (2, len(BUCKETS) + 1)  # (present at the start, entered later) x bucket
    steps, colliding = np.zeros(shape), np.zeros(shape)
    actions = np.zeros((n, 2), np.float32)

    def fresh() -> tuple[np.ndarray, np.ndarray]:
        st = env.current_state()
        return np.zeros(st.num_vehicles, dtype=np.int64), st.present.copy()

    age, initial = fresh()
    for _ in range(args.eval_rounds * args.horizon):  # fixed horizon: every slot ends at the same step
        _, _, dones, _ = env.step(actions)
        if dones.all():
            age, initial = fresh()
            continue
        st = env.current_state()
        idx = env._traffic_idx
        age[~st.present] = 0
        age[idx] += 1
        col = env._colliding[n:]
        kind = np.where(initial[idx], 0, 1)
        b = bucket_of(age[idx])
        np.add.at(steps, (kind, b), 1)
        np.add.at(colliding, (kind, b), col)
    labels = [f"<= {b}" for b in BUCKETS] + [f"> {BUCKETS[-1]}"]
    out: dict[str, Any] = {"buckets": labels}
    for k, name in enumerate(("present_at_start", "entered")):
        out[name] = {
            "steps": steps[k].tolist(),
            "colliding_steps": colliding[k].tolist(),
            "rate": (colliding[k] / np.maximum(steps[k], 1)).tolist(),
        }
    out["total_rate"] = float(colliding.sum() / max(steps.sum(), 1))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="../shared/data/ngsim_us101_commonroad")
    p.add_argument("--models", required=True, help="comma-separated name=model.zip traffic models")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--prime-steps", type=int, default=5)
    p.add_argument("--eval-rounds", type=int, default=8)
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument("--out", required=True)
    args = p.parse_args()

    import torch as th

    from sb3_psgail.sim.simulator import Simulator
    from sb3_psgail.traffic import make_traffic

    th.set_num_threads(1)
    _, val = split(args.data)
    sim = Simulator(val)
    traffics = {"replay": "replay"}
    for item in [v for v in args.models.split(",") if v]:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"--models: expected name=path.zip, got {item!r}")
        traffics[name] = path
    result: dict[str, Any] = {
        "command": " ".join(sys.argv),
        "settings": {k: v for k, v in vars(args).items() if k != "models"},
        "traffic_models": traffics,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "results": {},
    }
    for name, spec in traffics.items():
        r = collision_by_age(val, make_traffic(spec), args, sim)
        result["results"][name] = r
        print(name, f"total {r['total_rate']:.4f}", "start", np.round(r["present_at_start"]["rate"], 4).tolist(),
              "entered", np.round(r["entered"]["rate"], 4).tolist(), flush=True)  # fmt: skip
    result["load_average_end"] = os.getloadavg()
    lh.write_json(Path(args.out), result)


if __name__ == "__main__":
    main()
