"""Where DrivingVecEnv.step spends its CPU time outside the simulator, on several revisions side by side.

The end-to-end benchmark (``vec_env_throughput.py``) cannot resolve a change of 20 us in a 1.4 ms step on a loaded
machine (its rounds spread by 4-5 %). This one takes the simulator out: one episode of ``Simulator.step`` results is
recorded, then replayed in place of the simulator, so what is timed is the adapter alone (action checks and scaling,
rewards, info columns and dicts, dones), CPU time per step, best of ``--repeats`` episodes. The info part is timed on
its own by a wrapper: ``_infos`` on revisions before the infos travelled as columns, ``_info_columns`` plus
``StepBatch.infos`` after. The bare ``Simulator.step`` (not replayed) is timed beside it for scale.

Layouts as in ``vec_env_throughput.py`` (100 slots, horizon 40): 1x100 on the synthetic 160-vehicle road, 100x1 and
10x10 on the 21 real US-101 scenes (skipped when the data folder is missing). Runs of the revisions alternate, each
from its own temporary ``git worktree`` and with this script's copy, so a load change hits them alike.

Usage::

    SB3_PSGAIL_KERNELS=numpy python benchmarks/speed/vec_env_step_split.py --revisions dfc04fd 4c9f0b1 HEAD --rounds 3 \\
        --out benchmarks/results/vec_env_step_split/vec_env_step_split_numpy.json
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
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
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "ngsim_us101_commonroad"
N_SLOTS, HORIZON, STEPS = 100, 40, 39  # 39 steps: one episode up to, not into, the re-pack at the horizon


def _scenes(agents: int, data: Path) -> list[Any]:
    if agents == 100:
        try:
            from sb3_psgail.testing.scenes import make_straight_road_scene
        except ImportError:  # revisions before the issue-13 layout
            from sb3_psgail.common.envs import make_straight_road_scene  # type: ignore[no-redef]
        return [make_straight_road_scene(num_vehicles=160, num_frames=HORIZON + 60, rng=np.random.default_rng(0))]
    from sb3_psgail.data.commonroad import load_commonroad

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [load_commonroad(f) for f in sorted(data.glob("*.xml"))]


def measure(agents: int, data: Path, repeats: int) -> dict[str, float]:
    """Adapter, info and bare-simulator CPU time per step (us, best episode) in one layout on this revision."""
    from sb3_psgail.envs.vec_env import DrivingVecEnv
    from sb3_psgail.sim import dynamics

    env = DrivingVecEnv(_scenes(agents, data), n_slots=N_SLOTS, agents_per_scene=agents, horizon=HORIZON, seed=0)
    sim = env.sim
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (STEPS, N_SLOTS, 2)).astype(np.float32)
    physical = [dynamics.denormalize_action(a, sim.dynamics_config) for a in actions]
    env.seed(0)
    env.reset()
    start = env.current_state()
    real_step, recorded = sim.step, []
    state = start
    for p in physical:
        state, res = real_step(state, *p)
        recorded.append((state, res))
    replay = iter(recorded)
    sim.step = lambda *_: next(replay)  # the instance attribute shadows the method: the env gets the recording
    info_cpu = [0.0]

    def timed(fn: Any) -> Any:
        def wrapper(*args: Any) -> Any:
            c0 = time.process_time()
            out = fn(*args)
            info_cpu[0] += time.process_time() - c0
            return out

        return wrapper

    if hasattr(env, "_info_columns"):  # infos as columns (StepBatch), dicts built at the edge
        from sb3_psgail.envs import infos as infos_module

        env._info_columns = timed(env._info_columns)
        original_infos = infos_module.StepBatch.infos
        infos_module.StepBatch.infos = timed(original_infos)  # type: ignore[method-assign]
    else:
        env._infos = timed(env._infos)
    best = {"adapter_us": np.inf, "infos_us": np.inf, "bare_sim_us": np.inf}
    for _ in range(repeats):
        env.seed(0)
        env.reset()
        replay = iter(recorded)
        info_cpu[0] = 0.0
        c0 = time.process_time()
        for a in actions:
            env.step(a)
        adapter = time.process_time() - c0
        s = start
        c0 = time.process_time()
        for p in physical:
            s, _ = real_step(s, *p)
        bare = time.process_time() - c0
        for key, value in (("adapter_us", adapter), ("infos_us", info_cpu[0]), ("bare_sim_us", bare)):
            best[key] = min(best[key], 1e6 * value / STEPS)
    if hasattr(env, "_info_columns"):
        infos_module.StepBatch.infos = original_infos  # type: ignore[method-assign]
    assert np.array_equal(s.x, recorded[-1][0].x, equal_nan=True), "the bare loop left the recorded sequence"
    return best


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--revisions", nargs="+", default=["HEAD"], help="commits to compare (default: HEAD)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating runs per revision")
    parser.add_argument("--repeats", type=int, default=20, help="episodes per layout and run; the best is kept")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of the real CommonRoad scenes")
    parser.add_argument("--out", type=Path, help="the JSON to write (default: print only)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # one run on the tree on PYTHONPATH
    opts = parser.parse_args()
    if opts.rounds < 1 or opts.repeats < 1:
        parser.error(f"--rounds and --repeats must be at least 1, got {opts.rounds} and {opts.repeats}")
    layouts = {"1x100": 100} if not any(opts.data.glob("*.xml")) else {"1x100": 100, "10x10": 10, "100x1": 1}
    if opts.worker:
        print(json.dumps({name: measure(agents, opts.data, opts.repeats) for name, agents in layouts.items()}))
        return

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
                           "--data", str(opts.data)]  # fmt: skip
                    out = subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True, text=True).stdout
                    runs[rev].append(json.loads(out.strip().splitlines()[-1]))
                    print(f"round {r} {rev}: {runs[rev][-1]}", flush=True)
        finally:
            for tree in trees.values():
                _git("worktree", "remove", "--force", str(tree))
    medians = {
        rev: {lay: {k: statistics.median(run[lay][k] for run in rs) for k in rs[0][lay]} for lay in layouts}
        for rev, rs in runs.items()
    }
    from provenance import result_provenance

    report = {
        "command": shlex.join(["python", *sys.argv]),
        "provenance": result_provenance(),
        "kernels": os.environ.get("SB3_PSGAIL_KERNELS", "auto"),
        "revisions": commits,
        "rounds": opts.rounds,
        "repeats": opts.repeats,
        "units": "CPU microseconds per env step (best episode of a run; median over the rounds)",
        "load_average_at_end": os.getloadavg(),
        "median": medians,
        "runs": runs,
    }
    for rev, m in medians.items():
        print(rev, {lay: {k: round(v, 1) for k, v in f.items()} for lay, f in m.items()})
    if opts.out:
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        opts.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
