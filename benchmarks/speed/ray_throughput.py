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
``--subproc`` measures ``SubprocDrivingVecEnv`` with the same worker counts beside them.

Old code against new (issue 10: infos sent as columns): ``--baseline REF`` exports the package of the git commit
``REF`` to a temporary folder and measures it and the working tree's package in child processes (``PYTHONPATH``
points each child, its Ray workers and its worker processes at one copy; each child records which copy its driver and
a Ray worker imported), alternating old and new for ``--rounds`` rounds so that a change of the background load hits
both; each figure is the best over the rounds. The per-step cost of what a worker sends (pickling and unpickling one
step of 1 000 slots as the old list of info dicts and as the new columns) is measured in the parent.

Usage::

    python benchmarks/speed/ray_throughput.py                       # writes benchmarks/results/ray_throughput/
    python benchmarks/speed/ray_throughput.py --steps 30 --repeats 3
    python benchmarks/speed/ray_throughput.py --baseline dfc04fd --subproc --worker-niceness 0 \
        --output benchmarks/results/ray_throughput/ray_throughput_columns.json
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
import pickle
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.envs.infos import StepBatch
from sb3_psgail.envs.ray_env import RayDrivingVecEnv
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv
from sb3_psgail.envs.vec_env import DrivingVecEnv

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "ray_throughput" / "ray_throughput.json"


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
            if args.subproc:
                t0 = time.perf_counter()
                envs[f"subproc_{w}"] = SubprocDrivingVecEnv([scene], n_slots=n_slots, n_workers=w, seed=0)
                start_s[f"subproc_{w}"] = time.perf_counter() - t0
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
    return {
        "worker_niceness": niceness,
        "results": results,
        "round_trip_overhead": overhead,
        "ray_pays_off": pays_off_table(results, args),
    }


def pays_off_table(results: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    """Speed-up against in-process by slot count, and the fewest slots per worker at which a sharded env wins."""
    pays_off: dict[str, Any] = {}
    names = sorted({name for r in results for name in r if name.startswith(("ray_", "subproc_"))})
    for k in args.agents_per_scene:
        rows = [r for r in results if r["agents_per_scene"] == min(k, r["n_slots"])]
        for name in names:
            wins = [r[name]["slots_per_worker"] for r in rows if r[name]["speedup_vs_in_process"] > 1.0]
            pays_off[f"{k}_agents_per_scene_{name}"] = {
                "speedup_by_slots": {str(r["n_slots"]): round(r[name]["speedup_vs_in_process"], 3) for r in rows},
                "min_slots_per_worker_faster_than_in_process": min(wins) if wins else None,
            }
    return pays_off


def code_info() -> dict[str, str]:
    """Which copy of sb3_psgail this process and a Ray worker import (checks a child's ``PYTHONPATH``)."""
    import ray

    import sb3_psgail

    ray.init(num_cpus=1, include_dashboard=False, logging_level=logging.ERROR)
    try:
        worker = ray.get(ray.remote(lambda: __import__("sb3_psgail").__file__).remote())
    finally:
        ray.shutdown()
    return {"driver": str(sb3_psgail.__file__), "ray_worker": str(worker)}


def serialization_cost(n_slots: int = 1000, steps: int = 30, repeats: int = 7) -> dict[str, Any]:
    """CPU ms per step of moving one worker's step of ``n_slots`` slots: old (info dicts) against new (columns).

    The old form is what the old workers sent: the arrays and one info dict per slot (the terminal observations
    apart); the new one is the :class:`~sb3_psgail.envs.infos.StepBatch`. Timed apart, in CPU time of this process
    (the machine is shared): building the dicts (old: in the worker, in :meth:`DrivingVecEnv.step_wait`; new: in the
    driver, at the VecEnv edge), ``pickle.dumps`` (the worker) and ``pickle.loads`` (the driver).
    """
    env = DrivingVecEnv([make_straight_road_scene(150, 400, num_lanes=5)], n_slots=n_slots, agents_per_scene=10, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    batches = []
    for _ in range(steps):
        env.step_async(rng.uniform(-1.0, 1.0, (n_slots, 2)).astype(np.float32))
        batches.append(env.step_batch())
    payloads = {
        "old_dicts": [(b.observation, b.reward, b.done, b.infos(), b.terminal_observation) for b in batches],
        "new_columns": batches,
    }
    pickled = {k: [pickle.dumps(p, protocol=pickle.HIGHEST_PROTOCOL) for p in v] for k, v in payloads.items()}

    def per_step(fn: Any, items: list[Any]) -> float:
        t0 = time.process_time()
        for item in items:
            fn(item)
        return (time.process_time() - t0) / len(items) * 1e3  # Units: ms

    parts: dict[str, list[float]] = {}
    for _ in range(repeats):  # interleaved repeats, the best of each kept
        for name in payloads:
            parts.setdefault(f"{name}_dumps", []).append(
                per_step(lambda p: pickle.dumps(p, protocol=pickle.HIGHEST_PROTOCOL), payloads[name])
            )
            parts.setdefault(f"{name}_loads", []).append(per_step(pickle.loads, pickled[name]))
        parts.setdefault("build_dicts", []).append(per_step(StepBatch.infos, batches))
    best = {f"{k}_cpu_ms_per_step_best": min(v) for k, v in parts.items()}
    old_total = best["build_dicts_cpu_ms_per_step_best"] + best["old_dicts_dumps_cpu_ms_per_step_best"]
    old_total += best["old_dicts_loads_cpu_ms_per_step_best"]
    new_total = best["new_columns_dumps_cpu_ms_per_step_best"] + best["new_columns_loads_cpu_ms_per_step_best"]
    new_total += best["build_dicts_cpu_ms_per_step_best"]
    return {
        "n_slots": n_slots,
        "steps": steps,
        "repeats": repeats,
        **best,
        "old_total_cpu_ms_per_step": old_total,
        "new_total_cpu_ms_per_step": new_total,
        "old_driver_cpu_ms_per_step": best["old_dicts_loads_cpu_ms_per_step_best"],
        "new_driver_cpu_ms_per_step": (
            best["new_columns_loads_cpu_ms_per_step_best"] + best["build_dicts_cpu_ms_per_step_best"]
        ),
        "old_worker_cpu_ms_per_step": best["build_dicts_cpu_ms_per_step_best"] + best["old_dicts_dumps_cpu_ms_per_step_best"],
        "new_worker_cpu_ms_per_step": best["new_columns_dumps_cpu_ms_per_step_best"],
        **{f"{k}_bytes_per_step": float(np.mean([len(b) for b in v])) for k, v in pickled.items()},
    }


def run_child(args: argparse.Namespace, tree: Path, output: Path) -> dict[str, Any]:
    """The measurement of one copy of the package, in a child process whose PYTHONPATH points at ``tree``."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child-output", str(output)]
    for flag in ("slots", "agents_per_scene", "workers", "worker_niceness"):
        cmd += [f"--{flag.replace('_', '-')}", *map(str, getattr(args, flag))]
    cmd += ["--steps", str(args.steps), "--repeats", str(args.repeats), "--overhead-steps", str(args.overhead_steps)]
    cmd += ["--subproc"] if args.subproc else []
    # the benchmarks folder for provenance.py, then the copy of the package under test
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), str(ROOT / "benchmarks")])}
    subprocess.run(cmd, env=env, check=True, cwd=tree)
    return json.loads(output.read_text())


def best_over_rounds(children: list[dict[str, Any]], args: argparse.Namespace) -> list[dict[str, Any]]:
    """Per niceness session, each env's best steps/s over the rounds (and the medians of every round's median)."""
    sessions = []
    for s, first in enumerate(children[0]["sessions"]):
        rows = []
        for r, row in enumerate(first["results"]):
            merged: dict[str, Any] = {k: v for k, v in row.items() if not isinstance(v, dict)}
            for name, cell in row.items():
                if not isinstance(cell, dict):
                    continue
                cells = [c["sessions"][s]["results"][r][name] for c in children]
                merged[name] = {
                    **cell,
                    "steps_per_s_best": max(c["steps_per_s_best"] for c in cells),
                    "steps_per_s_median": float(np.median([c["steps_per_s_median"] for c in cells])),
                    "steps_per_s_best_by_round": [c["steps_per_s_best"] for c in cells],
                }
                merged[name]["agent_steps_per_s_best"] = merged[name]["steps_per_s_best"] * row["n_slots"]
            for name in merged:
                if isinstance(merged[name], dict) and name != "in_process":
                    best = merged[name]["steps_per_s_best"] / merged["in_process"]["steps_per_s_best"]
                    merged[name]["speedup_vs_in_process"] = best
            rows.append(merged)
        overheads = [c["sessions"][s]["round_trip_overhead"] for c in children]
        sessions.append(
            {
                "worker_niceness": first["worker_niceness"],
                "results": rows,
                "round_trip_overhead_by_round": overheads,
                "round_trip_overhead_ms_per_step_best": min(o["round_trip_overhead_ms_per_step"] for o in overheads),
                "ray_pays_off": pays_off_table(rows, args),
            }
        )
    return sessions


def compare(args: argparse.Namespace) -> dict[str, Any]:
    """Old (``--baseline``) against new, alternating in child processes; the best of each over ``--rounds``."""
    out: dict[str, Any] = {"baseline": args.baseline, "baseline_commit": git("rev-parse", args.baseline)}
    with tempfile.TemporaryDirectory() as tmp:
        old_tree, new_tree = Path(tmp) / "old", ROOT
        old_tree.mkdir()
        archive = subprocess.run(["git", "archive", args.baseline, "sb3_psgail"], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(old_tree)], input=archive.stdout, check=True)
        children: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
        for r in range(args.rounds):
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for code in order:
                print(f"round {r + 1}/{args.rounds}: {code} code", flush=True)
                tree = old_tree if code == "old" else new_tree
                children[code].append(run_child(args, tree, Path(tmp) / f"{code}_{r}.json"))
        for code, runs in children.items():
            out[code] = {
                "code": runs[0]["code"],
                "sessions": best_over_rounds(runs, args),
                "load_average_by_round": [c["load_average"] for c in runs],
            }
    # new against old, env by env: the best rate of each over the rounds
    ratios: dict[str, Any] = {}
    for s, session in enumerate(out["new"]["sessions"]):
        for r, row in enumerate(session["results"]):
            old_row = out["old"]["sessions"][s]["results"][r]
            key = f"{session['worker_niceness']}:{row['n_slots']}:{row['layout']}"
            ratios[key] = {
                name: round(cell["steps_per_s_best"] / old_row[name]["steps_per_s_best"], 3)
                for name, cell in row.items()
                if isinstance(cell, dict)
            }
    out["new_over_old_steps_per_s"] = ratios
    return out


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
    parser.add_argument("--subproc", action="store_true", help="measure SubprocDrivingVecEnv with the same workers too")
    parser.add_argument("--baseline", default=None, help="git commit of the old code to measure beside the working tree")
    parser.add_argument("--rounds", type=int, default=2, help="old/new rounds with --baseline")
    parser.add_argument("--serialization-only", action="store_true", help="only the pickling cost of one step")
    parser.add_argument("--child-output", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()

    if args.child_output is not None:  # one copy of the package, for compare()
        load = [os.getloadavg()]
        child = {"code": code_info(), "sessions": [measure(args, n) for n in args.worker_niceness]}
        child["load_average"] = [*load, os.getloadavg()]
        args.child_output.write_text(json.dumps(child) + "\n")
        return

    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    load_start = os.getloadavg()
    if args.serialization_only:
        measured: dict[str, Any] = {"serialization": {str(n): serialization_cost(n) for n in args.slots}}
    elif args.baseline is not None:
        measured = {"serialization": serialization_cost(), **compare(args)}
    else:
        measured = {"sessions": [measure(args, n) for n in args.worker_niceness]}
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
        **measured,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
