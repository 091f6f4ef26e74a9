"""VecEnv throughput: env steps per second through the SB3 step API, and what the adapter costs over the simulator.

Measures, on one BLAS thread (OMP/MKL/OPENBLAS_NUM_THREADS=1), at 100 slots:

- steps/s of ``DrivingVecEnv.step`` (denormalised actions, simulator, all 66 features, rewards, info dicts and the
  automatic re-pack at the horizon) in three layouts: 100 instances of 1 agent and 10 of 10 on the real US-101
  CommonRoad scenes (all 21), 1 of 100 on a synthetic straight road of 160 vehicles (no real scene has 100 vehicles
  present over a window);
- the adapter's overhead over the bare simulator at 1x100: the same episode (same start, same actions, so the same
  state sequence) through ``env.step`` and through ``Simulator.step`` alone, interleaved in one run; the split of
  the overhead into info dicts, the re-pack at the horizon, and the rest;
- ``SubprocDrivingVecEnv`` with 2 workers against the in-process env, in the two real-scene layouts (an instance never
  spans workers, so 1x100 has no 2-worker equivalent).

The machine may be shared, so every rate is the best of ``--repeats`` runs (median and worst beside it), and the
in-process rates also come as CPU-time rates (steps per second of this process's CPU time, which other processes do not
inflate). The target for the adapter is an overhead under 20 % at 1x100, judged on CPU time (the wall clock of a shared
machine also counts the time other processes held the core; both are recorded). If it is exceeded a cProfile of
``env.step`` is saved in the JSON.

Usage::

    python benchmarks/speed/vec_env_throughput.py                 # writes benchmarks/results/vec_env_throughput/
    python benchmarks/speed/vec_env_throughput.py --repeats 3 --episodes 1 --no-subproc
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported, and inherited by the workers

import argparse
import cProfile
import io
import json
import pstats
import shlex
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv
from sb3_psgail.envs.infos import StepBatch
from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.simulator import Simulator

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "vec_env_throughput" / "vec_env_throughput.json"
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "ngsim_us101_commonroad"
N_SLOTS = 100
#: Steps per episode. The real scenes hold 48-166 frames, so the paper's 200 cannot fit; 40 leaves 45 vehicles in
#: the best window and at least 10 in most recordings.
HORIZON = 40
TARGET_OVERHEAD = 0.20
#: Actions are uniform in [-ACTION_SCALE, ACTION_SCALE]: gentle enough that vehicles mostly stay on the road.
ACTION_SCALE = 0.3


# ----------------------------------------------------------------------------------------------------------------------
# provenance
# ----------------------------------------------------------------------------------------------------------------------
# timing helpers
def _stats(values: list[float]) -> dict[str, float]:
    return {"best": max(values), "median": float(np.median(values)), "worst": min(values)}


def time_env(env: Any, actions: np.ndarray, seed: int) -> tuple[float, float]:
    """Wall and CPU seconds of ``len(actions)`` env steps after a reseeded (untimed) reset."""
    env.seed(seed)
    env.reset()
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t0, time.process_time() - c0


def layout_scenes(real: list[Scene], big: Scene, agents: int) -> tuple[list[Scene], str]:
    """The scenes a layout runs on: the real ones when they can serve ``agents`` per instance, else the synthetic."""
    if real and agents < 100:
        return real, "real US-101 CommonRoad scenes (all 21)"
    return [big], "synthetic straight road, 160 vehicles, 3 lanes (make_straight_road_scene)"


def measure_layouts(real: list[Scene], real_sim: Simulator | None, big: Scene, steps: int, repeats: int) -> dict[str, Any]:
    """Steps/s of the in-process env in the three layouts."""
    out: dict[str, Any] = {}
    rng = np.random.default_rng(0)
    actions = rng.uniform(-ACTION_SCALE, ACTION_SCALE, (steps, N_SLOTS, 2)).astype(np.float32)
    for agents in (1, 10, 100):
        scenes, data = layout_scenes(real, big, agents)
        sim = real_sim if scenes is real else None
        env = DrivingVecEnv(scenes, n_slots=N_SLOTS, agents_per_scene=agents, horizon=HORIZON, seed=0, simulator=sim)
        wall, cpu = [], []
        for _ in range(repeats):
            w, c = time_env(env, actions, seed=0)
            wall.append(steps / w)
            cpu.append(steps / max(c, 1e-9))
        env.reset()
        state = env.current_state()
        name = f"{N_SLOTS // agents}x{agents}"
        out[name] = {
            "data": data,
            "instances": env.num_instances,
            "vehicles_simulated": int(state.num_vehicles),
            "steps_per_run": steps,
            "env_steps_per_s": _stats(wall),
            "env_steps_per_s_cpu": _stats(cpu),
            "slot_steps_per_s_best": N_SLOTS * max(wall),
        }
        print(f"{name:>6}: {max(wall):7.1f} env steps/s ({N_SLOTS * max(wall):8.0f} slot-steps/s), {data}", flush=True)
    return out


def measure_overhead(big: Scene, episodes: int, repeats: int) -> dict[str, Any]:
    """Adapter overhead at 1x100: env.step against Simulator.step over the same episodes, interleaved."""
    env = DrivingVecEnv([big], n_slots=N_SLOTS, agents_per_scene=N_SLOTS, horizon=HORIZON, seed=0)
    sim = env.sim
    steps = episodes * HORIZON
    rng = np.random.default_rng(1)
    actions = rng.uniform(-ACTION_SCALE, ACTION_SCALE, (steps, N_SLOTS, 2)).astype(np.float32)
    # the env's own episodes, recorded once: initial state of each, so the bare loop replays the same sequence
    env.seed(0)
    env.reset()
    starts = []
    for e in range(episodes):
        starts.append(env.current_state())
        for a in actions[e * HORIZON : (e + 1) * HORIZON]:
            env.step(a)
    physical = [dynamics.denormalize_action(a, sim.dynamics_config) for a in actions]  # outside the bare timing

    def bare() -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        for e, state in enumerate(starts):
            for k in range(e * HORIZON, (e + 1) * HORIZON):
                state, _ = sim.step(state, *physical[k])
        return time.perf_counter() - t0, time.process_time() - c0

    # the same state sequence: check it once
    env.seed(0)
    env.reset()
    state = starts[0]
    for k in range(HORIZON - 1):
        env.step(actions[k])
        state, _ = sim.step(state, *physical[k])
    assert np.array_equal(env.current_state().x, state.x), "the env and the bare loop diverged"

    env_runs, bare_runs = [], []
    for _ in range(repeats):  # interleaved, so that a load spike hits both sides
        env_runs.append(time_env(env, actions, seed=0))
        bare_runs.append(bare())
    env_wall, env_cpu = (min(r[i] for r in env_runs) for i in (0, 1))
    bare_wall, bare_cpu = (min(r[i] for r in bare_runs) for i in (0, 1))

    # where the overhead goes: the info dicts and the re-pack at the horizon, timed on their own (best of 5 batches)
    env.seed(0)
    env.reset()
    a0 = dynamics.denormalize_action(actions[0], sim.dynamics_config)
    st, res = sim.step(env.current_state(), *a0)
    env._state = st

    def best_cpu(fn: Callable[[], Any], n: int) -> float:
        times = []
        for _ in range(5):
            c0 = time.process_time()
            for _ in range(n):
                fn()
            times.append((time.process_time() - c0) / n)
        return min(times)

    n = env.num_envs
    no_terminal = np.zeros((0, res.observation.shape[1]), dtype=np.float32)

    def infos() -> list[dict[str, Any]]:
        # the info columns, then SB3's list of dicts built from them (what step_wait returns)
        columns = env._info_columns(res)
        batch = StepBatch(res.observation, np.zeros(n), np.zeros(n, bool), columns, no_terminal, np.zeros(0, bool), 1)
        return batch.infos()

    infos_s = best_cpu(infos, 100)
    repack_s = best_cpu(lambda: sim.reset(env._pack()), 10)
    overhead_cpu, overhead_wall = env_cpu / bare_cpu - 1, env_wall / bare_wall - 1
    result: dict[str, Any] = {
        "layout": "1x100",
        "data": "synthetic straight road, 160 vehicles, 3 lanes (make_straight_road_scene)",
        "episodes": episodes,
        "steps_per_run": steps,
        "repeats": repeats,
        "env_step_ms_best": {"cpu": 1e3 * env_cpu / steps, "wall": 1e3 * env_wall / steps},
        "bare_sim_step_ms_best": {"cpu": 1e3 * bare_cpu / steps, "wall": 1e3 * bare_wall / steps},
        "overhead": {"cpu": overhead_cpu, "wall": overhead_wall},
        "overhead_median_of_pairs": {
            "cpu": float(np.median([e[1] / b[1] - 1 for e, b in zip(env_runs, bare_runs, strict=True)])),
            "wall": float(np.median([e[0] / b[0] - 1 for e, b in zip(env_runs, bare_runs, strict=True)])),
        },
        "target": TARGET_OVERHEAD,
        # judged on CPU time: the wall clock of a shared machine also counts the time other processes held the core
        "meets_target": bool(overhead_cpu < TARGET_OVERHEAD),
        "breakdown_cpu_ms_per_step": {
            "infos": 1e3 * infos_s,
            "repack_amortised": 1e3 * repack_s / HORIZON,
            "rest": 1e3 * ((env_cpu - bare_cpu) / steps - infos_s - repack_s / HORIZON),
        },
        "runs_s": {"env": env_runs, "bare": bare_runs},
    }
    print(
        f"overhead at 1x100: env {1e3 * env_cpu / steps:.3f} ms/step, bare simulator {1e3 * bare_cpu / steps:.3f} ms/step "
        f"(CPU time): {100 * overhead_cpu:+.1f} % ({100 * overhead_wall:+.1f} % by wall clock; target < "
        f"{100 * TARGET_OVERHEAD:.0f} %); infos {1e3 * infos_s:.3f} ms/step, "
        f"re-pack {1e3 * repack_s:.2f} ms per {HORIZON} steps",
        flush=True,
    )
    if not result["meets_target"]:
        result["profile"] = profile_env(env, actions)
    return result


def profile_env(env: DrivingVecEnv, actions: np.ndarray) -> str:
    """The top of a cProfile of the env's steps, by own time."""
    env.seed(0)
    env.reset()
    prof = cProfile.Profile()
    prof.enable()
    for a in actions:
        env.step(a)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    return buf.getvalue()


def measure_subproc(real: list[Scene], real_sim: Simulator, steps: int, repeats: int) -> dict[str, Any]:
    """2 workers against in-process, same layouts, wall-clock rates (the workers' CPU time is not this process's)."""
    out: dict[str, Any] = {}
    rng = np.random.default_rng(2)
    actions = rng.uniform(-ACTION_SCALE, ACTION_SCALE, (steps, N_SLOTS, 2)).astype(np.float32)
    for agents in (1, 10):
        envs: dict[str, Callable[[], Any]] = {
            "in_process": lambda agents=agents: DrivingVecEnv(
                real, N_SLOTS, agents, horizon=HORIZON, seed=0, simulator=real_sim
            ),
            "subproc_2_workers": lambda agents=agents: SubprocDrivingVecEnv(
                real, N_SLOTS, agents, n_workers=2, seed=0, horizon=HORIZON, simulator=real_sim
            ),
        }
        built = {name: make() for name, make in envs.items()}
        rates: dict[str, list[float]] = {name: [] for name in built}
        try:
            for _ in range(repeats):  # interleaved
                for name, env in built.items():
                    rates[name].append(steps / time_env(env, actions, seed=0)[0])
        finally:
            for env in built.values():
                env.close()
        name = f"{N_SLOTS // agents}x{agents}"
        out[name] = {
            "data": "real US-101 CommonRoad scenes (all 21)",
            "steps_per_run": steps,
            **{f"{k}_env_steps_per_s": _stats(v) for k, v in rates.items()},
            "speedup_best": max(rates["subproc_2_workers"]) / max(rates["in_process"]),
        }
        print(
            f"{name:>6}: in-process {max(rates['in_process']):7.1f} steps/s, 2 workers "
            f"{max(rates['subproc_2_workers']):7.1f} steps/s (x{out[name]['speedup_best']:.2f})",
            flush=True,
        )
    return out


# ----------------------------------------------------------------------------------------------------------------------
def load_real(data_dir: Path) -> tuple[list[Scene], str]:
    """All real CommonRoad scenes of the folder, or none and the reason."""
    files = sorted(data_dir.glob("*.xml"))
    if not files:
        return [], f"no CommonRoad files under {data_dir}"
    try:
        from sb3_psgail.data.commonroad import load_commonroad

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return [load_commonroad(f) for f in files], str(data_dir.resolve())
    except Exception as exc:
        return [], f"CommonRoad loader unavailable ({type(exc).__name__}: {exc})"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per measurement; the best is reported")
    parser.add_argument("--episodes", type=int, default=2, help="episodes of HORIZON steps per run")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of the real CommonRoad scenes")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument("--no-subproc", action="store_true", help="skip the 2-worker comparison")
    args = parser.parse_args(argv)

    report: dict[str, Any] = {
        "command": shlex.join([sys.executable, *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "git_dirty_files": git(
            "status", "--porcelain", "--", "sb3_psgail", "benchmarks/speed/vec_env_throughput.py"
        ).splitlines(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine_info(),
        "settings": {
            "n_slots": N_SLOTS,
            "horizon": HORIZON,
            "prime_steps": 5,
            "repeats": args.repeats,
            "episodes_per_run": args.episodes,
            "actions": f"uniform in [-{ACTION_SCALE}, {ACTION_SCALE}] (normalised), fixed per measurement",
        },
    }
    steps = args.episodes * HORIZON
    real, where = load_real(args.data)
    report["real_data"] = where
    big = make_straight_road_scene(num_vehicles=160, num_frames=HORIZON + 60, rng=np.random.default_rng(0))
    real_sim = None
    if real:
        t0 = time.perf_counter()
        real_sim = Simulator(real)
        report["real_simulator_build_s"] = time.perf_counter() - t0
        print(f"real scenes: {len(real)} from {where}; simulator built in {report['real_simulator_build_s']:.1f} s")
    report["layouts"] = measure_layouts(real, real_sim, big, steps, args.repeats)
    report["overhead_1x100"] = measure_overhead(big, args.episodes, 3 * args.repeats)  # runs are short: more of them
    if real_sim is not None and not args.no_subproc:
        report["subproc"] = measure_subproc(real, real_sim, steps, args.repeats)
    report["machine"]["load_average_at_end"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")
    return report


if __name__ == "__main__":
    main()
