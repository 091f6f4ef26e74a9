"""Discriminator update speed-ups side by side: the previous code, today's exact default and the two opt-in options.

One update at the paper's settings (1 000 expert + 1 000 policy pairs of 66 features + 2 actions, the default discriminator
128-128-64 ReLU with dropout 0.2, gradient penalty λ = 2 on 1 000 interpolates, clipping, one Adam step), hand-written
ReLU gradients, one torch thread. Variants, each its own :class:`DiscriminatorTrainer` from the same initial discriminator
and seed:

- ``previous``: ``DiscriminatorTrainer`` of the base revision (``--base``, default the commit before these speed-ups), its
  module loaded from ``git show`` into this process;
- ``exact``: today's default (the same maths; reused buffers, fewer element-wise passes for the masks);
- ``pcg64``: ``dropout_rng="pcg64"`` (the same mask distribution from numpy's PCG64 bits, another stream);
- ``bf16``: ``compute_dtype="bfloat16"`` (bf16 matrix products: CHANGES THE MATHS);
- ``bf16_pcg64``: both options.

The variants run in alternating rounds of ``--updates`` updates each, so that all see the same machine load (it is
shared); CPU time (``process_time``) is reported next to wall time. After the rounds the JSON records whether
``exact`` and ``previous`` ended with bitwise identical parameters (they must) and how far the others are from them.

Run: ``python benchmarks/speed/critic_speed.py [--rounds 6] [--updates 40] [--out benchmarks/results/critic_speed/...]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

import sb3_psgail

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import ROOT, git, machine_info
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator

VARIANTS: dict[str, dict[str, Any]] = {
    "previous": {},
    "exact": {},
    "pcg64": {"dropout_rng": "pcg64"},
    "bf16": {"compute_dtype": "bfloat16"},
    "bf16_pcg64": {"compute_dtype": "bfloat16", "dropout_rng": "pcg64"},
}


def previous_critic_module(revision: str) -> types.ModuleType:
    """``sb3_psgail/adversarial/discriminator.py`` of ``revision``, executed as a module of its own."""
    source = subprocess.run(
        ["git", "show", f"{revision}:sb3_psgail/adversarial/discriminator.py"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    module = types.ModuleType("previous_critic")
    exec(compile(source, f"{revision}:sb3_psgail/adversarial/discriminator.py", "exec"), module.__dict__)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=6, help="alternating timed rounds per variant")
    parser.add_argument("--updates", type=int, default=40, help="discriminator updates per round")
    parser.add_argument("--base", default="805cfda", help="revision of the 'previous' variant")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--out", default="benchmarks/results/critic_speed/critic_speed.json")
    args = parser.parse_args()
    th.set_num_threads(1)
    machine = machine_info(torch=th.__version__)
    previous = previous_critic_module(args.base)

    rng = np.random.default_rng(0)
    expert = rng.normal(1.0, 1.0, (20_000, 66)).astype(np.float32), rng.uniform(-1, 1, (20_000, 2)).astype(np.float32)
    policy = rng.normal(-1.0, 1.0, (10_000, 66)).astype(np.float32), rng.uniform(-1, 1, (10_000, 2)).astype(np.float32)
    trainers: dict[str, Any] = {}
    for name in args.variants:
        th.manual_seed(0)
        discriminator = WGANGPDiscriminator(66, 2)
        discriminator.fit_input_normalization(*expert)
        common = {"n_epochs": 1, "n_batches_per_epoch": args.updates, "batch_size": 2000, "device": "cpu", "seed": 0}
        if name == "previous":
            old_critic = previous.WGANGPDiscriminator(66, 2)
            old_critic.load_state_dict(discriminator.state_dict())
            trainer = previous.DiscriminatorTrainer(old_critic, *expert, **common)
        else:
            trainer = DiscriminatorTrainer(discriminator, *expert, **common, **VARIANTS[name])
        trainer.train(*policy)  # warm-up round (not timed)
        trainers[name] = trainer
    wall: dict[str, list[float]] = {name: [] for name in trainers}
    cpu: dict[str, list[float]] = {name: [] for name in trainers}
    for _ in range(args.rounds):
        for name, trainer in trainers.items():
            w, c = time.perf_counter(), time.process_time()
            trainer.train(*policy)
            wall[name].append((time.perf_counter() - w) / args.updates * 1e3)
            cpu[name].append((time.process_time() - c) / args.updates * 1e3)
    params = {name: th.cat([p.detach().flatten() for p in t.discriminator.parameters()]) for name, t in trainers.items()}
    reference = "previous" if "previous" in params else next(iter(params))

    def summary(values: list[float]) -> dict[str, float]:
        return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}

    base_cpu = float(np.median(cpu[reference]))
    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        "base_revision": args.base,
        "sb3_psgail": str(Path(sb3_psgail.__file__).parent),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": 1,
        "updates_timed_per_variant": args.rounds * args.updates,
        "ms_per_update_cpu": {name: summary(v) for name, v in cpu.items()},
        "ms_per_update_wall": {name: summary(v) for name, v in wall.items()},
        "cpu_speedup_over_" + reference: {name: base_cpu / float(np.median(v)) for name, v in cpu.items()},
        "seconds_for_400_updates_cpu_median": {name: float(np.median(v)) * 400 / 1e3 for name, v in cpu.items()},
        "params_after_all_updates": {
            "updates": trainers[reference].n_updates,
            "param_abs_max": float(params[reference].abs().max()),
            "bitwise_equal_to_" + reference: {name: bool(th.equal(p, params[reference])) for name, p in params.items()},
            "max_abs_difference_to_" + reference: {
                name: float((p - params[reference]).abs().max()) for name, p in params.items()
            },
        },
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("ms_per_update_cpu", "params_after_all_updates")}, indent=2))


if __name__ == "__main__":
    main()
