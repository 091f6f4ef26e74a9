"""The VecEnv plumbing of an env whose slots all live in one simulator state (:class:`~sb3_psgail.envs.DrivingVecEnv`,
:class:`~sb3_psgail.traffic.vec_env.TrafficVecEnv`): attributes and methods belong to the env, not to a slot, so
every request is answered once and repeated for the slots asked, after the slot indices are checked as SB3's
``DummyVecEnv`` (or a sharded env) would check them."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices


class OneWorldVecEnvMixin:
    """``close``, ``get_attr``, ``set_attr``, ``env_method``, ``env_is_wrapped`` and ``seed`` of a one-world VecEnv.

    Put it before :class:`~stable_baselines3.common.vec_env.VecEnv` in the bases. ``seed`` drops the current state,
    so that the next ``reset`` starts the same sequence as a fresh env with that seed.
    """

    num_envs: int
    _state: Any
    _seed: int | None
    _rng: np.random.Generator
    _get_indices: Callable[[VecEnvIndices], Iterable[int]]  # VecEnv's (an annotation only: VecEnv's method stays)

    def _check_indices(self, indices: VecEnvIndices) -> list[int]:
        """The requested slots, or an IndexError naming them."""
        idx = [int(i) for i in self._get_indices(indices)]
        if any(not 0 <= i < self.num_envs for i in idx):
            raise IndexError(f"slot indices must be in 0..{self.num_envs - 1}, got {idx}")
        return idx

    def close(self) -> None:
        self._state = None

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of this env, once per requested slot (all slots share one simulator)."""
        return [getattr(self, attr_name) for _ in self._check_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the env (shared by all slots, so ``indices`` only has to be valid)."""
        self._check_indices(indices)
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the env once and return its result for each requested slot."""
        idx = self._check_indices(indices)
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._check_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the sampling; the next :meth:`reset` starts the same sequence as a fresh env with this seed."""
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._state = None
        return [seed for _ in range(self.num_envs)]
