"""Replay memory of the policy's (observation, action) samples, for training the discriminator.

The discriminator of PS-GAIL is trained on the samples of the last few policy iterations rather than on the latest
rollout alone, which keeps it from over-fitting to the current policy (the original code keeps 3 iterations in a
``KeyValueReplayMemory`` and draws uniformly, with replacement, from their union).
"""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np

from sb3_psgail.adversarial.sequences import check_windows


class PolicySampleReplay:
    """Replay memory holding the policy samples of the ``n_iterations`` most recent iterations.

    Each :meth:`add` stores one iteration; when the memory is full the oldest iteration is dropped whole.
    The arrays are copied on :meth:`add`, so later changes to a rollout buffer do not leak into the memory.

    Storage is one preallocated float32 block per field holding the union oldest first, so :meth:`arrays` is a view,
    not a concatenation; dropping the oldest iteration moves the others to the front in place. The block grows
    (to 1.5x what is needed) only when the union outgrows it, e.g. when the curriculum raises the batch; with a
    constant batch it is allocated once, at the first :meth:`add`, for ``n_iterations`` such batches.

    For a discriminator of windows (``discriminator_sequence_length`` > 1), each iteration also brings its windows:
    row indices into its own pairs (see :mod:`sb3_psgail.adversarial.sequences`); :meth:`windows` gives those of the
    union as indices into :meth:`arrays`.

    :param n_iterations: how many iterations to keep (3 in the original code)
    """

    def __init__(self, n_iterations: int = 3) -> None:
        if n_iterations < 1:
            raise ValueError(f"n_iterations must be >= 1, got {n_iterations}")
        self.n_iterations = n_iterations
        self._sizes: deque[int] = deque()
        self._obs = np.empty((0, 0), dtype=np.float32)
        self._acts = np.empty((0, 0), dtype=np.float32)
        #: per stored iteration, (num_windows, L) int64 row indices into its own rows (empty without windows)
        self._windows: deque[np.ndarray] = deque()

    @property
    def num_iterations(self) -> int:
        """Number of iterations stored now (at most ``n_iterations``)."""
        return len(self._sizes)

    @property
    def num_samples(self) -> int:
        """Number of (observation, action) pairs in the union of the stored iterations."""
        return sum(self._sizes)

    @property
    def iteration_sizes(self) -> list[int]:
        """Samples per stored iteration, oldest first."""
        return list(self._sizes)

    @property
    def capacity(self) -> int:
        """Rows allocated per field (at least :attr:`num_samples`)."""
        return len(self._obs)

    @property
    def num_windows(self) -> int:
        """Number of windows in the union of the stored iterations (0 without windows)."""
        return sum(len(w) for w in self._windows)

    def add(self, obs: np.ndarray, acts: np.ndarray, windows: np.ndarray | None = None) -> None:
        """Store the samples of one policy iteration, dropping the oldest iteration when full.

        :param obs: (num_samples, obs_dim) observations
        :param acts: (num_samples, act_dim) actions taken at those observations
        :param windows: (num_windows, L) row indices into ``obs`` of the windows to train on (the memory holds
            windows in every iteration or in none)
        """
        if self._sizes and (windows is None) != (not self._windows):
            raise ValueError("the replay memory holds windows in every iteration or in none: windows given in one only")
        if windows is not None:
            length = windows.shape[1] if np.ndim(windows) == 2 else 0
            windows = check_windows(windows, length, len(obs), "windows").copy()
            if self._windows and windows.shape[1] != self._windows[0].shape[1]:
                raise ValueError(f"window length changed: memory holds {self._windows[0].shape[1]}, got {windows.shape[1]}")
        obs = np.asarray(obs)
        acts = np.asarray(acts)
        if obs.ndim != 2 or acts.ndim != 2 or len(obs) != len(acts) or len(obs) == 0:
            raise ValueError(
                "expected obs (num_samples, obs_dim) and acts (num_samples, act_dim) with the same num_samples > 0, "
                f"got obs {obs.shape} and acts {acts.shape}"
            )
        if self._sizes and (obs.shape[1] != self._obs.shape[1] or acts.shape[1] != self._acts.shape[1]):
            raise ValueError(
                f"sample dims changed: memory holds obs_dim={self._obs.shape[1]}, act_dim={self._acts.shape[1]}, "
                f"got obs {obs.shape} and acts {acts.shape}"
            )
        for name, array in (("obs", obs), ("acts", acts)):
            if not np.all(np.isfinite(array)):
                rows = np.flatnonzero(~np.isfinite(array).all(axis=1))
                raise ValueError(f"non-finite values in policy {name} at rows {rows[:10].tolist()} (of {len(array)})")
        if len(self._sizes) == self.n_iterations:
            self._drop_oldest()
        used, n_new = self.num_samples, len(obs)
        if used + n_new > self.capacity or self._obs.shape[1] != obs.shape[1] or self._acts.shape[1] != acts.shape[1]:
            # Room for the union now and for a later one as big: no regrowth while the batch stays the same.
            capacity = max(used + n_new, int(1.5 * (used + n_new)) if self._sizes else n_new * self.n_iterations)
            self._obs = self._grow(self._obs, capacity, obs.shape[1], used)
            self._acts = self._grow(self._acts, capacity, acts.shape[1], used)
        self._obs[used : used + n_new] = obs
        self._acts[used : used + n_new] = acts
        self._sizes.append(n_new)
        if windows is not None:
            self._windows.append(windows)

    @staticmethod
    def _grow(block: np.ndarray, capacity: int, dim: int, used: int) -> np.ndarray:
        """A (capacity, dim) float32 block holding the first ``used`` rows of ``block``."""
        grown = np.empty((capacity, dim), dtype=np.float32)
        if used:
            grown[:used] = block[:used]
        return grown

    def _drop_oldest(self) -> None:
        """Forget the oldest iteration and move the others to the front of the blocks, without a temporary copy."""
        dropped, used = self._sizes.popleft(), self.num_samples
        if self._windows:
            self._windows.popleft()
        # Chunks no longer than the shift never overlap their source, so no hidden temporary is made.
        for start in range(0, used, dropped):
            stop = min(start + dropped, used)
            self._obs[start:stop] = self._obs[start + dropped : stop + dropped]
            self._acts[start:stop] = self._acts[start + dropped : stop + dropped]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The union of the stored iterations, oldest first.

        :return: obs (num_samples, obs_dim) and acts (num_samples, act_dim), float32 read-only views of the memory,
            valid until the next :meth:`add` or :meth:`clear` (copy them to keep them longer)
        """
        if not self._sizes:
            raise ValueError("the replay memory is empty; add() some policy samples first")
        used = self.num_samples
        obs, acts = self._obs[:used], self._acts[:used]
        obs.flags.writeable = False
        acts.flags.writeable = False
        return obs, acts

    def windows(self) -> np.ndarray:
        """The windows of the union of the stored iterations, oldest first, as row indices into :meth:`arrays`.

        :return: (num_windows, L) int64
        """
        if not self._windows:
            raise ValueError("the replay memory holds no windows; add() them with the samples")
        offsets = np.cumsum([0, *self._sizes])[:-1]
        return np.concatenate([w + off for w, off in zip(self._windows, offsets, strict=True)])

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
        """Forget every stored iteration (the blocks stay allocated for the next ones)."""
        self._sizes.clear()
        self._windows.clear()

    def get_state(self) -> dict[str, list[np.ndarray]]:
        """Copies of the stored iterations, for a checkpoint.

        :return: ``{"obs": [...], "acts": [...]}``, one array per iteration, oldest first, and ``"windows"`` when the
            memory holds windows
        """
        bounds = np.cumsum([0, *self._sizes])
        state = {
            "obs": [self._obs[lo:hi].copy() for lo, hi in itertools.pairwise(bounds)],
            "acts": [self._acts[lo:hi].copy() for lo, hi in itertools.pairwise(bounds)],
        }
        if self._windows:
            state["windows"] = [w.copy() for w in self._windows]
        return state

    def set_state(self, state: dict[str, list[np.ndarray]]) -> None:
        """Replace the memory by what :meth:`get_state` returned.

        :param state: ``{"obs": [...], "acts": [...]}`` (and ``"windows"``), oldest first
        """
        self.clear()
        saved: list[np.ndarray] = state.get("windows") or []
        windows: list[np.ndarray | None] = list(saved) if saved else [None] * len(state["obs"])
        for obs, acts, win in zip(state["obs"], state["acts"], windows, strict=True):
            self.add(obs, acts, win)
