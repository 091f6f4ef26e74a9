"""Seconds per PS-GAIL iteration under candidate discriminator settings, alternated on one model under the same load.

One model (the library defaults, synthetic large road, 10 scenes x 10 agents, one torch thread) runs iterations of
``--n-slots`` x ``--n-steps`` pairs; before each, the discriminator trainer's settings are switched to the next
candidate (epochs, updates per epoch, bf16 products, pcg64 dropout masks), so every candidate sees the same machine
load. Wall and CPU seconds are kept per iteration with the split into rollout, discriminator training and the rest
of ``train`` (TRPO and the value fit). The first iteration (lazy initialisation) is untimed.

Candidates are given as ``name=key:value,key:value`` (keys of the trainer: ``n_epochs``, ``n_batches_per_epoch``,
``compute_dtype``, ``dropout_rng``; of the model: ``batch_size``, ``fisher_sub_sampling_factor``); ``default`` is the
library default but for the value fit's minibatch, 1 000 here (``--batch-size``).

Run::

    python benchmarks/speed/iteration_candidates.py --threads 1 --iterations 2 \\
        --candidates default e10=n_epochs:10 e10_bf16=n_epochs:10,compute_dtype:bfloat16,dropout_rng:pcg64
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch as th

from provenance import git, machine_info
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.experts.demonstrations import extract_demonstrations

SETTABLE = ("n_epochs", "n_batches_per_epoch", "compute_dtype", "dropout_rng")
#: keys of the model (RecurrentTRPO): the value fit's minibatch and the Fisher products' sub-sampling
MODEL_SETTABLE = ("batch_size", "fisher_sub_sampling_factor")


def parse_candidate(text: str) -> tuple[str, dict[str, Any]]:
    """``name=key:value,...`` -> (name, settings); ``default`` alone is the library default."""
    name, _, spec = text.partition("=")
    settings: dict[str, Any] = {}
    for part in filter(None, spec.split(",")):
        key, _, value = part.partition(":")
        if key not in SETTABLE + MODEL_SETTABLE:
            raise SystemExit(f"candidate {text!r}: unknown key {key!r}; known: {SETTABLE + MODEL_SETTABLE}")
        settings[key] = None if value == "None" else (int(value) if value.isdigit() else value)
    return name, settings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=2, help="timed iterations per candidate")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--n-slots", type=int, default=100)
    parser.add_argument("--n-steps", type=int, default=100)
    parser.add_argument("--candidates", nargs="+", default=["default"])
    parser.add_argument("--batch-size", type=int, default=1000, help="the model's value-fit minibatch")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    machine = machine_info(torch=th.__version__)
    candidates = dict(parse_candidate(c) for c in args.candidates)

    scenes = synthetic_scenes(SyntheticConfig.large())
    env = DrivingVecEnv(scenes, n_slots=args.n_slots, agents_per_scene=10, horizon=200, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=args.n_steps, batch_size=args.batch_size, seed=0, device="cpu")
    trainer = model.discriminator_trainer
    defaults = {key: getattr(trainer, key) for key in SETTABLE}
    model_defaults = {key: getattr(model, key) for key in MODEL_SETTABLE}
    cpu: dict[str, float] = {}

    def timed(name: str, fn: Any) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            c = time.process_time()
            out = fn(*a, **k)
            cpu[name] = cpu.get(name, 0.0) + time.process_time() - c
            return out

        return wrapper

    model.collect_rollouts = timed("rollout", model.collect_rollouts)  # type: ignore[method-assign]
    trainer.train = timed("discriminator", trainer.train)
    model.train = timed("train_total", model.train)  # type: ignore[method-assign]
    batch = args.n_slots * args.n_steps
    model.learn(batch)  # warm-up
    records: dict[str, dict[str, list[float]]] = {name: {} for name in candidates}
    for _ in range(args.iterations):
        for name, settings in candidates.items():
            for key in SETTABLE:
                value = settings.get(key, defaults[key])
                setattr(trainer, key, getattr(th, value) if key == "compute_dtype" and isinstance(value, str) else value)
            for key in MODEL_SETTABLE:
                setattr(model, key, settings.get(key, model_defaults[key]))
            cpu.clear()
            w, c = time.perf_counter(), time.process_time()
            model.learn(batch, reset_num_timesteps=False)
            rec = records[name]
            rec.setdefault("iteration_wall_s", []).append(time.perf_counter() - w)
            rec.setdefault("iteration_cpu_s", []).append(time.process_time() - c)
            rec.setdefault("rollout_cpu_s", []).append(cpu["rollout"])
            rec.setdefault("discriminator_cpu_s", []).append(cpu["discriminator"])
            rec.setdefault("trpo_value_fit_cpu_s", []).append(cpu["train_total"] - cpu["discriminator"])
            print(name, {k: round(v[-1], 2) for k, v in rec.items()}, flush=True)
    result = {
        "command": shlex.join(["python", *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": args.threads,
        "batch_pairs": batch,
        "layout": f"{args.n_slots // 10} scenes x 10 agents, synthetic large road, {args.n_steps} steps",
        "candidates": {name: {k: str(v) for k, v in s.items()} for name, s in candidates.items()},
        "median": {name: {k: float(np.median(v)) for k, v in rec.items()} for name, rec in records.items()},
        "runs": records,
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    for name, med in result["median"].items():
        print(f"{name}: {med['iteration_cpu_s']:.2f} s CPU ({med['iteration_wall_s']:.2f} wall) per {batch} pairs")


if __name__ == "__main__":
    main()
