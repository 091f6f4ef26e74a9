"""Where one discriminator update's time goes: a torch profile of ``DiscriminatorTrainer.train`` at the paper's settings.

The same update as ``critic_update.py`` (1 000 expert + 1 000 policy pairs of 66 features + 2 actions, the default
discriminator, gradient penalty on 1 000 interpolates, Adam), hand-written ReLU gradients (the default path), one torch thread.
The operators are grouped into what an exact speed-up could still remove: matrix products (the arithmetic itself),
the dropout uniforms (torch's CPU generator draws 3 × 1 000 × 320 of them per update), element-wise mask and
activation work, and the rest (optimizer, clipping, indexing, statistics). The JSON records the per-update CPU time,
the share of each group and the top operators, so the floor of the exact path can be read off it.

Run: ``python benchmarks/speed/critic_profile.py [--updates 40] [--out benchmarks/results/critic_profile/...]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator

GROUPS = {
    "matrix_products": ("aten::mm", "aten::addmm"),
    "dropout_uniforms": ("aten::uniform_",),
    "elementwise": (
        "aten::mul",
        "aten::mul_",
        "aten::sub",
        "aten::add_",
        "aten::floor_",
        "aten::threshold_backward",
        "aten::div",
        "aten::sqrt",
        "aten::pow",
        "aten::clamp",
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=40, help="discriminator updates in the profiled call")
    parser.add_argument("--out", default="benchmarks/results/critic_profile/critic_profile.json")
    args = parser.parse_args()
    th.set_num_threads(1)
    rng = np.random.default_rng(0)
    expert = rng.normal(1.0, 1.0, (20_000, 66)).astype(np.float32), rng.uniform(-1, 1, (20_000, 2)).astype(np.float32)
    policy = rng.normal(-1.0, 1.0, (10_000, 66)).astype(np.float32), rng.uniform(-1, 1, (10_000, 2)).astype(np.float32)
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(66, 2)
    discriminator.fit_input_normalization(*expert)
    trainer = DiscriminatorTrainer(
        discriminator, *expert, n_epochs=1, n_batches_per_epoch=args.updates, batch_size=2000, seed=0
    )
    trainer.train(*policy)  # warm-up
    start = time.process_time()
    trainer.train(*policy)
    cpu_ms = (time.process_time() - start) / args.updates * 1e3
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        trainer.train(*policy)
    ops = {e.key: e.self_cpu_time_total for e in prof.key_averages()}
    total = sum(ops.values())
    shares = {group: sum(ops.get(name, 0.0) for name in names) / total for group, names in GROUPS.items()}
    shares["rest"] = 1.0 - sum(shares.values())
    top = sorted(ops.items(), key=lambda kv: -kv[1])[:15]
    report = {
        "command": " ".join(["python", *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "machine": machine_info(torch=th.__version__),
        "updates": args.updates,
        "cpu_ms_per_update_unprofiled": cpu_ms,
        "cpu_s_for_400_updates": cpu_ms * 0.4,
        "share_of_profiled_self_cpu": shares,
        "top_operators_ms_per_update": {name: t / 1e3 / args.updates for name, t in top},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: report[k] for k in ("cpu_ms_per_update_unprofiled", "share_of_profiled_self_cpu")}, indent=2))


if __name__ == "__main__":
    main()
