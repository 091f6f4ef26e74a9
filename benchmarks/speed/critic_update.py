"""Cost of one discriminator update at the paper's settings: the hand-written ReLU gradients against the autograd reference.

One update: 1 000 expert + 1 000 policy pairs of 66 features + 2 actions, the default discriminator (128, 128, 64, ReLU,
dropout 0.2), gradient penalty λ = 2 on 1 000 interpolates, clipping, one Adam step. Both paths run in the same
process, in alternating rounds of ``--updates`` updates each (the machine is shared: alternating exposes both to the
same load), from the same initial discriminator and seed, so the JSON also records how far apart their parameters end up.
CPU time (``process_time``) is reported next to wall time because it is far less sensitive to other processes.

Run: ``python benchmarks/speed/critic_update.py [--rounds 6] [--updates 40] [--out benchmarks/results/critic_update/...]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

import sb3_psgail

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=6, help="alternating timed rounds per path")
    parser.add_argument("--updates", type=int, default=40, help="discriminator updates per round")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", default="benchmarks/results/critic_update/critic_update.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    machine = machine_info(torch=th.__version__)

    rng = np.random.default_rng(0)
    expert = rng.normal(1.0, 1.0, (20_000, 66)).astype(np.float32), rng.uniform(-1, 1, (20_000, 2)).astype(np.float32)
    policy = rng.normal(-1.0, 1.0, (10_000, 66)).astype(np.float32), rng.uniform(-1, 1, (10_000, 2)).astype(np.float32)
    trainers = {}
    for path in ("autograd", "fused"):
        th.manual_seed(0)
        discriminator = WGANGPDiscriminator(66, 2)
        discriminator.fit_input_normalization(*expert)
        trainer = DiscriminatorTrainer(
            discriminator, *expert, n_epochs=1, n_batches_per_epoch=args.updates, batch_size=2000, device="cpu", seed=0
        )
        trainer.fused_relu_gradients = path == "fused"
        trainer.train(*policy)  # warm-up round (not timed)
        trainers[path] = trainer
    wall: dict[str, list[float]] = {path: [] for path in trainers}
    cpu: dict[str, list[float]] = {path: [] for path in trainers}
    for _ in range(args.rounds):
        for path, trainer in trainers.items():
            w, c = time.perf_counter(), time.process_time()
            trainer.train(*policy)
            wall[path].append((time.perf_counter() - w) / args.updates * 1e3)
            cpu[path].append((time.process_time() - c) / args.updates * 1e3)
    params = {path: th.cat([p.detach().flatten() for p in t.discriminator.parameters()]) for path, t in trainers.items()}
    n_updates = trainers["fused"].n_updates

    def summary(values: list[float]) -> dict[str, float]:
        return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}

    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "sb3_psgail": str(Path(sb3_psgail.__file__).parent),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": args.threads,
        "ms_per_update_cpu": {path: summary(v) for path, v in cpu.items()},
        "ms_per_update_wall": {path: summary(v) for path, v in wall.items()},
        "autograd_over_fused_cpu_median": float(np.median(cpu["autograd"]) / np.median(cpu["fused"])),
        "autograd_over_fused_wall_median": float(np.median(wall["autograd"]) / np.median(wall["fused"])),
        "seconds_for_400_updates_cpu_median": {path: float(np.median(v)) * 400 / 1e3 for path, v in cpu.items()},
        "max_abs_param_difference_after_updates": {
            "updates": n_updates,
            "value": float((params["fused"] - params["autograd"]).abs().max()),
            "param_abs_max": float(params["autograd"].abs().max()),
        },
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
