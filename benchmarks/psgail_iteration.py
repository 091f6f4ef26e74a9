"""Seconds per PS-GAIL iteration at the paper's batch (10 000 pairs: rollout + 40 critic epochs + TRPO), with breakdown.

Target (issue 4): at most 10 s per iteration on this 2-core machine, so the paper's 1 200 iterations fit in under
4 hours (the original took 1-2 days).

Run: ``python benchmarks/psgail_iteration.py [--iterations 3] [--threads 2] [--out benchmarks/results/psgail_iteration.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

from provenance import git, machine_info
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.data.demonstrations import extract_demonstrations
from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes
from sb3_psgail.envs import DrivingVecEnv


class Timer:
    """Accumulates wall and CPU seconds of wrapped calls."""

    def __init__(self) -> None:
        self.wall: dict[str, list[float]] = {}
        self.cpu: dict[str, list[float]] = {}

    def wrap(self, name: str, fn):  # type: ignore[no-untyped-def]
        def timed(*args, **kwargs):  # type: ignore[no-untyped-def]
            w, c = time.perf_counter(), time.process_time()
            out = fn(*args, **kwargs)
            self.wall.setdefault(name, []).append(time.perf_counter() - w)
            self.cpu.setdefault(name, []).append(time.process_time() - c)
            return out

        return timed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations (after one warm-up)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--n-slots", type=int, default=100)
    parser.add_argument("--n-steps", type=int, default=100)
    parser.add_argument("--agents-per-scene", type=int, default=10)
    parser.add_argument("--out", default="benchmarks/results/psgail_iteration.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    scenes = synthetic_scenes(SyntheticConfig.large())
    env = DrivingVecEnv(scenes, n_slots=args.n_slots, agents_per_scene=args.agents_per_scene, horizon=200, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=args.n_steps, batch_size=1000, seed=0, device="cpu")
    timer = Timer()
    model.collect_rollouts = timer.wrap("rollout", model.collect_rollouts)  # type: ignore[method-assign]
    assert model.critic_trainer is not None
    model.critic_trainer.train = timer.wrap("critic_40_epochs", model.critic_trainer.train)  # type: ignore[method-assign]
    model.train = timer.wrap("train_total", model.train)  # type: ignore[method-assign]
    batch = args.n_slots * args.n_steps
    model.learn(batch)  # warm-up iteration (lazy torch init, first projections)
    timer.wall.clear()
    timer.cpu.clear()
    t0 = time.perf_counter()
    model.learn(batch * args.iterations, reset_num_timesteps=False)
    total = (time.perf_counter() - t0) / args.iterations

    def best(d: dict[str, list[float]], k: str) -> float:
        return float(np.min(d[k]))

    def mean(d: dict[str, list[float]], k: str) -> float:
        return float(np.mean(d[k]))

    breakdown = {
        "rollout_s": mean(timer.wall, "rollout"),
        "critic_s": mean(timer.wall, "critic_40_epochs"),
        "trpo_and_value_fit_s": mean(timer.wall, "train_total") - mean(timer.wall, "critic_40_epochs"),
    }
    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "machine": {**machine_info(torch=th.__version__), "load_average_at_end": os.getloadavg()},
        "torch_threads": args.threads,
        "batch_pairs": batch,
        "layout": f"{args.n_slots // args.agents_per_scene} scenes x {args.agents_per_scene} agents",
        "seconds_per_iteration": total,
        "breakdown_mean_s": breakdown,
        "best_s": {k: best(timer.wall, k) for k in timer.wall},
        "cpu_s_mean": {k: mean(timer.cpu, k) for k in timer.cpu},
        "target_s": 10.0,
        "hours_for_1200_iterations": total * 1200 / 3600,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    verdict = "meets" if total <= 10.0 else "misses"
    hours = result["hours_for_1200_iterations"]
    print(f"{total:.2f} s per iteration of {batch} pairs: {verdict} the 10 s target ({hours:.1f} h for 1 200 iterations)")


if __name__ == "__main__":
    main()
