"""Simulator throughput: controlled-agent steps per second (features included) and expert extraction frames per second.

Measures, on one thread (OMP/MKL/OPENBLAS_NUM_THREADS=1):

- agent-steps/s of :meth:`Simulator.step` (dynamics, replay, projection and all 66 features) with 1, 10, 50 and 100
  controlled vehicles in ONE scene of at least 150 vehicles on a 5-lane road, driven by uniform random actions;
- frames/s of :func:`extract_demonstrations` on the largest real CommonRoad scene (USA_US101-23_1_T-1.xml);
- the same agent-steps/s for highway-env (``highway-fast-v0``, 20-cell lidar, continuous actions, 10 Hz) as the peer,
  run by ``highway_env_peer.py`` in a venv of its own, since highway-env needs gymnasium >= 1.0 and must not become a
  dependency;
- a cProfile of the simulator at 100 controlled vehicles.

The machine may be shared, so every figure is the best of several runs; the median and the CPU-time rate (steps per
second of this process's CPU time, which other processes do not inflate) are recorded beside it. Targets (one core):
>= 50 000 agent-steps/s at 100 controlled, >= 1 000 extraction frames/s.

Usage::

    python benchmarks/speed/sim_throughput.py                      # builds the peer venv under .sb3_psgail_cache/ once
    python benchmarks/speed/sim_throughput.py --peer-venv PATH     # reuse (or create) the peer venv at PATH
    python benchmarks/speed/sim_throughput.py --no-peer --repeats 3
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported: the targets are for one core

import argparse
import cProfile
import io
import json
import pstats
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
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.simulator import InstanceSpec, Simulator

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PEER_VENV = ROOT / ".sb3_psgail_cache" / "highway_env_peer_venv"
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "sim_throughput" / "sim_throughput.json"
DEFAULT_DATA = ROOT / ".." / "shared" / "data" / "ngsim_us101_commonroad"
BIGGEST_SCENE = "USA_US101-23_1_T-1.xml"
TARGET_AGENT_STEPS = 50_000  # at 100 controlled vehicles
TARGET_EXTRACTION_FPS = 1_000
PRIME_STEPS = 2  # frames of history before the start (the temporal features need two)


# ----------------------------------------------------------------------------------------------------------------------
# provenance
# ----------------------------------------------------------------------------------------------------------------------
# scenes
def bench_scenes(names: list[str], cache: Path) -> tuple[dict[str, Scene], dict[str, str]]:
    """The scenes to step, by name, and for those that could not be built, why."""
    scenes: dict[str, Scene] = {}
    failed: dict[str, str] = {}
    for name in names:
        try:
            if name == "straight150":
                scenes[name] = make_straight_road_scene(150, 400, num_lanes=5)
            elif name == "synthetic_large":
                from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    scenes[name] = synthetic_scenes(SyntheticConfig.large(), cache_dir=cache)[0]
            else:
                raise ValueError(f"unknown scene {name!r}")
        except Exception as exc:  # recorded in the JSON: one missing scene must not lose the other measurements
            failed[name] = f"{type(exc).__name__}: {exc}"
    return scenes, failed


def pick_window(sim: Simulator, horizon: int, need: int) -> tuple[int, np.ndarray]:
    """The first start frame with at least ``need`` vehicles present over the whole window, and those vehicles."""
    scene = sim.scenes[0]
    for start in range(PRIME_STEPS, scene.num_frames - horizon):
        cand = sim.window_candidates(0, start, horizon, PRIME_STEPS)
        if len(cand) >= need:
            return start, cand
    raise ValueError(f"scene {scene.scene_id!r} never has {need} vehicles present for {horizon} steps")


# ----------------------------------------------------------------------------------------------------------------------
# measurements
def _best(rates: list[float]) -> dict[str, float]:
    return {"best": max(rates), "median": float(np.median(rates)), "worst": min(rates)}


def measure_steps(sim: Simulator, num_controlled: int, steps: int, repeats: int, seed: int = 0) -> dict[str, Any]:
    """Agent-steps/s of ``steps`` simulator steps from a reset (reset untimed), best of ``repeats``."""
    rng = np.random.default_rng(seed)
    start, cand = pick_window(sim, steps, num_controlled)
    controlled = np.sort(rng.choice(cand, num_controlled, replace=False))
    spec = InstanceSpec(0, start, controlled, steps)
    wall, cpu, reset_s = [], [], []
    for _ in range(repeats):
        accel, turn = dynamics.denormalize_action(rng.uniform(-1, 1, (steps, num_controlled, 2)), sim.dynamics_config)
        t0 = time.perf_counter()
        state, _ = sim.reset([spec])
        reset_s.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(steps):
            state, _ = sim.step(state, accel[k], turn[k])
        wall.append(num_controlled * steps / (time.perf_counter() - t0))
        cpu.append(num_controlled * steps / max(time.process_time() - c0, 1e-9))
    return {
        "controlled": num_controlled,
        "vehicles_in_instance": int(state.num_vehicles),
        "max_present": int(state.present.sum()),
        "start_frame": start,
        "steps_per_run": steps,
        "repeats": repeats,
        "agent_steps_per_s": _best(wall),
        "agent_steps_per_s_cpu": _best(cpu),
        "reset_s_best": min(reset_s),
    }


def load_real_scene(data_dir: Path) -> tuple[Scene | None, str]:
    """The largest real CommonRoad scene, or None and the reason it could not be loaded."""
    path = data_dir / BIGGEST_SCENE
    if not path.is_file():
        return None, f"{path} not found"
    try:
        from sb3_psgail.data.commonroad import load_commonroad

        return load_commonroad(path), str(path.resolve())
    except Exception as exc:
        return None, f"commonroad loader unavailable ({type(exc).__name__}: {exc})"


def measure_extraction(scene: Scene, repeats: int) -> dict[str, Any]:
    """Frames/s of :func:`extract_demonstrations` on one scene (simulator built once, outside the timing)."""
    t0, c0 = time.perf_counter(), time.process_time()
    sim = Simulator([scene])
    build_wall, build_cpu = time.perf_counter() - t0, time.process_time() - c0
    wall, cpu = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short vehicles are skipped with a warning
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            out = extract_demonstrations([scene], simulator=sim, return_report=True)
            wall.append(time.perf_counter() - t0)
            cpu.append(max(time.process_time() - c0, 1e-9))
    assert isinstance(out, tuple)
    report = out[1]
    best = min(wall)
    return {
        "scene": scene.scene_id,
        "source": scene.source,
        "num_frames": scene.num_frames,
        "num_vehicles": scene.num_vehicles,
        "vehicle_frames_present": int(scene.present.sum()),
        "pairs": report.num_pairs,
        "repeats": repeats,
        "extract_s": {"best": best, "median": float(np.median(wall)), "worst": max(wall)},
        "frames_per_s": _best([scene.num_frames / w for w in wall]),
        "frames_per_s_cpu": _best([scene.num_frames / c for c in cpu]),
        "pairs_per_s_best": report.num_pairs / best,
        "simulator_build_s": {"wall": build_wall, "cpu": build_cpu},
        "frames_per_s_including_build": scene.num_frames / (best + build_wall),
    }


def profile_steps(sim: Simulator, num_controlled: int, steps: int, top: int = 15) -> dict[str, Any]:
    """cProfile of ``steps`` simulator steps; the ``top`` functions by own time."""
    rng = np.random.default_rng(1)
    start, cand = pick_window(sim, steps, num_controlled)
    state, _ = sim.reset([InstanceSpec(0, start, np.sort(rng.choice(cand, num_controlled, replace=False)), steps)])
    accel, turn = dynamics.denormalize_action(rng.uniform(-1, 1, (steps, num_controlled, 2)), sim.dynamics_config)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(steps):
        state, _ = sim.step(state, accel[k], turn[k])
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, func), (_, ncalls, tottime, cumtime, _) in stats.stats.items():  # type: ignore[attr-defined]
        rows.append(
            {
                "function": f"{Path(file).name}:{line}({func})",
                "ncalls": ncalls,
                "tottime_us_per_step": 1e6 * tottime / steps,
                "cumtime_us_per_step": 1e6 * cumtime / steps,
            }
        )
    rows.sort(key=lambda r: -r["tottime_us_per_step"])
    total = sum(r["tottime_us_per_step"] for r in rows)
    by_cum = sorted(rows, key=lambda r: -r["cumtime_us_per_step"])
    return {"controlled": num_controlled, "steps": steps, "total_us_per_step": total, "top_by_tottime": rows[:top],
            "top_by_cumtime": by_cum[:top]}  # fmt: skip


# ----------------------------------------------------------------------------------------------------------------------
# the highway-env peer
def _run(cmd: list[str], timeout: float, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, check=False)


def ensure_peer_venv(venv: Path) -> tuple[Path | None, dict[str, Any]]:
    """A venv with highway-env (and without torch): reused when it imports highway_env, else created.

    :return: its interpreter (None on failure) and a record of what was done
    """
    py = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    record: dict[str, Any] = {"venv": str(venv)}
    check = [str(py), "-c", "import highway_env, gymnasium; print(gymnasium.__version__)"]
    if py.exists() and _run(check, 120).returncode == 0:
        record["created"] = False
    else:
        record["created"] = True
        steps = (
            [sys.executable, "-m", "venv", str(venv)],
            [str(py), "-m", "pip", "install", "--disable-pip-version-check", "-q", "highway-env"],
        )
        for cmd in steps:
            proc = _run(cmd, 1800)
            if proc.returncode != 0:
                record["error"] = f"{shlex.join(cmd)} failed ({proc.returncode}): {(proc.stderr or proc.stdout)[-2000:]}"
                return None, record
        if (res := _run(check, 120)).returncode != 0:
            record["error"] = f"highway_env does not import in the new venv: {res.stderr[-2000:]}"
            return None, record
    has_torch = _run([str(py), "-c", "import importlib.util as u, sys; sys.exit(u.find_spec('torch') is None)"], 120)
    record["torch_installed"] = has_torch.returncode == 0  # highway-env does not need it; it must not come along
    return py, record


def run_peer(py: Path, controlled: list[int], steps: int, repeats: int, timeout: float) -> dict[str, Any]:
    """Run highway_env_peer.py with the peer interpreter and read its JSON."""
    with tempfile.TemporaryDirectory(prefix="sb3_psgail_peer_") as tmp:
        out = Path(tmp) / "peer.json"
        cmd = [str(py), str(ROOT / "benchmarks" / "speed" / "highway_env_peer.py"), "--controlled", *map(str, controlled),
               "--steps", str(steps), "--repeats", str(repeats), "--vehicles", "150", "--lanes", "5",
               "--output", str(out)]  # fmt: skip
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        try:
            proc = _run(cmd, timeout, env)
        except subprocess.TimeoutExpired:
            return {"command": shlex.join(cmd), "error": f"timed out after {timeout} s"}
        if proc.returncode != 0 or not out.exists():
            return {"command": shlex.join(cmd), "error": f"exit {proc.returncode}: {proc.stderr[-2000:]}"}
        result = json.loads(out.read_text())
    result["command"] = shlex.join(cmd)
    return result


# ----------------------------------------------------------------------------------------------------------------------
def _timed(label: str, fn: Callable[[], Any]) -> Any:
    t0 = time.perf_counter()
    out = fn()
    print(f"  [{label}: {time.perf_counter() - t0:.1f} s]", flush=True)
    return out


def summarise(result: dict[str, Any]) -> list[str]:
    """Human-readable lines: where each figure stands against its target and the peer."""
    lines = []
    peer = {r["controlled"]: r for r in result.get("peer", {}).get("results", [])}
    for name, rows in result["sim"].items():
        lines.append(f"simulator on {name}:")
        for r in rows:
            k, best, cpu = r["controlled"], r["agent_steps_per_s"]["best"], r["agent_steps_per_s_cpu"]["best"]
            line = f"  controlled={k:4d}  {best:10.0f} agent-steps/s (best wall)  {cpu:10.0f} (best CPU-time)"
            if k in peer:
                p = peer[k]["agent_steps_per_s_best"]
                line += f"  highway-env {p:8.1f}  ratio x{best / p:.0f}"
            if k == 100:
                line += f"  target {TARGET_AGENT_STEPS}: {'MET' if best >= TARGET_AGENT_STEPS else 'NOT met'} (wall)"
                line += f", {'MET' if cpu >= TARGET_AGENT_STEPS else 'NOT met'} (CPU)"
            lines.append(line)
    ex = result.get("extraction", {})
    if "frames_per_s" in ex:
        fps, fcpu = ex["frames_per_s"]["best"], ex["frames_per_s_cpu"]["best"]
        lines.append(
            f"expert extraction on {ex['scene']} ({ex['num_frames']} frames, {ex['vehicle_frames_present']} vehicle-frames): "
            f"{fps:.0f} frames/s (best wall), {fcpu:.0f} (best CPU-time), {ex['pairs_per_s_best']:.0f} pairs/s; "
            f"target {TARGET_EXTRACTION_FPS}: {'MET' if fps >= TARGET_EXTRACTION_FPS else 'NOT met'} (wall)"
        )
    if "error" in result.get("peer", {}):
        lines.append(f"highway-env peer: {result['peer']['error']}")
    return lines


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controlled", type=int, nargs="+", default=[1, 10, 50, 100])
    parser.add_argument("--steps", type=int, default=100, help="simulator steps per timed run")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per figure (the best is kept)")
    parser.add_argument("--scenes", nargs="+", default=["straight150", "synthetic_large"],
                        help="straight150: make_straight_road_scene(150, 400, num_lanes=5); synthetic_large: "
                             "SyntheticConfig.large()")  # fmt: skip
    parser.add_argument("--data-dir", type=Path, default=DEFAULT_DATA, help="folder of the CommonRoad scenes")
    parser.add_argument("--peer-venv", type=Path, default=DEFAULT_PEER_VENV, help="venv for highway-env (made if absent)")
    parser.add_argument("--no-peer", action="store_true", help="skip the highway-env measurement")
    parser.add_argument("--peer-steps", type=int, default=30, help="highway-env steps per timed run")
    parser.add_argument("--peer-repeats", type=int, default=3)
    parser.add_argument("--peer-timeout", type=float, default=3600.0, help="seconds")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args(argv)

    result: dict[str, Any] = {
        "command": shlex.join([sys.executable, *sys.argv]) if argv is None else shlex.join(["sim_throughput", *argv]),
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty_package_files": git("status", "--porcelain", "--", "sb3_psgail").splitlines(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine_info(),
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "targets": {"agent_steps_per_s_at_100": TARGET_AGENT_STEPS, "extraction_frames_per_s": TARGET_EXTRACTION_FPS},
        "actions": "uniform random in [-1, 1], denormalised to [-4, 4] m/s² and [-0.15, 0.15] rad/s",
        "sim": {},
    }
    print("simulator", flush=True)
    scenes, failed = bench_scenes(args.scenes, ROOT / ".sb3_psgail_cache" / "synthetic")
    result["scenes_failed"] = failed
    result["scenes"] = {n: {"num_vehicles": s.num_vehicles, "num_frames": s.num_frames, "num_lanes": s.roadway.num_lanes}
                        for n, s in scenes.items()}  # fmt: skip
    for name, scene in scenes.items():
        sim = Simulator([scene])
        rows = []
        for k in args.controlled:
            rows.append(measure_steps(sim, k, args.steps, args.repeats))
            print(f"  {name} controlled={k}: {rows[-1]['agent_steps_per_s']['best']:.0f} agent-steps/s", flush=True)
        result["sim"][name] = rows
    if "straight150" in scenes:
        result["profile"] = profile_steps(Simulator([scenes["straight150"]]), 100, args.steps)

    print("expert extraction", flush=True)
    real, where = load_real_scene(args.data_dir)
    if real is None:
        result["extraction_note"] = f"measured on a synthetic scene instead: {where}"
        real = make_straight_road_scene(57, 141, num_lanes=6)
    result["extraction"] = measure_extraction(real, args.repeats)

    if not args.no_peer:
        print("highway-env peer", flush=True)
        py, record = ensure_peer_venv(args.peer_venv)
        result["peer_venv"] = record
        if py is None:
            result["peer"] = {"error": f"peer venv could not be built: {record.get('error')}"}
        else:
            result["peer"] = _timed(
                "peer run", lambda: run_peer(py, args.controlled, args.peer_steps, args.peer_repeats, args.peer_timeout)
            )
    if hasattr(os, "getloadavg"):
        result["machine"]["load_average_at_end"] = os.getloadavg()
    result["summary"] = summarise(result)
    print("\n".join(result["summary"]))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(f"wrote {args.output}")
    return result


if __name__ == "__main__":
    main()
