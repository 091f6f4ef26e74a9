"""Ray env throughput: env steps per second of RayDrivingVecEnv with 1 and 2 workers against the in-process DrivingVecEnv.

Measures, on the scene ``make_straight_road_scene(150, 400, num_lanes=5)`` driven by uniform random actions:

- vec-env steps/s (one step = every slot) at 20, 100, 400 and 1000 slots, for two packings: 10 agents per scene
  (2x10 ... 100x10) and up to 100 agents per scene (1x20, 1x100, 4x100, 10x100), each for the in-process
  DrivingVecEnv and for RayDrivingVecEnv with 1 and 2 workers (a worker packs its own share of the slots, so with 2
  workers 1x100 becomes 1x50 per worker);
- the round-trip overhead: time per step of a 2-slot env (one instance of 2 agents), Ray (1 worker) minus in-process.

Every figure is the best of ``--repeats`` runs of ``--steps`` steps (the machine is shared; the median is recorded beside
it), the load average is recorded at start and end, and the in-process and Ray runs of one configuration are
interleaved so that a change in the background load hits them alike. Ray is started once (``num_cpus`` = the CPUs
usable), so neither its start nor the actors' start is in the step times; the actors' start is recorded apart. The
actors of the envs of one slot count are alive together, so each reserves ``num_cpus / sum(workers)`` CPUs; only one
env steps at a time.

Ray runs its workers at niceness 15 by default: on a machine that other people load, they then get much less CPU
than the in-process env; ``--worker-niceness default 0`` (the default) measures both, in one Ray session each.

Usage::

    python benchmarks/ray_throughput.py                       # writes benchmarks/results/ray_throughput.json
    python benchmarks/ray_throughput.py --steps 30 --repeats 3
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread per process: the comparison is of processes, not of BLAS threads

import argparse
import importlib.metadata
import json
import logging
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from provenance import git, machine_info
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.envs.ray_env import RayDrivingVecEnv
from sb3_psgail.envs.vec_env import DrivingVecEnv

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "ray_throughput.json"


def one_run(env: Any, actions: np.ndarray) -> tuple[float, float]:
    """Steps/s and driver CPU seconds per step of one run over ``actions`` (steps, n_slots, 2).

    Each run starts from a reset and a few warm-up steps, so every run covers the same part of the episode.
    """
    env.reset()
    for a in actions[:3]:
        env.step(a)
    wall, cpu = time.perf_counter(), time.process_time()
    for a in actions:
        env.step(a)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return len(actions) / wall, cpu / len(actions)


def time_envs(envs: dict[str, Any], actions: np.ndarray, repeats: int) -> dict[str, dict[str, float]]:
    """Best and median steps/s of each env over ``repeats`` runs, the envs' runs interleaved."""
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in envs}
    for _ in range(repeats):
        for name, env in envs.items():
            runs[name].append(one_run(env, actions))
    out = {}
    for name, rr in runs.items():
        rates = [r for r, _ in rr]
        out[name] = {
            "steps_per_s_best": float(max(rates)),
            "steps_per_s_median": float(np.median(rates)),
            "driver_cpu_ms_per_step_median": float(np.median([c for _, c in rr]) * 1e3),  # Units: ms
        }
    return out


def measure(args: argparse.Namespace, niceness: str) -> dict[str, Any]:
    """Every configuration under one Ray session whose workers run at ``niceness`` ("default": Ray's own, 15)."""
    import ray

    if niceness == "default":
        os.environ.pop("RAY_worker_niceness", None)
    else:
        os.environ["RAY_worker_niceness"] = niceness  # read by the raylet this ray.init starts
    num_cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    ray.init(num_cpus=max(num_cpus, max(args.workers)), include_dashboard=False, logging_level=logging.ERROR)
    # the envs of one slot count live side by side (their runs are interleaved) but only one steps at a time
    per_worker = num_cpus / sum(args.workers)
    scene = make_straight_road_scene(150, 400, num_lanes=5)
    rng = np.random.default_rng(0)
    results: list[dict[str, Any]] = []
    print(f"worker niceness {niceness}", flush=True)
    for n_slots in args.slots:
        actions = rng.uniform(-1.0, 1.0, (args.steps, n_slots, 2)).astype(np.float32)
        envs: dict[str, Any] = {"in_process": DrivingVecEnv([scene], n_slots=n_slots, seed=0)}
        start_s: dict[str, float] = {}
        for w in args.workers:
            t0 = time.perf_counter()
            envs[f"ray_{w}"] = RayDrivingVecEnv([scene], n_slots=n_slots, n_workers=w, seed=0, num_cpus_per_worker=per_worker)
            start_s[f"ray_{w}"] = time.perf_counter() - t0
        try:
            for k in args.agents_per_scene:
                for env in envs.values():
                    env.set_agents_per_scene(min(k, n_slots))
                row: dict[str, Any] = {"n_slots": n_slots, "agents_per_scene": min(k, n_slots)}
                row["layout"] = f"{-(-n_slots // min(k, n_slots))}x{min(k, n_slots)}"
                row.update(time_envs(envs, actions, args.repeats))
                for name in envs:
                    row[name]["agent_steps_per_s_best"] = row[name]["steps_per_s_best"] * n_slots
                    if name != "in_process":
                        row[name]["actor_start_s"] = start_s[name]  # Units: s
                        row[name]["slots_per_worker"] = n_slots / int(name.split("_")[1])
                        row[name]["speedup_vs_in_process"] = (
                            row[name]["steps_per_s_best"] / row["in_process"]["steps_per_s_best"]
                        )
                results.append(row)
                print(
                    f"{n_slots:4d} slots {row['layout']:>6}: "
                    + "  ".join(f"{name} {row[name]['steps_per_s_best']:7.1f} steps/s" for name in envs),
                    flush=True,
                )
        finally:
            for env in envs.values():
                env.close()

    # round-trip overhead: a 2-slot env does almost no simulation, so the difference is the Ray round trip
    tiny_actions = rng.uniform(-1.0, 1.0, (args.overhead_steps, 2, 2)).astype(np.float32)
    tiny_in = DrivingVecEnv([scene], n_slots=2, agents_per_scene=2, seed=0)
    tiny_ray = RayDrivingVecEnv([scene], n_slots=2, agents_per_scene=2, n_workers=1, seed=0, num_cpus_per_worker=per_worker)
    try:
        timed = time_envs({"in_process": tiny_in, "ray": tiny_ray}, tiny_actions, args.repeats)
    finally:
        tiny_ray.close()
    overhead = {
        "n_slots": 2,
        "in_process_ms_per_step_best": 1e3 / timed["in_process"]["steps_per_s_best"],
        "ray_1_worker_ms_per_step_best": 1e3 / timed["ray"]["steps_per_s_best"],
        "round_trip_overhead_ms_per_step": 1e3 / timed["ray"]["steps_per_s_best"]
        - 1e3 / timed["in_process"]["steps_per_s_best"],
        "ray_driver_cpu_ms_per_step_median": timed["ray"]["driver_cpu_ms_per_step_median"],
    }
    print(f"2 slots: in-process {overhead['in_process_ms_per_step_best']:.2f} ms/step, "
          f"Ray {overhead['ray_1_worker_ms_per_step_best']:.2f} ms/step", flush=True)  # fmt: skip
    ray.shutdown()

    # where Ray pays off: the fewest slots per worker at which a Ray env beats the in-process one
    pays_off: dict[str, Any] = {}
    for k in args.agents_per_scene:
        for w in args.workers:
            rows = [r for r in results if r["agents_per_scene"] == min(k, r["n_slots"])]
            wins = [r[f"ray_{w}"]["slots_per_worker"] for r in rows if r[f"ray_{w}"]["speedup_vs_in_process"] > 1.0]
            pays_off[f"{k}_agents_per_scene_ray_{w}"] = {
                "speedup_by_slots": {str(r["n_slots"]): round(r[f"ray_{w}"]["speedup_vs_in_process"], 3) for r in rows},
                "min_slots_per_worker_faster_than_in_process": min(wins) if wins else None,
            }
    return {"worker_niceness": niceness, "results": results, "round_trip_overhead": overhead, "ray_pays_off": pays_off}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--slots", type=int, nargs="+", default=[20, 100, 400, 1000])
    parser.add_argument("--agents-per-scene", type=int, nargs="+", default=[10, 100])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--overhead-steps", type=int, default=300)
    parser.add_argument(
        "--worker-niceness",
        nargs="+",
        default=["default", "0"],
        help="niceness of the Ray workers, one session each: 'default' (Ray's 15) and/or an integer",
    )
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()

    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    load_start = os.getloadavg()
    sessions = [measure(args, n) for n in args.worker_niceness]
    report = {
        "command": " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]),
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty_files": [ln for ln in git("status", "--porcelain").splitlines() if "sb3_psgail/" in ln],
        "started": started,
        "machine": {
            **machine_info(ray=importlib.metadata.version("ray")),
            "load_average_at_start": load_start,
            "load_average_at_end": os.getloadavg(),
        },
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "scene": "make_straight_road_scene(150, 400, num_lanes=5), horizon 200, prime_steps 5",
        "sessions": sessions,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
