"""Observation normalisation inside the policy, from expert statistics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class ExpertNormalizedExtractor(BaseFeaturesExtractor):
    """Z-score the observation with fixed statistics (the expert features'), clipped at ``±clip`` standard deviations.

    The original code z-scored the expert features and fed the policy normalised observations; keeping the
    statistics in the policy (as buffers, not trainable) means a saved policy carries its own normalisation and the
    environment, the rollout buffer and the critic all see raw features.

    :param observation_space: flat Box observation space
    :param mean: (obs_dim,) feature means
    :param std: (obs_dim,) feature standard deviations (values below 1e-6 are treated as 1: constant features)
    :param clip: clip the z-scores to ``[-clip, clip]``
    """

    def __init__(self, observation_space: spaces.Box, mean: Sequence[float], std: Sequence[float], clip: float = 10.0) -> None:
        dim = int(np.prod(observation_space.shape))
        super().__init__(observation_space, features_dim=dim)
        m = np.asarray(mean, dtype=np.float32).reshape(-1)
        s = np.asarray(std, dtype=np.float32).reshape(-1)
        if m.shape != (dim,) or s.shape != (dim,):
            raise ValueError(f"mean and std must have shape ({dim},), got {m.shape} and {s.shape}")
        if not (np.isfinite(m).all() and np.isfinite(s).all()):
            raise ValueError("mean and std must be finite")
        s = np.where(s < 1e-6, 1.0, s)
        self.register_buffer("mean", th.as_tensor(m))
        self.register_buffer("std", th.as_tensor(s))
        self.clip = float(clip)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        mean: th.Tensor = self.mean  # type: ignore[assignment]
        std: th.Tensor = self.std  # type: ignore[assignment]
        z = (th.flatten(observations, start_dim=1) - mean) / std
        return th.clamp(z, -self.clip, self.clip)


def expert_statistics(observations: np.ndarray) -> tuple[list[float], list[float]]:
    """Mean and standard deviation of expert observations, as plain lists (so they save as JSON in the model zip).

    :param observations: (N, obs_dim) expert observations
    """
    obs = np.asarray(observations, dtype=np.float64)
    return obs.mean(axis=0).tolist(), obs.std(axis=0).tolist()
