"""A single-agent gymnasium Env: one controlled vehicle, every other vehicle replays the log.

Registered as ``sb3_psgail/NGSIM-v0``; ``gymnasium.make("sb3_psgail/NGSIM-v0", data="path/to/recordings")``. It is a
thin view on a one-slot :class:`DrivingVecEnv`, so both share the simulator and features exactly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.vec_env import DrivingVecEnv


class NGSIMEnv(gym.Env):
    """One controlled vehicle in a logged scene.

    :param data: a file or folder of recordings (any format :func:`sb3_psgail.data.load_scenes` reads), a list of
        Scenes, or None for the embedded synthetic default
    :param horizon: steps per episode
    :param prime_steps: logged frames the controlled vehicle must have before the start
    :param render_mode: ``"rgb_array"`` or None
    :param load_options: passed to :func:`sb3_psgail.data.load_scenes`
    :param env_kwargs: further :class:`DrivingVecEnv` options (terminate_on_collision, reward_weights, ...)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 - gymnasium convention

    def __init__(
        self,
        data: str | os.PathLike | Sequence[Scene] | None = None,
        horizon: int = 200,
        prime_steps: int = 5,
        render_mode: str | None = None,
        load_options: dict[str, Any] | None = None,
        **env_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        scenes = _resolve_scenes(data, load_options or {})
        self.render_mode = render_mode
        self.venv = DrivingVecEnv(
            scenes,
            n_slots=1,
            agents_per_scene=1,
            horizon=horizon,
            prime_steps=prime_steps,
            render_mode="rgb_array",
            **env_kwargs,
        )
        self.observation_space = self.venv.observation_space
        self.action_space = self.venv.action_space
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the vec env's sampling is seeded from gymnasium's np_random, so reset(seed=s) is reproducible
        self.venv.seed(int(self.np_random.integers(2**31 - 1)))
        obs = np.asarray(self.venv.reset())
        self._needs_reset = False
        return obs[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Drive the controlled vehicle one step; the others replay the log.

        :param action: (acceleration, turn rate) of the controlled vehicle
        :return: observation, reward, terminated (a collision or offroad ended the episode, where the env was built to
            end on them), truncated (the horizon ended), info
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (the episode ended)")
        vobs, rewards, dones, infos = self.venv.step(np.asarray(action, dtype=np.float32).reshape(1, 2))
        obs = np.asarray(vobs)
        info = dict(infos[0])
        terminated = truncated = False
        if dones[0]:
            obs = info.pop("terminal_observation")[None]
            truncated = bool(info.get("TimeLimit.truncated", False))
            terminated = not truncated
            self._needs_reset = True
        return obs[0], float(rewards[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode is None:
            return None
        return self.venv.render()

    def close(self) -> None:
        self.venv.close()


def _resolve_scenes(data: str | os.PathLike | Sequence[Scene] | None, load_options: dict[str, Any]) -> list[Scene]:
    """Scenes from a path, a list, or the synthetic default."""
    if data is None:
        from sb3_psgail.data.synthetic import synthetic_scenes

        return list(synthetic_scenes(**load_options))
    if isinstance(data, (str, os.PathLike)):
        from sb3_psgail.data.loading import load_scenes

        return list(load_scenes(data, **load_options))
    scenes = list(data)
    if not all(isinstance(s, Scene) for s in scenes):
        raise TypeError("data must be a path, a sequence of Scene objects, or None")
    return scenes
