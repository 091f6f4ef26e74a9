"""Agent-steps/s through ``DrivingVecEnv.step`` at 10 scenes x 10 controlled, horizon 30, on several revisions.

The target layout of the VecEnv: 100 slots as 10 instances of 10 controlled vehicles on the 21 real US-101 CommonRoad
scenes, horizon 30, so every 30th step re-packs all instances (sampling, assembling, observing them) and that cost
counts. Per run: ``--steps`` env steps of fixed random actions after a seeded reset, best of ``--repeats`` (wall and
CPU time of this process: the machine is shared), and the bare ``Simulator.step`` over 29 steps of the same layout for
scale. Every run also hashes what the env returned (observations, rewards, dones and the info dicts, keys, order, value
types and values, terminal observations included), so the revisions can be checked to give the same steps.

Runs of the revisions alternate, each in a fresh process from its own temporary ``git worktree`` (this script's copy),
so a load change hits them alike. Usage::

    python benchmarks/speed/vec_env_speed.py --revisions main HEAD --rounds 3 \\
        --out benchmarks/results/vec_env_speed/vec_env_speed.json
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import hashlib
import json
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "ngsim_us101_commonroad"
N_SLOTS, AGENTS, HORIZON = 100, 10, 30


def _digest_step(h: Any, obs: np.ndarray, rew: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
    for a in (obs, rew, done):
        h.update(str(a.dtype).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    for info in infos:
        for key, value in info.items():
            h.update(key.encode())
            if isinstance(value, np.ndarray):
                h.update(str(value.dtype).encode())
                h.update(value.tobytes())
            else:
                h.update(f"{type(value).__name__}:{value!r}".encode())


def measure(data: Path, steps: int, repeats: int) -> dict[str, Any]:
    """Env and bare-simulator rates and the digest of the env's steps on the revision on PYTHONPATH."""
    from sb3_psgail.data import load_scenes
    from sb3_psgail.envs.vec_env import DrivingVecEnv
    from sb3_psgail.sim import dynamics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(data, ignore_unknown=True)  # through the preprocessed-scene cache
    env = DrivingVecEnv(scenes, n_slots=N_SLOTS, agents_per_scene=AGENTS, horizon=HORIZON, seed=0)
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (steps, N_SLOTS, 2)).astype(np.float32)
    env.seed(0)
    env.reset()
    for a in actions[: 2 * HORIZON]:  # warm-up: numba dispatch, caches
        env.step(a)
    h = hashlib.sha256()
    env.seed(0)
    h.update(env.reset().tobytes())
    for a in actions:
        _digest_step(h, *env.step(a))
    wall, cpu = [], []
    for _ in range(repeats):
        env.seed(0)
        env.reset()
        w, c = time.perf_counter(), time.process_time()
        for a in actions:
            env.step(a)
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    sim = env.sim
    env.seed(0)
    env.reset()
    start = env.current_state()
    physical = [dynamics.denormalize_action(a, sim.dynamics_config) for a in actions[: HORIZON - 1]]
    bare = []
    for _ in range(repeats):
        s, c = start, time.process_time()
        for p in physical:
            s, _ = sim.step(s, *p)
        bare.append(time.process_time() - c)
    pairs = steps * N_SLOTS
    return {
        "env_agent_steps_per_s_wall": pairs / min(wall),
        "env_agent_steps_per_s_cpu": pairs / min(cpu),
        "bare_sim_agent_steps_per_s_cpu": (HORIZON - 1) * N_SLOTS / min(bare),
        "split_us_per_step": _split(env, actions, repeats),
        "load_average_1min": os.getloadavg()[0],
        "digest": h.hexdigest(),
    }


def _split(env: Any, actions: np.ndarray, repeats: int) -> dict[str, float]:
    """CPU microseconds per env step in each part of ``env.step``, best pass of ``repeats`` (timed by wrappers).

    Parts: ``sim_step`` (``Simulator.step``: dynamics, projection, features, metrics), ``repack`` (``_reset_ended``:
    sampling the new instances, assembling and observing them; every 30th step), ``info_columns``, ``info_dicts``
    (``StepBatch.infos``) and ``rest`` (action checks and scaling, rewards, dones, the VecEnv wrappers). The wrappers'
    own clock reads (8 per step, about 1 us each) land in the parts they wrap.
    """
    from sb3_psgail.envs import infos as infos_module

    acc: dict[str, float] = {}

    def timed(name: str, fn: Any) -> Any:
        def wrapper(*args: Any) -> Any:
            c0 = time.process_time()
            out = fn(*args)
            acc[name] = acc.get(name, 0.0) + time.process_time() - c0
            return out

        return wrapper

    sim = env.sim
    sim.step = timed("sim_step", sim.step)  # instance attributes shadow the methods
    env._reset_ended = timed("repack", env._reset_ended)
    env._info_columns = timed("info_columns", env._info_columns)
    original_infos = infos_module.StepBatch.infos
    infos_module.StepBatch.infos = timed("info_dicts", original_infos)  # type: ignore[method-assign]
    best: dict[str, float] | None = None
    try:
        for _ in range(repeats):
            acc.clear()
            env.seed(0)
            env.reset()
            c0 = time.process_time()
            for a in actions:
                env.step(a)
            total = time.process_time() - c0
            row = {k: 1e6 * acc.get(k, 0.0) / len(actions) for k in ("sim_step", "repack", "info_columns", "info_dicts")}
            row["total"] = 1e6 * total / len(actions)
            row["rest"] = row["total"] - sum(row[k] for k in ("sim_step", "repack", "info_columns", "info_dicts"))
            if best is None or row["total"] < best["total"]:
                best = row
    finally:
        infos_module.StepBatch.infos = original_infos  # type: ignore[method-assign]
        del sim.step, env._reset_ended, env._info_columns
    assert best is not None
    return best


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--revisions", nargs="+", default=["HEAD"], help="commits to compare (default: HEAD)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating runs per revision")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes per run; the best is kept")
    parser.add_argument("--steps", type=int, default=300, help="env steps per pass (a multiple of the horizon 30)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of the real CommonRoad scenes")
    parser.add_argument("--out", type=Path, help="the JSON to write (default: print only)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts.rounds < 1 or opts.repeats < 1 or opts.steps < 1:
        parser.error("--rounds, --repeats and --steps must be at least 1")
    if not any(opts.data.glob("*.xml")):
        parser.error(f"no CommonRoad scenes (*.xml) in {opts.data}: pass --data")
    if opts.worker:
        print(json.dumps(measure(opts.data, opts.steps, opts.repeats)))
        return
    from provenance import machine_info

    machine = machine_info()
    commits = {rev: _git("rev-parse", rev) for rev in opts.revisions}
    runs: dict[str, list[dict[str, Any]]] = {rev: [] for rev in opts.revisions}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {rev: Path(tmp) / f"tree{i}" for i, rev in enumerate(opts.revisions)}
        for rev, tree in trees.items():
            _git("worktree", "add", "--detach", str(tree), commits[rev])
        try:
            for r in range(opts.rounds):
                for rev, tree in trees.items():
                    env = {**os.environ, "PYTHONPATH": str(tree)}
                    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--repeats", str(opts.repeats),
                           "--steps", str(opts.steps), "--data", str(opts.data.resolve())]  # fmt: skip
                    out = subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True, text=True).stdout
                    runs[rev].append(json.loads(out.strip().splitlines()[-1]))
                    print(f"round {r} {rev}: {runs[rev][-1]}", flush=True)
        finally:
            for tree in trees.values():
                _git("worktree", "remove", "--force", str(tree))
    keys = [k for k in runs[opts.revisions[0]][0] if k not in ("digest", "split_us_per_step", "load_average_1min")]
    medians = {rev: {k: statistics.median(run[k] for run in rs) for k in keys} for rev, rs in runs.items()}
    parts = list(runs[opts.revisions[0]][0]["split_us_per_step"])
    split = {rev: {k: statistics.median(run["split_us_per_step"][k] for run in rs) for k in parts} for rev, rs in runs.items()}
    digests = {rev: sorted({run["digest"] for run in rs}) for rev, rs in runs.items()}
    base = opts.revisions[0]
    report = {
        "command": shlex.join(["python", "benchmarks/speed/vec_env_speed.py", *sys.argv[1:]]),
        "kernels": os.environ.get("SB3_PSGAIL_KERNELS", "auto"),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "layout": f"{N_SLOTS // AGENTS} scenes x {AGENTS} controlled, horizon {HORIZON}, 21 real US-101 scenes",
        "revisions": commits,
        "rounds": opts.rounds,
        "repeats": opts.repeats,
        "steps": opts.steps,
        "median": medians,
        "ratio_to_first": {rev: {k: m[k] / medians[base][k] for k in keys} for rev, m in medians.items()},
        "split_us_per_step": split,
        "split_note": "CPU us per env step in each part (wrapped calls, a separate pass; median over the rounds)",
        "same_steps_as_first": {rev: d == digests[base] for rev, d in digests.items()},
        "digests": digests,
        "target_agent_steps_per_s": 150_000,
        "runs": runs,
    }
    for rev, m in medians.items():
        print(rev, {k: round(v) for k, v in m.items()}, "same steps:", report["same_steps_as_first"][rev])
        print("  split (us per step):", {k: round(v, 1) for k, v in split[rev].items()})
    if opts.out:
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        opts.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
