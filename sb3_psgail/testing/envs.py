"""Partially observed control tasks on which memory matters, for tests and benchmarks of recurrent policies."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class MaskObservationWrapper(gym.ObservationWrapper):
    """
    Keep only some entries of a 1-D Box observation (e.g. hide velocities, so a policy must infer them from memory).

    :param env: environment with a 1-D Box observation space
    :param keep_indices: indices of the observation entries to keep, in order
    """

    def __init__(self, env: gym.Env, keep_indices: tuple[int, ...]):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"MaskObservationWrapper needs a 1-D Box observation space, got {space}")
        if not keep_indices or any(not 0 <= index < space.shape[0] for index in keep_indices):
            raise ValueError(f"keep_indices must be non-empty and within [0, {space.shape[0]}), got {keep_indices}")
        self.keep_indices = np.asarray(keep_indices, dtype=np.int64)
        self.observation_space = spaces.Box(
            low=space.low[self.keep_indices],
            high=space.high[self.keep_indices],
            dtype=space.dtype,  # type: ignore[arg-type]
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """:return: (len(keep_indices),) the kept entries"""
        return observation[self.keep_indices]


class SignToDiscreteActionWrapper(gym.ActionWrapper):
    """
    Give a two-action discrete env a continuous action in [-1, 1]: action >= 0 picks action 1, otherwise action 0.

    :param env: environment with a ``Discrete(2)`` action space
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        if not (isinstance(env.action_space, spaces.Discrete) and env.action_space.n == 2):
            raise ValueError(f"SignToDiscreteActionWrapper needs a Discrete(2) action space, got {env.action_space}")
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)

    def action(self, action: np.ndarray) -> int:
        """:return: 1 if the (1,) action is >= 0 else 0"""
        return int(np.asarray(action).reshape(-1)[0] >= 0.0)


def make_pendulum_no_velocity(**kwargs: Any) -> gym.Env:
    """
    Pendulum-v1 observing only ``(cos(theta), sin(theta))``: the angular velocity is hidden.

    :param kwargs: passed to ``gym.make("Pendulum-v1", ...)``
    :return: the wrapped env, observation shape (2,), action shape (1,)
    """
    return MaskObservationWrapper(gym.make("Pendulum-v1", **kwargs), keep_indices=(0, 1))


def make_cartpole_no_velocity_continuous(**kwargs: Any) -> gym.Env:
    """
    CartPole-v1 observing only cart position and pole angle (velocities hidden), with a continuous action.

    :param kwargs: passed to ``gym.make("CartPole-v1", ...)``
    :return: the wrapped env, observation shape (2,), action ``Box(-1, 1, (1,))`` (sign picks the push direction)
    """
    return SignToDiscreteActionWrapper(MaskObservationWrapper(gym.make("CartPole-v1", **kwargs), keep_indices=(0, 2)))
