"""TrafficEnv: the gymnasium form of one ego in traffic, registered as ``sb3_psgail/Traffic-v0``.

``gymnasium.make("sb3_psgail/Traffic-v0", data="path/to/recordings", traffic="idm")``; ``traffic`` may be
``"replay"``, ``"idm"``, ``"constant_velocity"``, a saved model (``.zip``), a loaded model or a
:class:`~sb3_psgail.traffic.drivers.TrafficDriver`. It is a one-slot view on :class:`TrafficVecEnv`, so both step the
same world.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.single_agent import _resolve_scenes
from sb3_psgail.traffic.vec_env import TrafficVecEnv


class TrafficEnv(gym.Env):
    """One ego driven by the caller, every other vehicle by ``traffic``.

    :param data: a file or folder of recordings (any format :func:`sb3_psgail.data.load_scenes` reads), a list of
        Scenes, or None for the embedded synthetic default (whose inflow runs for the whole recording)
    :param traffic: what drives the other vehicles (see :class:`TrafficVecEnv`)
    :param horizon: steps per episode
    :param render_mode: ``"rgb_array"`` or None
    :param load_options: passed to :func:`sb3_psgail.data.load_scenes` (or to the synthetic generator for None)
    :param env_kwargs: further :class:`TrafficVecEnv` options (``ego``, ``observation``, ``reward``,
        ``terminate_on_collision``, ``ego_follows_log``, ...)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 - gymnasium convention

    def __init__(
        self,
        data: str | os.PathLike | Sequence[Scene] | None = None,
        traffic: Any = "idm",
        horizon: int = 100,
        render_mode: str | None = None,
        load_options: dict[str, Any] | None = None,
        **env_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if "n_envs" in env_kwargs:
            raise ValueError("TrafficEnv has one ego; use TrafficVecEnv(n_envs=...) for several")
        self.render_mode = render_mode
        self.venv = TrafficVecEnv(_resolve_scenes(data, load_options or {}), traffic=traffic, horizon=horizon, **env_kwargs)
        self.observation_space = self.venv.observation_space
        self.action_space = self.venv.action_space
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the vec env's sampling is seeded from gymnasium's np_random, so reset(seed=s) is reproducible
        self.venv.seed(int(self.np_random.integers(2**31 - 1)))
        obs = cast(np.ndarray, self.venv.reset())
        self._needs_reset = False
        return obs[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Drive the ego one step; the traffic acts in the same step.

        :param action: the ego's normalised (acceleration, turn rate), in [-1, 1]
        :return: observation, reward, terminated (a collision or offroad ended the episode), truncated (the horizon),
            info (the ego's and its traffic's outcome of the step; see :class:`TrafficVecEnv`)
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (the episode ended)")
        self.venv.step_async(np.asarray(action, dtype=np.float32).reshape(1, 2))
        vec_obs, rewards, dones, infos = self.venv.step_wait()
        obs = cast(np.ndarray, vec_obs)
        info = dict(infos[0])
        terminated = truncated = False
        first = obs[0]
        if dones[0]:
            first = info.pop("terminal_observation")
            truncated = bool(info.pop("TimeLimit.truncated", False))
            terminated = not truncated
            self._needs_reset = True
        return first, float(rewards[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode is None:
            return None
        return self.venv.render()

    def close(self) -> None:
        self.venv.close()
