"""The single-agent gymnasium env ``sb3_psgail/NGSIM-v0``: env checkers, seeding, episode ends, arguments."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_psgail.envs  # noqa: F401 - registers sb3_psgail/NGSIM-v0
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.envs.single_agent import NGSIMEnv

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
HORIZON = 40


@pytest.fixture(scope="module")
def real_env(real_files: list[Path], tmp_path_factory: pytest.TempPathFactory) -> Iterator[gym.Env]:
    """The registered env on the whole folder of 21 real recordings, the data path given as a make kwarg.

    The scene cache goes to a temporary folder: gymnasium's checker makes the env a second time, which then reads it.
    """
    cache = tmp_path_factory.mktemp("scene_cache")
    env = gym.make("sb3_psgail/NGSIM-v0", data=str(DATA), horizon=HORIZON, load_options={"cache_dir": str(cache)})
    yield env
    env.close()


def _check_both(env: gym.Env) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the observation box is unbounded on purpose (the paper's features are not clipped)
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is")
        # a frame of a real scene takes tens of seconds (see the report); rendering is tested on a synthetic one
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)


def test_env_checkers_pass_on_real_scenes(real_env: gym.Env) -> None:
    _check_both(real_env)
    assert len(real_env.unwrapped.venv.scenes) == 21
    assert real_env.observation_space.shape == (66,) and real_env.observation_space.dtype == np.float32
    assert real_env.action_space.shape == (2,)


def _rollout(env: gym.Env, seed: int, steps: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-0.5, 0.5, 2).astype(np.float32))
        out.append(obs)
    return out


def test_reset_with_seed_is_reproducible(real_env: gym.Env) -> None:
    a = _rollout(real_env, seed=5, steps=10)
    b = _rollout(real_env, seed=5, steps=10)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _rollout(real_env, seed=6, steps=10)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    # an unseeded reset continues the generator rather than repeating the seeded episode
    first, _ = real_env.reset(seed=5)
    again, _ = real_env.reset()
    assert not np.array_equal(first, again)


def test_episode_is_truncated_at_the_horizon(real_env: gym.Env) -> None:
    obs, info = real_env.reset(seed=0)
    assert obs.shape == (66,) and obs.dtype == np.float32 and info == {}
    for t in range(1, HORIZON + 1):
        obs, reward, terminated, truncated, info = real_env.step(np.zeros(2, dtype=np.float32))
        assert obs.shape == (66,) and obs.dtype == np.float32 and isinstance(reward, float)
        assert info["step"] == t and info["n_controlled"] == 1
        assert not terminated and truncated == (t == HORIZON)
    assert "terminal_observation" not in info
    with pytest.raises(RuntimeError, match="reset"):
        real_env.unwrapped.step(np.zeros(2, dtype=np.float32))


def test_collision_terminates_when_asked(real_env: gym.Env) -> None:
    """Full throttle straight ahead runs into the leader in dense US-101 traffic: a termination, not a truncation."""
    sim = real_env.unwrapped.venv.sim  # reused: its log projections are already done
    env = NGSIMEnv(data=sim.scenes, horizon=HORIZON, terminate_on_collision=True, simulator=sim)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(HORIZON):
            obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            if terminated or truncated:
                break
        assert terminated and not truncated and info["is_colliding"] and reward <= -1.0
        assert info["step"] < HORIZON and obs.shape == (66,)


def test_arguments_and_render() -> None:
    scenes = [make_straight_road_scene(num_vehicles=6, num_frames=60, num_lanes=1)]  # one lane renders fastest
    with pytest.raises(ValueError, match="render_mode must be one of"):
        NGSIMEnv(data=scenes, horizon=20, render_mode="human")
    with pytest.raises(TypeError, match="data must be a path"):
        NGSIMEnv(data=[1, 2], horizon=20)  # type: ignore[list-item]
    with pytest.raises(TypeError, match="terminate_on_colision"):
        NGSIMEnv(data=scenes, horizon=20, terminate_on_colision=True)
    with pytest.raises(ValueError, match="prime_steps must be an integer >= 2"):
        NGSIMEnv(data=scenes, horizon=20, prime_steps=1)
    env = NGSIMEnv(data=scenes, horizon=20)
    env.reset(seed=0)
    assert env.render() is None  # no render_mode
    env = NGSIMEnv(data=scenes, horizon=20, render_mode="rgb_array")
    env.reset(seed=0)
    # the frame is the vec env's (its content is tested with DrivingVecEnv; a frame costs seconds to draw)
    frame = np.zeros((2, 3, 3), dtype=np.uint8)
    env.venv.render = lambda *args, **kwargs: frame  # type: ignore[method-assign]
    assert env.render() is frame
