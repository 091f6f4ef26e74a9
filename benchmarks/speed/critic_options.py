"""What the discriminator's speed options cost in quality: seconds per ``train`` call against held-out separation.

Each configuration trains a fresh default discriminator (128, 128, 64, ReLU, dropout 0.2, λ = 2, batch 1 000 + 1 000,
replay of 3 iterations) for ``--calls`` ``train`` calls of 10 000 new policy pairs (the paper's iteration), on expert
pairs from the synthetic scenes and "policy" pairs that are other expert observations with the expert action plus
N(0, ``--action-noise``) noise (clipped to [-1, 1]): the discriminator has to learn which action fits an observation, the
signal the policy gets. Quality, on held-out pairs in eval mode: the Wasserstein estimate
``mean D(expert) - mean D(policy)`` and the AUC (probability that an expert pair outscores a policy pair). Each
configuration runs for ``--seeds`` seeds, so the spread between seeds of the reference says how large a difference
is noise. This measures the discriminator, not the policy's learning with that discriminator.

Configurations: ``reference`` (the default: hand-written exact gradients, 40 epochs of ceil(10 000 / 1 000) updates);
``bf16_matmul`` (``matmul_precision="medium"``); ``batches_per_epoch_5`` / ``_2`` (``n_batches_per_epoch``: 200 / 80
updates per call instead of 400); ``bf16_matmul_batches_5``; ``dropout_pcg64`` (``dropout_rng="pcg64"``: the same mask
distribution from another random stream); ``bf16_compute`` (``compute_dtype="bfloat16"``: bf16 operands for the
hand-written update's matrix products, float32 parameters and Adam); ``bf16_compute_pcg64`` (both).

Run: ``python benchmarks/speed/critic_options.py [--calls 3] [--seeds 2] [--out benchmarks/results/critic_options/...]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

import sb3_psgail

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator
from sb3_psgail.adversarial.inputs import demonstration_arrays
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes

CONFIGS: dict[str, dict[str, Any]] = {
    "reference": {},
    "bf16_matmul": {"matmul_precision": "medium"},
    "batches_per_epoch_5": {"n_batches_per_epoch": 5},
    "batches_per_epoch_2": {"n_batches_per_epoch": 2},
    "bf16_matmul_batches_5": {"matmul_precision": "medium", "n_batches_per_epoch": 5},
    "dropout_pcg64": {"dropout_rng": "pcg64"},
    "bf16_compute": {"compute_dtype": "bfloat16"},
    "bf16_compute_pcg64": {"compute_dtype": "bfloat16", "dropout_rng": "pcg64"},
}


def policy_like(obs: np.ndarray, acts: np.ndarray, noise: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Expert observations with perturbed expert actions: pairs that differ from the expert's only in the action."""
    return obs, np.clip(acts + rng.normal(0.0, noise, acts.shape), -1.0, 1.0).astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=3, help="train() calls (policy iterations) per run")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--action-noise", type=float, default=0.3)
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS))
    parser.add_argument("--out", default="benchmarks/results/critic_options/critic_options.json")
    args = parser.parse_args()
    th.set_num_threads(1)
    machine = machine_info(torch=th.__version__)

    scenes = synthetic_scenes(SyntheticConfig.large())
    obs, acts = demonstration_arrays(extract_demonstrations(scenes))
    rng = np.random.default_rng(0)
    order = rng.permutation(len(obs))
    held_out, train_rows = order[:5000], order[5000:]
    expert_obs, expert_acts = obs[train_rows], acts[train_rows]
    test_expert = obs[held_out[:2500]], acts[held_out[:2500]]
    test_policy = policy_like(obs[held_out[2500:]], acts[held_out[2500:]], args.action_noise, rng)

    runs: dict[str, list[dict[str, float]]] = {}
    for seed in range(args.seeds):
        for name in args.configs:  # configurations interleaved per seed: each sees the same spread of load
            options = dict(CONFIGS[name])
            precision = options.pop("matmul_precision", None)
            th.manual_seed(seed)
            discriminator = WGANGPDiscriminator(obs.shape[1], acts.shape[1])
            discriminator.fit_input_normalization(expert_obs, expert_acts)
            trainer = DiscriminatorTrainer(discriminator, expert_obs, expert_acts, device="cpu", seed=seed, **options)
            trainer.matmul_precision = precision
            data_rng = np.random.default_rng(100 + seed)
            cpu = 0.0
            for _ in range(args.calls):
                rows = data_rng.integers(0, len(expert_obs), 10_000)
                start = time.process_time()
                trainer.train(*policy_like(expert_obs[rows], expert_acts[rows], args.action_noise, data_rng))
                cpu += time.process_time() - start
            scores_expert = discriminator.predict_scores(*test_expert)
            scores_policy = discriminator.predict_scores(*test_policy)
            auc = float((scores_expert[:, None] > scores_policy[None, :]).mean())
            runs.setdefault(name, []).append(
                {
                    "seed": seed,
                    "cpu_s_per_train_call": cpu / args.calls,
                    "updates_per_call": trainer.n_updates / args.calls,
                    "held_out_wasserstein": float(scores_expert.mean() - scores_policy.mean()),
                    "held_out_auc": auc,
                }
            )
            print(name, runs[name][-1], flush=True)

    summary = {
        name: {
            key: float(np.mean([r[key] for r in results]))
            for key in ("cpu_s_per_train_call", "updates_per_call", "held_out_wasserstein", "held_out_auc")
        }
        for name, results in runs.items()
    }
    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "sb3_psgail": str(Path(sb3_psgail.__file__).parent),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": 1,
        "expert_pairs": len(expert_obs),
        "action_noise": args.action_noise,
        "mean_over_seeds": summary,
        "runs": runs,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
