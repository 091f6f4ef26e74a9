"""Simulator and expert-extraction throughput, numpy reference path against the numba kernels, side by side in one run.

Measures, on one thread (OMP/MKL/OPENBLAS_NUM_THREADS=1), with each backend selected by
``sb3_psgail.sim.kernels.use_backend`` and the two interleaved repeat by repeat (so that a load spike of this shared
machine hits both):

- agent-steps/s of ``Simulator.step`` (dynamics, replay, projection and all 66 features) at 10 instances x 10 controlled
  vehicles on the real US-101 CommonRoad scenes (all 21), the issue-10 target layout (>= 150 000 per core), and at 1 x 100
  controlled on the synthetic 150-vehicle, 5-lane road of ``sim_throughput.py``;
- slot-steps/s of ``DrivingVecEnv.step`` (the same plus action scaling, rewards, info dicts, the re-pack at the horizon)
  in the 10x10 and 100x1 layouts on the real scenes;
- frames/s of ``extract_demonstrations`` on the largest real scene (USA_US101-23, 141 frames; target >= 10 000) and
  on all 21 scenes;
- the first-call cost of the kernels: in a fresh process with an empty numba cache (compilation) and again in a second
  process with that cache (loading), plus the simulator build time of each backend;
- highway-env (``highway-fast-v0``) in the same run, through ``highway_env_peer.py`` in its own venv
  (``sim_throughput.py`` builds it), for the ratio.

Every rate is the best of ``--repeats`` runs, with the median and the CPU-time rate (steps per second of this process's
CPU time, which other processes do not inflate) beside it.

Usage::

    python benchmarks/speed/sim_kernels.py                                  # writes benchmarks/results/sim_kernels/
    python benchmarks/speed/sim_kernels.py --repeats 3 --no-peer
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported: the targets are for one core

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.sim import dynamics, kernels
from sb3_psgail.sim.simulator import InstanceSpec, Simulator

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "sim_kernels" / "sim_kernels.json"
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "ngsim_us101_commonroad"
DEFAULT_PEER_VENV = ROOT / ".sb3_psgail_cache" / "highway_env_peer_venv"
BIGGEST_SCENE = "USA_US101-23_1_T-1"
BACKENDS = ("numpy", "numba")
HORIZON = 40  # steps per episode, as vec_env_throughput.py (the real scenes hold 48-166 frames)
TARGET_AGENT_STEPS = 150_000  # at 10 x 10 controlled on the real scenes, per core
TARGET_EXTRACTION_FPS = 10_000
TARGET_PEER_RATIO = 100


def _stats(values: list[float]) -> dict[str, float]:
    return {"best": max(values), "median": float(np.median(values)), "worst": min(values)}


def interleaved(run: Callable[[], tuple[float, float]], work: float, repeats: int) -> dict[str, Any]:
    """``work`` per second of each backend's ``run`` (wall and CPU seconds), the backends alternating per repeat."""
    wall: dict[str, list[float]] = {b: [] for b in BACKENDS}
    cpu: dict[str, list[float]] = {b: [] for b in BACKENDS}
    for r in range(repeats):
        for b in BACKENDS if r % 2 == 0 else BACKENDS[::-1]:
            with kernels.use_backend(b):
                w, c = run()
            wall[b].append(work / w)
            cpu[b].append(work / max(c, 1e-9))
    out: dict[str, Any] = {b: {"per_s": _stats(wall[b]), "per_s_cpu": _stats(cpu[b])} for b in BACKENDS}
    out["speedup_best"] = max(wall["numba"]) / max(wall["numpy"])
    out["speedup_best_cpu"] = max(cpu["numba"]) / max(cpu["numpy"])
    return out


# ----------------------------------------------------------------------------------------------------------------------
def real_specs(sim: Simulator, instances: int, agents: int, rng: np.random.Generator) -> list[InstanceSpec]:
    """``instances`` instances of ``agents`` controlled vehicles, recordings and windows sampled as the VecEnv does."""
    specs = []
    while len(specs) < instances:
        scene = int(rng.integers(len(sim.scenes)))
        nf = sim.scenes[scene].num_frames
        if nf - HORIZON - 3 < 2:
            continue
        start = int(rng.integers(2, nf - HORIZON - 1))
        cand = sim.window_candidates(scene, start, HORIZON, 2)
        if len(cand) >= agents:
            specs.append(InstanceSpec(scene, start, np.sort(rng.choice(cand, agents, replace=False)), HORIZON))
    return specs


def measure_bare(sim: Simulator, specs: list[InstanceSpec], repeats: int, label: str) -> dict[str, Any]:
    """Agent-steps/s of HORIZON - 1 simulator steps from a reset (reset untimed), same actions for both backends."""
    n = sum(len(s.controlled) for s in specs)
    steps = HORIZON - 1
    rng = np.random.default_rng(0)
    accel, turn = dynamics.denormalize_action(rng.uniform(-0.3, 0.3, (steps, n, 2)), sim.dynamics_config)
    start, _ = sim.reset(specs)

    def run() -> tuple[float, float]:
        state = start
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(steps):
            state, _ = sim.step(state, accel[k], turn[k])
        return time.perf_counter() - t0, time.process_time() - c0

    out = interleaved(run, n * steps, repeats)
    out |= {"layout": label, "controlled": n, "vehicles_simulated": int(start.num_vehicles), "steps_per_run": steps}
    print(
        f"  bare {label}: numpy {out['numpy']['per_s']['best']:.0f}, numba {out['numba']['per_s']['best']:.0f} agent-steps/s"
    )
    return out


def measure_env(scenes: list[Scene], sim: Simulator, agents: int, repeats: int, episodes: int) -> dict[str, Any]:
    """Slot-steps/s of DrivingVecEnv.step at 100 slots (same seed and actions for both backends)."""
    env = DrivingVecEnv(scenes, n_slots=100, agents_per_scene=agents, horizon=HORIZON, seed=0, simulator=sim)
    steps = episodes * HORIZON
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, 100, 2)).astype(np.float32)

    def run() -> tuple[float, float]:
        env.seed(0)
        env.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        for a in actions:
            env.step(a)
        return time.perf_counter() - t0, time.process_time() - c0

    out = interleaved(run, 100 * steps, repeats)
    out |= {"layout": f"{100 // agents}x{agents}", "slots": 100, "steps_per_run": steps}
    rates = f"numpy {out['numpy']['per_s']['best']:.0f}, numba {out['numba']['per_s']['best']:.0f}"
    print(f"  env {out['layout']}: {rates} slot-steps/s")
    return out


def measure_extraction(scenes: list[Scene], sim: Simulator, repeats: int, label: str) -> dict[str, Any]:
    """Frames/s (scene frames, all vehicles of each) of extract_demonstrations, the simulator built beforehand."""
    frames = sum(s.num_frames for s in scenes)
    out_demos: dict[str, Any] = {}

    def run() -> tuple[float, float]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # short vehicles are skipped with a warning
            t0, c0 = time.perf_counter(), time.process_time()
            out_demos[kernels.active_backend()] = extract_demonstrations(scenes, simulator=sim, return_report=True)
            return time.perf_counter() - t0, time.process_time() - c0

    out = interleaved(run, frames, repeats)
    (ref, ref_rep), (new, new_rep) = out_demos["numpy"], out_demos["numba"]
    out |= {
        "scenes": label,
        "frames": frames,
        "vehicle_frames_present": int(sum(s.present.sum() for s in scenes)),
        "pairs": ref_rep.num_pairs,
        "same_pairs_both_backends": ref_rep.as_dict() == new_rep.as_dict(),
        "max_abs_feature_difference": max(
            float(np.abs(a.observations - b.observations).max()) for a, b in zip(ref, new, strict=True)
        ),
    }
    print(
        f"  extraction {label}: numpy {out['numpy']['per_s']['best']:.0f}, numba {out['numba']['per_s']['best']:.0f} frames/s"
    )
    return out


_FIRST_CALL = """
import json, time
t0 = time.perf_counter()
import numpy as np
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.sim import kernels
from sb3_psgail.sim.simulator import InstanceSpec, Simulator
t_import = time.perf_counter() - t0
scene = make_straight_road_scene(num_vehicles=12, num_frames=40, num_lanes=3)
t0, c0 = time.perf_counter(), time.process_time()
assert kernels.active_backend() == "numba"
sim = Simulator([scene])  # the projection kernel: first call
state, _ = sim.reset([InstanceSpec(0, 2, np.array([0, 1, 2]), 20)])  # the features kernel: first call
state, _ = sim.step(state, np.zeros(3), np.zeros(3))  # the dynamics kernel: first call
t_first, c_first = time.perf_counter() - t0, time.process_time() - c0
t0 = time.perf_counter()
sim2 = Simulator([scene])
state, _ = sim2.reset([InstanceSpec(0, 2, np.array([0, 1, 2]), 20)])
state, _ = sim2.step(state, np.zeros(3), np.zeros(3))
t_second = time.perf_counter() - t0
print(json.dumps({"import_s": t_import, "first_build_and_reset_s": t_first, "first_build_and_reset_cpu_s": c_first,
                  "same_again_s": t_second}))
"""


def measure_first_call() -> dict[str, Any]:
    """Compile cost (empty NUMBA_CACHE_DIR) and cache-load cost (the same dir again), each in a fresh process."""
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="sb3_psgail_numba_cache_") as cache:
        env = {
            **os.environ,
            "NUMBA_CACHE_DIR": cache,
            "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        }
        env.pop(kernels.ENV_VAR, None)
        for name in ("cold_cache_compiles", "warm_cache_loads"):
            proc = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, env=env, check=False)
            if proc.returncode != 0:
                return {"error": proc.stderr[-2000:]}
            out[name] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["note"] = (
        "first_build_and_reset_s: Simulator build, reset and one step of a 12-vehicle scene, the first call of the three "
        "kernels (compiled, or loaded from the cache); same_again_s: the same once they are loaded"
    )
    return out


def run_peer(args: argparse.Namespace) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT / "benchmarks" / "speed"))
    import sim_throughput

    py, record = sim_throughput.ensure_peer_venv(args.peer_venv)
    if py is None:
        return {"venv": record, "error": f"peer venv could not be built: {record.get('error')}"}
    result = sim_throughput.run_peer(py, [10, 100], args.peer_steps, args.peer_repeats, 3600.0)
    result["venv_record"] = record
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per backend and figure (the best is kept)")
    parser.add_argument("--episodes", type=int, default=2, help="VecEnv episodes of 40 steps per run")
    parser.add_argument("--data-dir", type=Path, default=DEFAULT_DATA, help="folder of the real CommonRoad scenes")
    parser.add_argument("--peer-venv", type=Path, default=DEFAULT_PEER_VENV, help="venv for highway-env (made if absent)")
    parser.add_argument("--no-peer", action="store_true", help="skip the highway-env measurement")
    parser.add_argument("--peer-steps", type=int, default=30)
    parser.add_argument("--peer-repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args(argv)
    import numba

    result: dict[str, Any] = {
        "command": shlex.join(["python", "benchmarks/speed/sim_kernels.py", *(sys.argv[1:] if argv is None else argv)]),
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty_package_files": git("status", "--porcelain", "--", "sb3_psgail").splitlines(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine_info(numba=numba.__version__),
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "targets": {
            "agent_steps_per_s_10x10_real": TARGET_AGENT_STEPS,
            "extraction_frames_per_s": TARGET_EXTRACTION_FPS,
            "ratio_to_highway_env": TARGET_PEER_RATIO,
        },
        "backends": "numpy: the reference path (SB3_PSGAIL_KERNELS=numpy); numba: sb3_psgail/sim/_numba_kernels.py",
    }
    print("first call of the kernels (fresh processes)", flush=True)
    result["first_call"] = measure_first_call()
    from sb3_psgail.data.commonroad import load_commonroad

    paths = sorted(args.data_dir.glob("*.xml"))
    if not paths:
        raise SystemExit(f"no CommonRoad scenes under {args.data_dir}")
    scenes = [load_commonroad(p) for p in paths]
    build: dict[str, Any] = {}
    sims: dict[str, Simulator] = {}
    for b in BACKENDS:
        with kernels.use_backend(b):
            t0, c0 = time.perf_counter(), time.process_time()
            sims[b] = Simulator(scenes)
            build[b] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    result["simulator_build_21_scenes"] = build
    sim = sims["numba"]
    print("simulator", flush=True)
    straight = make_straight_road_scene(150, 400, num_lanes=5)
    ssim = Simulator([straight])
    cand = ssim.window_candidates(0, 2, HORIZON, 2)
    result["bare"] = {
        "10x10_real": measure_bare(sim, real_specs(sim, 10, 10, np.random.default_rng(0)), args.repeats, "10x10 real"),
        "1x100_straight150": measure_bare(
            ssim, [InstanceSpec(0, 2, np.sort(cand[:100]), HORIZON)], args.repeats, "1x100 straight150"
        ),
    }
    print("VecEnv", flush=True)
    result["vec_env"] = {
        "10x10_real": measure_env(scenes, sim, 10, args.repeats, args.episodes),
        "100x1_real": measure_env(scenes, sim, 1, args.repeats, args.episodes),
    }
    print("expert extraction", flush=True)
    big = [s for s in scenes if s.scene_id.startswith(BIGGEST_SCENE)]
    result["extraction"] = {
        "largest": measure_extraction(big, Simulator(big), args.repeats, BIGGEST_SCENE),
        "all_21": measure_extraction(scenes, sim, max(3, args.repeats // 2), "all 21 real scenes"),
    }
    if not args.no_peer:
        print("highway-env peer", flush=True)
        result["peer"] = run_peer(args)
    if hasattr(os, "getloadavg"):
        result["machine"]["load_average_at_end"] = os.getloadavg()
    result["summary"] = summarise(result)
    print("\n".join(result["summary"]))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(f"wrote {args.output}")
    return result


def _verdict(wall: float, cpu: float, target: float) -> str:
    return f"{'MET' if wall >= target else 'NOT met'} (wall), {'MET' if cpu >= target else 'NOT met'} (CPU)"


def summarise(r: dict[str, Any]) -> list[str]:
    lines = []
    bare = r["bare"]["10x10_real"]
    peer = {
        p["controlled"]: (p["agent_steps_per_s_best"], p["agent_steps_per_s_cpu_best"])
        for p in r.get("peer", {}).get("results", [])
    }
    for b in BACKENDS:
        rate, cpu = bare[b]["per_s"]["best"], bare[b]["per_s_cpu"]["best"]
        line = f"simulator 10x10 real, {b}: {rate:.0f} agent-steps/s (best wall), {cpu:.0f} (best CPU)"
        line += f"; target {TARGET_AGENT_STEPS}: {_verdict(rate, cpu, TARGET_AGENT_STEPS)}"
        if 100 in peer:
            p, pc = peer[100]
            line += f"; highway-env at 100 controlled {p:.0f} (CPU {pc:.0f}): x{rate / p:.0f} (CPU x{cpu / pc:.0f})"
        lines.append(line)
    for name, rows in (("VecEnv", r["vec_env"]), ("bare", {"1x100_straight150": r["bare"]["1x100_straight150"]})):
        for key, row in rows.items():
            np_, nb = row["numpy"], row["numba"]
            lines.append(f"{name} {key}: numpy {np_['per_s']['best']:.0f}, numba {nb['per_s']['best']:.0f} per s (best wall), "
                         f"x{row['speedup_best']:.2f}; CPU-time rates {np_['per_s_cpu']['best']:.0f}, "
                         f"{nb['per_s_cpu']['best']:.0f}")  # fmt: skip
    for row in r["extraction"].values():
        fps, fcpu = row["numba"]["per_s"]["best"], row["numba"]["per_s_cpu"]["best"]
        lines.append(f"extraction {row['scenes']}: numpy {row['numpy']['per_s']['best']:.0f}, numba {fps:.0f} frames/s "
                     f"(best wall), x{row['speedup_best']:.2f}; CPU-time rates {row['numpy']['per_s_cpu']['best']:.0f}, "
                     f"{fcpu:.0f}; target {TARGET_EXTRACTION_FPS}: {_verdict(fps, fcpu, TARGET_EXTRACTION_FPS)}")  # fmt: skip
    fc = r.get("first_call", {})
    if "cold_cache_compiles" in fc:
        cold, warm = fc["cold_cache_compiles"], fc["warm_cache_loads"]
        lines.append(f"first call: {cold['first_build_and_reset_s']:.2f} s ({cold['first_build_and_reset_cpu_s']:.2f} s CPU) "
                     f"compiling, {warm['first_build_and_reset_s']:.2f} s ({warm['first_build_and_reset_cpu_s']:.2f} s CPU) "
                     "from the cache")  # fmt: skip
    return lines


if __name__ == "__main__":
    main()
