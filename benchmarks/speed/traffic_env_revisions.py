"""Traffic-v0 with learned traffic, old revision against this checkout: env steps per CPU second and same outputs.

The old revision's ``sb3_psgail`` is unpacked with ``git archive`` into a temporary folder (the repository is not
touched); each round runs one child process per revision (old, new, old, new, ... so that the machine's load hits both
alike), each importing its own package. A child builds ``gymnasium.make("sb3_psgail/Traffic-v0")`` on the default
synthetic recording (50-57 vehicles around every ego) with the PS-GAIL model as traffic, steps it with seeded random
ego actions and reports:

- ``env_steps_per_cpu_s``: the fastest of ``--repeats`` timed blocks of ``--steps`` steps, in this process's CPU time
  (one torch thread: what one free core gives), after 20 warm-up steps;
- ``digest``: SHA-256 of every observation, reward, termination flag and info of a separate ``--check-steps`` roll
  (episodes of 30 steps, so resets are inside it); equal digests mean the two revisions gave the same outputs.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/speed/traffic_env_revisions.py --base 55d0036 \\
        --out benchmarks/results/traffic_env_throughput/old_vs_new.json

``--bench simulator`` times ``Simulator.step`` instead (8 instances, 10 controlled vehicles each, features included),
the step that the traffic env now shares with it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve()
ROOT = HERE.parents[2]
sys.path.insert(0, str(HERE.parents[1]))
from provenance import git, machine_info  # noqa: E402

MODEL = "benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip"


def _digest_update(h: Any, obs: np.ndarray, reward: float, terminated: bool, truncated: bool, info: dict) -> None:
    h.update(np.asarray(obs).tobytes())
    h.update(json.dumps([reward, terminated, truncated, sorted((k, repr(v)) for k, v in info.items())]).encode())


def child_simulator(args: argparse.Namespace) -> dict[str, Any]:
    """``Simulator.step`` (features included) of 8 instances with 10 controlled vehicles each: steps per CPU second."""
    from sb3_psgail.data.synthetic import synthetic_scenes
    from sb3_psgail.sim.simulator import InstanceSpec, Simulator

    scenes = synthetic_scenes()
    sim = Simulator(scenes)
    horizon = args.steps + 20
    specs = []
    for k in range(8):
        start = 10 + 5 * k
        cand = sim.window_candidates(0, start, horizon, 5)
        specs.append(InstanceSpec(scene=0, start=start, controlled=cand[:10], horizon=horizon))
    rng = np.random.default_rng(0)
    n = sum(len(s.controlled) for s in specs)
    actions = rng.uniform(-1, 1, (horizon, 2, n))
    h = hashlib.sha256()
    best = np.inf
    for _ in range(args.repeats):
        state, _ = sim.reset(specs)
        for a in actions[:20]:
            state, res = sim.step(state, a[0], a[1])
        start_cpu = time.process_time()
        for a in actions[20:]:
            state, res = sim.step(state, a[0], a[1])
        best = min(best, time.process_time() - start_cpu)
        h.update(res.observation.tobytes())
        h.update(state.x.tobytes())
    return {"sim_steps_per_cpu_s": args.steps / best, "controlled": n, "digest": h.hexdigest()}


def child(args: argparse.Namespace) -> dict[str, Any]:
    if args.bench == "simulator":
        return child_simulator(args)
    import gymnasium as gym
    import torch as th

    th.set_num_threads(1)
    import sb3_psgail  # noqa: F401  (registers the env ids)
    from sb3_psgail.data.synthetic import synthetic_scenes
    from sb3_psgail.traffic import make_traffic

    scenes = synthetic_scenes()
    traffic = make_traffic(str(ROOT / args.model))
    kw = {"terminate_on_collision": False, "terminate_on_offroad": False}
    rng = np.random.default_rng(0)
    # same outputs: a roll with resets inside it
    env = gym.make("sb3_psgail/Traffic-v0", data=scenes, traffic=traffic, horizon=30, **kw)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=3)
    h.update(obs.tobytes())
    for _ in range(args.check_steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        _digest_update(h, obs, r, term, trunc, info)
        if term or trunc:
            obs, _ = env.reset()
            h.update(obs.tobytes())
    # speed: episodes of 100 steps
    env = gym.make("sb3_psgail/Traffic-v0", data=scenes, traffic=traffic, horizon=100, **kw)
    env.reset(seed=0)
    actions = rng.uniform(-1, 1, (args.steps, 2)).astype(np.float32)
    n_traffic: list[int] = []

    def block(n: int) -> None:
        for a in actions[:n]:
            _, _, term, trunc, info = env.step(a)
            n_traffic.append(info["n_traffic"])
            if term or trunc:
                env.reset()

    block(20)
    best = np.inf
    for _ in range(args.repeats):
        start = time.process_time()
        block(args.steps)
        best = min(best, time.process_time() - start)
    return {
        "env_steps_per_cpu_s": args.steps / best,
        "traffic_vehicles_per_ego_mean": float(np.mean(n_traffic)),
        "traffic_vehicles_per_ego_min": int(np.min(n_traffic)),
        "digest": h.hexdigest(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", default="55d0036", help="the old revision")
    p.add_argument("--model", default=MODEL)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=300, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=3, help="timed blocks per run (the fastest counts)")
    p.add_argument("--check-steps", type=int, default=100)
    p.add_argument("--out", default="benchmarks/results/traffic_env_throughput/old_vs_new.json")
    p.add_argument(
        "--bench",
        choices=("traffic", "simulator"),
        default="traffic",
        help="traffic: Traffic-v0 as above; simulator: Simulator.step with 80 controlled vehicles (the shared step)",
    )
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    commit = git("rev-parse", "HEAD")
    base = git("rev-parse", args.base)
    with tempfile.TemporaryDirectory() as tmp:
        old_root = Path(tmp) / "old"
        old_root.mkdir()
        archive = subprocess.run(["git", "archive", base, "sb3_psgail"], cwd=ROOT, check=True, capture_output=True).stdout
        tar_path = Path(tmp) / "old.tar"
        tar_path.write_bytes(archive)
        with tarfile.open(tar_path) as tar:
            tar.extractall(old_root, filter="data")
        trees = {"old": old_root, "new": ROOT}
        runs: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
        forwarded = ["--bench", args.bench, "--model", args.model, "--steps", str(args.steps), "--repeats", str(args.repeats),
                     "--check-steps", str(args.check_steps)]  # fmt: skip
        for r in range(args.rounds):
            for name, tree in trees.items():
                env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
                out = subprocess.run([sys.executable, str(HERE), "--child", *forwarded], cwd=ROOT, env=env,
                                     check=True, capture_output=True, text=True).stdout  # fmt: skip
                runs[name].append(json.loads(out.strip().splitlines()[-1]))
                print(r, name, runs[name][-1], flush=True)
    key = "env_steps_per_cpu_s" if args.bench == "traffic" else "sim_steps_per_cpu_s"
    best = {name: max(x[key] for x in rs) for name, rs in runs.items()}
    digests = {x["digest"] for rs in runs.values() for x in rs}
    import torch as th

    result = {
        "command": " ".join(["python", *sys.argv]),
        "git_commit": commit,
        "git_dirty": [ln for ln in git("status", "--porcelain").splitlines() if ln],
        "base_commit": base,
        "machine": machine_info(torch=th.__version__, torch_threads=1),
        "load_average_end": os.getloadavg(),
        "data": "synthetic_scenes() (the default SyntheticConfig)",
        "traffic_model": args.model,
        "runs": runs,
        "bench": args.bench,
        "best_" + key: best,
        "speedup_best": best["new"] / best["old"],
        "speedup_per_round": [n[key] / o[key] for o, n in zip(runs["old"], runs["new"], strict=True)],
        "same_outputs": len(digests) == 1,
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".json.tmp")
    tmp_path.write_text(json.dumps(result, indent=2))
    tmp_path.replace(path)
    print(json.dumps({k: result[k] for k in ("best_" + key, "speedup_best", "same_outputs")}))


if __name__ == "__main__":
    main()
