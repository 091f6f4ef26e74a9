"""CPU cost of the discriminator of windows (``discriminator_sequence_length``) against the per-pair one, side by side.

One iteration of the long-horizon ablation's budget, its discriminator part: ``DiscriminatorTrainer.train`` on a
rollout of 40 steps x 200 slots (8 000 new samples, 10 epochs of batches of 1 000, replay of 3 iterations) against
20 000 expert pairs in tracks of 100, and the reward's scoring of 200 slots per step for 40 steps. The inputs are
random (the cost does not depend on the values): 66 features and 2 actions. Times are CPU seconds of this process
(``time.process_time``; one torch thread), so a loaded machine changes them less than wall time.

Run (from the repository root)::

    python benchmarks/speed/sequence_discriminator.py --lengths 1,10 --calls 2
    # a window length with its encoder (``window_encoder``; gru when not given)
    python benchmarks/speed/sequence_discriminator.py --lengths 1,4,4:flat --calls 2
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch as th  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from provenance import result_provenance  # noqa: E402

from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator  # noqa: E402
from sb3_psgail.adversarial.sequences import rollout_windows, track_starts, window_indices  # noqa: E402

OBS_DIM, ACT_DIM = 66, 2
N_STEPS, N_SLOTS = 40, 200
N_EXPERT, TRACK = 20_000, 100


def measure(length: int, calls: int, seed: int = 0, encoder: str = "gru") -> dict[str, object]:
    """CPU seconds of ``calls`` discriminator train calls and of one rollout's reward scoring, for windows of ``length``
    encoded by ``encoder``."""
    rng = np.random.default_rng(seed)
    expert_obs = rng.standard_normal((N_EXPERT, OBS_DIM)).astype(np.float32)
    expert_acts = rng.uniform(-1, 1, (N_EXPERT, ACT_DIM)).astype(np.float32)
    disc = WGANGPDiscriminator(OBS_DIM, ACT_DIM, sequence_length=length, window_encoder=encoder)
    disc.fit_input_normalization(expert_obs, expert_acts, normalize_actions=True)
    starts = track_starts(np.full(N_EXPERT // TRACK, TRACK))
    extra = {} if length == 1 else {"expert_windows": window_indices(starts, length)}
    trainer = DiscriminatorTrainer(disc, expert_obs, expert_acts, n_epochs=10, batch_size=1000, seed=seed, **extra)
    train_s = []
    for _ in range(calls):
        obs = rng.standard_normal((N_STEPS, N_SLOTS, OBS_DIM)).astype(np.float32)
        acts = rng.uniform(-1, 1, (N_STEPS, N_SLOTS, ACT_DIM)).astype(np.float32)
        episode_starts = rng.random((N_STEPS, N_SLOTS)) < 1 / 200  # 20 s episodes
        t0 = time.process_time()
        if length == 1:
            trainer.train(obs.reshape(-1, OBS_DIM), acts.reshape(-1, ACT_DIM))
        else:
            history_obs = np.zeros((length - 1, N_SLOTS, OBS_DIM), np.float32)
            history_acts = np.zeros((length - 1, N_SLOTS, ACT_DIM), np.float32)
            trainer.train(*rollout_windows(history_obs, history_acts, obs, acts, episode_starts))
        train_s.append(time.process_time() - t0)
    # the reward: one batch of 200 slots per step (the wrapper's window shift is included for L > 1)
    window_obs = np.zeros((N_SLOTS, length, OBS_DIM), np.float32)
    window_acts = np.zeros((N_SLOTS, length, ACT_DIM), np.float32)
    pair_obs = rng.standard_normal((N_SLOTS, OBS_DIM)).astype(np.float32)
    pair_acts = rng.uniform(-1, 1, (N_SLOTS, ACT_DIM)).astype(np.float32)
    t0 = time.process_time()
    for _ in range(N_STEPS):
        if length == 1:
            disc.predict_scores(pair_obs, pair_acts)
        else:
            window_obs[:, :-1] = window_obs[:, 1:]
            window_acts[:, :-1] = window_acts[:, 1:]
            window_obs[:, -1], window_acts[:, -1] = pair_obs, pair_acts
            disc.predict_scores(window_obs, window_acts)
    reward_s = time.process_time() - t0
    return {
        "sequence_length": length,
        "window_encoder": encoder if length > 1 else None,
        "train_cpu_s_per_call": train_s,
        "train_cpu_s_mean": float(np.mean(train_s)),
        "n_updates_per_call": trainer.n_updates / calls,
        "reward_cpu_s_per_rollout": reward_s,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--lengths",
        default="1,10",
        help="window lengths, comma-separated, each optionally L:ENCODER (gru or flat; 1: the per-pair discriminator)",
    )
    p.add_argument("--calls", type=int, default=2, help="train calls per length (the replay fills up over 3)")
    p.add_argument("--out", default="benchmarks/results/sequence_discriminator/sequence_discriminator.json")
    args = p.parse_args()
    th.set_num_threads(1)
    rows = []
    for item in args.lengths.split(","):  # once per configuration
        length, _, encoder = item.partition(":")
        rows.append(measure(int(length), args.calls, encoder=encoder or "gru"))

    def cost(row: dict[str, object]) -> float:
        return float(row["train_cpu_s_mean"]) + float(row["reward_cpu_s_per_rollout"])  # type: ignore[arg-type]

    for row in rows:
        row["cpu_ratio_vs_first"] = cost(row) / cost(rows[0])
        print(json.dumps(row))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.partial")
    tmp.write_text(json.dumps({"command": " ".join(sys.argv), "rows": rows, "provenance": result_provenance()}, indent=2))
    os.replace(tmp, out)


if __name__ == "__main__":
    main()
