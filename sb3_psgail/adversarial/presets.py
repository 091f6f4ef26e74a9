"""Named settings of the adversarial trainers: ``PSGAIL(..., preset="original")``.

A preset is a set of constructor keyword arguments applied before the user's: any argument given explicitly wins, and
the dict-valued ones (``discriminator_trainer_kwargs``, ``reward_kwargs``, ``policy_kwargs``) are merged key by key.
:data:`PRESETS` is the registry; add an entry to make a new name available.

- ``"original"``: what the code of the PS-GAIL paper (sisl/ngsim_env with hgail and rllab) did, where it differs from
  this library's defaults (the realism ablation on the benchmarks page explains ours): the
  discriminator scores and trains on the raw, unclipped Gaussian sample; the discriminator sees the policy's
  observations normalised by the policy's own recent statistics; the reward is the score clipped to ±100 and divided by
  a running standard deviation (α = 0.01) without centring; RMSprop discriminator (lr 4e-4, 40 epochs, batches
  of 1 000 + 1 000, replay of 3 iterations); TRPO with KL 0.01, CG damping 1e-5 and up to 50 backtracking steps.
- ``"legacy"``: this library's defaults before the realism ablation: a clipped Gaussian policy, the discriminator
  on the clipped action, expert statistics for every observation, raw actions. Its models drove bang-bang
  (``benchmarks/results/ablation_realism/``, row ``default``).
"""

from __future__ import annotations

from typing import Any

import torch as th

#: The presets by name: each maps constructor arguments to their values.
PRESETS: dict[str, dict[str, Any]] = {
    "original": {
        "discriminator_action": "sampled",
        "discriminator_obs_normalization": "policy",
        "discriminator_normalize_actions": False,
        "policy_kwargs": {"squash_actions": False},
        "discriminator_trainer_kwargs": {
            "optimizer_class": th.optim.RMSprop,
            "optimizer_kwargs": {"lr": 4e-4},
            "n_epochs": 40,
            "batch_size": 2000,
            "n_replay_iterations": 3,
        },
        "reward_kwargs": {"center_reward": False, "score_clip": 100.0, "stats_momentum": 0.01},
        "target_kl": 0.01,
        "cg_damping": 1e-5,
        "line_search_max_iter": 50,
    },
    "legacy": {
        "discriminator_action": "applied",
        "discriminator_obs_normalization": "expert",
        "discriminator_normalize_actions": False,
        "policy_kwargs": {"squash_actions": False},
    },
}

#: Arguments whose values are dicts merged key by key with the preset's.
_MERGED = ("discriminator_trainer_kwargs", "discriminator_kwargs", "reward_kwargs", "policy_kwargs")


def apply_preset(name: str | None, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of a constructor call with a preset filled in under them.

    :param name: a key of :data:`PRESETS`, or None (no preset)
    :param kwargs: the arguments given explicitly
    :return: a new dict: the preset's arguments, overridden by ``kwargs`` (dict arguments merged)
    """
    if name is None:
        return dict(kwargs)
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known presets: {sorted(PRESETS)}")
    merged: dict[str, Any] = {}
    for key, value in PRESETS[name].items():
        merged[key] = dict(value) if isinstance(value, dict) else value
    for key, value in kwargs.items():
        if key in _MERGED and isinstance(merged.get(key), dict) and value is not None:
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged
