"""Replay memory of the policy's (observation, action) samples, for training the critic.

The critic of PS-GAIL is trained on the samples of the last few policy iterations rather than on the latest
rollout alone, which keeps it from over-fitting to the current policy (the original code keeps 3 iterations in a
``KeyValueReplayMemory`` and draws uniformly, with replacement, from their union).
"""

from __future__ import annotations

from collections import deque

import numpy as np


class PolicySampleReplay:
    """Replay memory holding the policy samples of the ``n_iterations`` most recent iterations.

    Each :meth:`add` stores one iteration; when the memory is full the oldest iteration is dropped whole.
    The arrays are copied on :meth:`add`, so later changes to a rollout buffer do not leak into the memory.

    :param n_iterations: how many iterations to keep (3 in the original code)
    """

    def __init__(self, n_iterations: int = 3) -> None:
        if n_iterations < 1:
            raise ValueError(f"n_iterations must be >= 1, got {n_iterations}")
        self.n_iterations = n_iterations
        self._obs: deque[np.ndarray] = deque(maxlen=n_iterations)
        self._acts: deque[np.ndarray] = deque(maxlen=n_iterations)
        self._union: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def num_iterations(self) -> int:
        """Number of iterations stored now (at most ``n_iterations``)."""
        return len(self._obs)

    @property
    def num_samples(self) -> int:
        """Number of (observation, action) pairs in the union of the stored iterations."""
        return sum(len(obs) for obs in self._obs)

    @property
    def iteration_sizes(self) -> list[int]:
        """Samples per stored iteration, oldest first."""
        return [len(obs) for obs in self._obs]

    def add(self, obs: np.ndarray, acts: np.ndarray) -> None:
        """Store the samples of one policy iteration, dropping the oldest iteration when full.

        :param obs: (num_samples, obs_dim) observations
        :param acts: (num_samples, act_dim) actions taken at those observations
        """
        obs = np.asarray(obs)
        acts = np.asarray(acts)
        if obs.ndim != 2 or acts.ndim != 2 or len(obs) != len(acts) or len(obs) == 0:
            raise ValueError(
                "expected obs (num_samples, obs_dim) and acts (num_samples, act_dim) with the same num_samples > 0, "
                f"got obs {obs.shape} and acts {acts.shape}"
            )
        if self._obs and (obs.shape[1] != self._obs[-1].shape[1] or acts.shape[1] != self._acts[-1].shape[1]):
            raise ValueError(
                f"sample dims changed: memory holds obs_dim={self._obs[-1].shape[1]}, act_dim={self._acts[-1].shape[1]}, "
                f"got obs {obs.shape} and acts {acts.shape}"
            )
        for name, array in (("obs", obs), ("acts", acts)):
            if not np.all(np.isfinite(array)):
                rows = np.flatnonzero(~np.isfinite(array).all(axis=1))
                raise ValueError(f"non-finite values in policy {name} at rows {rows[:10].tolist()} (of {len(array)})")
        self._obs.append(np.array(obs, dtype=np.float32))
        self._acts.append(np.array(acts, dtype=np.float32))
        self._union = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The union of the stored iterations, oldest first.

        :return: obs (num_samples, obs_dim) and acts (num_samples, act_dim), float32
        """
        if not self._obs:
            raise ValueError("the replay memory is empty; add() some policy samples first")
        if self._union is None:
            self._union = (np.concatenate(self._obs, axis=0), np.concatenate(self._acts, axis=0))
        return self._union

    def sample(self, n_samples: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw samples uniformly, with replacement, from the union of the stored iterations.

        :param n_samples: number of pairs to draw
        :param rng: random generator
        :return: obs (n_samples, obs_dim) and acts (n_samples, act_dim)
        """
        obs, acts = self.arrays()
        idx = rng.integers(0, len(obs), size=n_samples)
        return obs[idx], acts[idx]

    def clear(self) -> None:
        """Forget every stored iteration."""
        self._obs.clear()
        self._acts.clear()
        self._union = None

    def get_state(self) -> dict[str, list[np.ndarray]]:
        """The stored iterations (the arrays themselves: they are never changed in place), for a checkpoint.

        :return: ``{"obs": [...], "acts": [...]}``, oldest first
        """
        return {"obs": list(self._obs), "acts": list(self._acts)}

    def set_state(self, state: dict[str, list[np.ndarray]]) -> None:
        """Replace the memory by what :meth:`get_state` returned.

        :param state: ``{"obs": [...], "acts": [...]}``, oldest first
        """
        self.clear()
        for obs, acts in zip(state["obs"], state["acts"], strict=True):
            self.add(obs, acts)
