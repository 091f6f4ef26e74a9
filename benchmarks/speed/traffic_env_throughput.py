"""Env steps per second of Traffic-v0 / TrafficVecEnv with learned traffic (one process, one torch thread).

Rates are given per second of this process's CPU time (one thread: what one free core gives) and per second of
wall time (what the shared machine gave while it ran; see the load average). An env step is one step of one ego (a
VecEnv step of ``n_envs`` slots counts ``n_envs``); every traffic vehicle of
every slot is driven by the PS-GAIL model in one batched forward pass per VecEnv step. Each configuration records the
mean number of traffic vehicles per ego (the target is at least 30). The ego sends zero actions. Also timed, for
reference on the same recordings: IDM and replay traffic.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/speed/traffic_env_throughput.py \
        --model benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip \
        --out benchmarks/results/traffic_env_throughput/throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from provenance import git, machine_info


def measure(scenes: list[Any], traffic: Any, n_envs: int, steps: int, horizon: int) -> dict[str, float]:
    from sb3_psgail.traffic import TrafficVecEnv

    env = TrafficVecEnv(scenes, traffic=traffic, n_envs=n_envs, horizon=horizon, seed=0,
                        terminate_on_collision=False, terminate_on_offroad=False)  # fmt: skip
    env.reset()
    actions = np.zeros((n_envs, 2), np.float32)
    for _ in range(20):  # warm-up: compiled kernels, torch's first calls
        env.step(actions)
    n_traffic = []
    best = best_cpu = np.inf
    for _ in range(3):  # the fastest of three repeats: the machine is shared
        start, start_cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            infos = env.step(actions)[3]
            n_traffic.append(np.mean([i["n_traffic"] for i in infos]))
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    return {
        "n_envs": n_envs,
        "vec_steps": steps,
        "env_steps_per_cpu_s": steps * n_envs / best_cpu,
        "env_steps_per_wall_s": steps * n_envs / best,
        "vec_steps_per_cpu_s": steps / best_cpu,
        "traffic_vehicles_per_ego_mean": float(np.mean(n_traffic)),
        "traffic_vehicles_per_ego_min": float(np.min(n_traffic)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip")
    p.add_argument("--out", default="benchmarks/results/traffic_env_throughput/throughput.json")
    p.add_argument("--steps", type=int, default=100, help="VecEnv steps per repeat")
    p.add_argument("--n-envs", default="1,16")
    args = p.parse_args()
    import torch as th

    th.set_num_threads(1)
    commit = git("rev-parse", "HEAD")  # at the start: the code that is timed
    from sb3_psgail.data.synthetic import synthetic_scenes
    from sb3_psgail.traffic import make_traffic

    scenes = synthetic_scenes()  # the default synthetic recording: 5 lanes, 40-60 vehicles around any ego
    learned = make_traffic(args.model)
    results = []
    for traffic_name, traffic in (("psgail", learned), ("idm", "idm"), ("replay", "replay")):
        for n in [int(v) for v in args.n_envs.split(",")]:
            r = {"traffic": traffic_name, **measure(scenes, traffic, n, args.steps, horizon=100)}
            print(json.dumps(r), flush=True)
            results.append(r)
    out = {
        "command": " ".join(["python", *sys.argv]),
        "git_commit": commit,
        "git_dirty": [ln for ln in git("status", "--porcelain").splitlines() if ln],
        "machine": machine_info(torch=th.__version__, torch_threads=th.get_num_threads()),
        "load_average_end": os.getloadavg(),
        "data": "synthetic_scenes() (the default SyntheticConfig)",
        "results": results,
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2))
    tmp.replace(path)


if __name__ == "__main__":
    main()
