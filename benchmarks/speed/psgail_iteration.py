"""Seconds per PS-GAIL iteration at the paper's batch (10 000 pairs: rollout + 40 discriminator epochs + TRPO), with breakdown.

Targets: at most 10 s per iteration on this 2-core machine (issue 4); at most 3 s on one torch thread (issue 10).
``--critic-path both`` alternates iterations between the discriminator's hand-written ReLU gradients (``fused``, the
default) and the autograd reference with the double backward (``autograd``) in one process, so that both are timed
under the same load; the JSON then has one breakdown per path and their ratio. ``--critic-path options`` alternates the
exact default (``fused``) with the discriminator's opt-in speed options on the same model: ``pcg64``
(``dropout_rng="pcg64"``), ``bf16`` (``compute_dtype=bfloat16``, changes the maths) and ``bf16_pcg64``.
``peak_rss_mib`` is the process's peak resident memory at the end (e.g. with ``--n-steps 400``: the 40 000-pair
fine-tune iteration).

Run: ``python benchmarks/speed/psgail_iteration.py [--iterations 3] [--threads 1] [--critic-path both] [--out ...json]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

import sb3_psgail

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.experts.demonstrations import extract_demonstrations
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
    parser.add_argument(
        "--iterations", type=int, default=3, help="timed iterations per discriminator path (after one warm-up)"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--n-slots", type=int, default=100)
    parser.add_argument("--n-steps", type=int, default=100)
    parser.add_argument("--agents-per-scene", type=int, default=10)
    parser.add_argument("--critic-path", choices=["fused", "autograd", "both", "options"], default="fused")
    parser.add_argument("--device", default="cpu", help="torch device of the policy and the discriminator (cpu, cuda)")
    parser.add_argument("--out", default="benchmarks/results/psgail_iteration/psgail_iteration.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    machine = machine_info(torch=th.__version__)

    scenes = synthetic_scenes(SyntheticConfig.large())
    env = DrivingVecEnv(scenes, n_slots=args.n_slots, agents_per_scene=args.agents_per_scene, horizon=200, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=args.n_steps, batch_size=1000, seed=0, device=args.device)
    timer = Timer()
    model.collect_rollouts = timer.wrap("rollout", model.collect_rollouts)  # type: ignore[method-assign]
    assert model.discriminator_trainer is not None
    trainer = model.discriminator_trainer
    trainer.train = timer.wrap("critic_40_epochs", trainer.train)  # type: ignore[method-assign]
    model.train = timer.wrap("train_total", model.train)  # type: ignore[method-assign]
    batch = args.n_slots * args.n_steps
    path_options: dict[str, dict[str, object]] = {
        "fused": {},
        "autograd": {},
        "pcg64": {"dropout_rng": "pcg64"},
        "bf16": {"compute_dtype": th.bfloat16},
        "bf16_pcg64": {"dropout_rng": "pcg64", "compute_dtype": th.bfloat16},
    }
    paths = {"both": ["fused", "autograd"], "options": ["fused", "pcg64", "bf16", "bf16_pcg64"]}.get(
        args.critic_path, [args.critic_path]
    )
    model.learn(batch)  # warm-up iteration (lazy torch init, first projections)
    per_path: dict[str, dict[str, list[float]]] = {path: {} for path in paths}
    for _ in range(args.iterations):
        for path in paths:  # alternate, so that both paths see the same load
            trainer.fused_relu_gradients = path != "autograd"
            trainer.dropout_rng = str(path_options[path].get("dropout_rng", "torch"))
            trainer.compute_dtype = path_options[path].get("compute_dtype")  # type: ignore[assignment]
            timer.wall.clear()
            timer.cpu.clear()
            w, c = time.perf_counter(), time.process_time()
            model.learn(batch, reset_num_timesteps=False)
            record = per_path[path]
            record.setdefault("iteration_s", []).append(time.perf_counter() - w)
            record.setdefault("iteration_cpu_s", []).append(time.process_time() - c)
            for key, values in (("rollout_s", timer.wall["rollout"]), ("critic_s", timer.wall["critic_40_epochs"])):
                record.setdefault(key, []).append(values[0])
            record.setdefault("critic_cpu_s", []).append(timer.cpu["critic_40_epochs"][0])
            record.setdefault("trpo_and_value_fit_s", []).append(
                timer.wall["train_total"][0] - timer.wall["critic_40_epochs"][0]
            )

    results = {
        path: {
            "seconds_per_iteration": float(np.mean(record["iteration_s"])),
            "breakdown_mean_s": {k: float(np.mean(v)) for k, v in record.items()},
            "best_s": {k: float(np.min(v)) for k, v in record.items()},
            "hours_for_1200_iterations": float(np.mean(record["iteration_s"])) * 1200 / 3600,
        }
        for path, record in per_path.items()
    }
    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "sb3_psgail": str(Path(sb3_psgail.__file__).parent),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": args.threads,
        "batch_pairs": batch,
        "layout": f"{args.n_slots // args.agents_per_scene} scenes x {args.agents_per_scene} agents",
        "critic_updates_per_iteration": trainer.n_epochs * math.ceil(batch / (trainer.batch_size // 2)),
        "paths": results,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "target_s": 3.0,
    }
    if paths == ["fused", "autograd"]:
        fused, ref = per_path["fused"], per_path["autograd"]
        result["autograd_over_fused"] = {
            "critic_cpu_s_median": float(np.median(ref["critic_cpu_s"]) / np.median(fused["critic_cpu_s"])),
            "critic_s_median": float(np.median(ref["critic_s"]) / np.median(fused["critic_s"])),
            "iteration_s_median": float(np.median(ref["iteration_s"]) / np.median(fused["iteration_s"])),
        }
    if len(paths) > 2:
        fused = per_path["fused"]
        result["fused_over_option"] = {
            path: {
                "critic_cpu_s_median": float(np.median(fused["critic_cpu_s"]) / np.median(per_path[path]["critic_cpu_s"])),
                "iteration_s_median": float(np.median(fused["iteration_s"]) / np.median(per_path[path]["iteration_s"])),
            }
            for path in paths[1:]
        }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    for path, res in results.items():
        total = res["seconds_per_iteration"]
        verdict = "meets" if total <= 3.0 else "misses"
        print(f"{path}: {total:.2f} s per iteration of {batch} pairs: {verdict} the 3 s target")


if __name__ == "__main__":
    main()
