"""Tests of VecDiscriminatorReward (discriminator reward, normalisation, scored pair, info keys) and WrappedRewardCallback."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.adversarial.discriminator import WGANGPDiscriminator
from sb3_psgail.adversarial.reward_wrapper import VecDiscriminatorReward, WrappedRewardCallback

EPISODE_LENGTH = 4


class CountingEnv(gym.Env):
    """obs = [t, slot, 0]; env reward 100 + t after the step; truncated after EPISODE_LENGTH steps."""

    def __init__(self, slot: int) -> None:
        self.slot = slot
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.t, self.slot, 0.0], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), 100.0 + self.t, False, self.t >= EPISODE_LENGTH, {"applied_action": np.array(action)}


def make_venv(num_envs: int = 3) -> DummyVecEnv:
    return DummyVecEnv([lambda slot=slot: CountingEnv(slot) for slot in range(num_envs)])


def stub_reward(obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
    """Known score: 10 * t + first action component."""
    return 10.0 * obs[:, 0] + acts[:, 0]


def constant_actions(num_envs: int, first: float = 0.5) -> np.ndarray:
    return np.stack([np.linspace(-first, first, num_envs), np.zeros(num_envs)], axis=1).astype(np.float32)


def test_reward_is_replaced_and_original_kept() -> None:
    venv = VecDiscriminatorReward(make_venv(), stub_reward, normalize_reward=False)
    venv.reset()
    actions = constant_actions(3)
    for t in range(EPISODE_LENGTH - 1):
        obs, rewards, dones, infos = venv.step(actions)
        np.testing.assert_allclose(rewards, 10.0 * t + actions[:, 0], rtol=1e-6)
        assert rewards.dtype == np.float32 and not dones.any()
        assert [info["original_env_rew"] for info in infos] == [100.0 + t + 1] * 3
        np.testing.assert_allclose([info["discriminator_score"] for info in infos], rewards, rtol=1e-6)
        np.testing.assert_allclose([info["discriminator_reward"] for info in infos], rewards, rtol=1e-6)
        np.testing.assert_array_equal(obs[:, 0], t + 1)


def test_done_step_scores_the_pre_reset_observation() -> None:
    venv = VecDiscriminatorReward(make_venv(), stub_reward, normalize_reward=False)
    venv.reset()
    actions = constant_actions(3)
    for _ in range(EPISODE_LENGTH - 1):
        venv.step(actions)
    obs, rewards, dones, infos = venv.step(actions)
    assert dones.all()
    # Final step: (o_{L-1}, a_{L-1}) of the ending episode, not the reset obs (t=0) nor the terminal one (t=L).
    np.testing.assert_allclose(rewards, 10.0 * (EPISODE_LENGTH - 1) + actions[:, 0], rtol=1e-6)
    np.testing.assert_array_equal(obs[:, 0], 0.0)
    assert [info["terminal_observation"][0] for info in infos] == [EPISODE_LENGTH] * 3
    # First step of the next episode scores the reset observation.
    _, rewards, _, _ = venv.step(actions)
    np.testing.assert_allclose(rewards, actions[:, 0], rtol=1e-6)


@pytest.mark.parametrize("clip_actions, expected", [(True, 1.0), (False, 3.0)])
def test_scored_action_is_clipped_but_passed_on_unchanged(clip_actions: bool, expected: float) -> None:
    venv = VecDiscriminatorReward(make_venv(1), stub_reward, normalize_reward=False, clip_actions=clip_actions)
    venv.reset()
    _, rewards, _, infos = venv.step(np.array([[3.0, -7.0]], dtype=np.float32))
    assert rewards[0] == pytest.approx(expected)
    np.testing.assert_array_equal(infos[0]["applied_action"], [3.0, -7.0])  # the env does its own clipping


def test_normalisation_gives_zero_mean_unit_variance() -> None:
    rng = np.random.default_rng(0)
    num_envs = 8

    def noisy_reward(obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        return rng.normal(5.0, 3.0, size=len(obs))

    venv = VecDiscriminatorReward(make_venv(num_envs), noisy_reward)
    venv.reset()
    actions = constant_actions(num_envs)
    rewards = np.stack([venv.step(actions)[1] for _ in range(1500)])  # (num_steps, num_envs)
    late = rewards[500:]
    assert abs(late.mean()) < 0.05
    assert late.std() == pytest.approx(1.0, abs=0.05)
    assert venv.get_state()["mean"] == pytest.approx(5.0, abs=0.1)

    stats = venv.reward_stats()
    assert stats["disc/reward_mean"] == pytest.approx(rewards.mean(), abs=1e-6)
    assert stats["disc/reward_std"] == pytest.approx(rewards.std(), rel=1e-4)


def test_normalised_reward_is_clipped_and_stats_update_toggles() -> None:
    venv = VecDiscriminatorReward(make_venv(1), stub_reward, clip_reward=2.0)
    venv.set_state({"mean": 0.0, "var": 1.0, "count": 1e6})
    venv.update_stats = False
    venv.reset()
    for _ in range(3):
        venv.step(np.array([[0.5, 0.0]], dtype=np.float32))  # scores 0.5, 10.5, 20.5
    _, rewards, _, infos = venv.step(np.array([[0.5, 0.0]], dtype=np.float32))  # score 30.5 -> clipped
    assert rewards[0] == pytest.approx(2.0)
    assert infos[0]["discriminator_score"] == pytest.approx(30.5)
    assert venv.get_state() == {"mean": 0.0, "var": 1.0, "count": 1e6}
    venv.update_stats = True
    venv.step(np.array([[0.5, 0.0]], dtype=np.float32))
    assert venv.get_state()["count"] == 1e6 + 1


def test_env_reward_weight_adds_the_env_reward() -> None:
    venv = VecDiscriminatorReward(make_venv(2), stub_reward, normalize_reward=False, env_reward_weight=0.5)
    venv.reset()
    actions = constant_actions(2)
    _, rewards, _, infos = venv.step(actions)
    discriminator = np.array([info["discriminator_reward"] for info in infos])
    np.testing.assert_allclose(discriminator, actions[:, 0], rtol=1e-6)
    np.testing.assert_allclose(rewards, discriminator + 0.5 * 101.0, rtol=1e-6)


def test_normaliser_state_round_trip() -> None:
    rng = np.random.default_rng(1)
    source = VecDiscriminatorReward(make_venv(2), lambda o, a: rng.normal(3.0, 2.0, len(o)))
    source.reset()
    for _ in range(50):
        source.step(constant_actions(2))
    state = source.get_state()
    target = VecDiscriminatorReward(make_venv(2), stub_reward)
    target.set_state(state)
    scores = np.array([-1.0, 0.0, 4.0])
    np.testing.assert_array_equal(target.normalize_score(scores), source.normalize_score(scores))
    with pytest.raises(ValueError, match="lacks keys"):
        target.set_state({"mean": 0.0})
    with pytest.raises(ValueError, match="invalid normaliser state"):
        target.set_state({"mean": 0.0, "var": -1.0, "count": 1.0})


def test_critic_module_as_reward_fn() -> None:
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(3, 2, net_arch=(8,)).train()
    venv = VecDiscriminatorReward(make_venv(2), discriminator, normalize_reward=False)
    obs = venv.reset()
    actions = np.array([[0.2, 2.0], [-0.4, -0.1]], dtype=np.float32)
    _, rewards, _, _ = venv.step(actions)
    np.testing.assert_allclose(rewards, discriminator.predict_scores(obs, np.clip(actions, -1, 1)), rtol=1e-6)
    assert discriminator.training  # scored in eval mode, previous mode restored
    with pytest.raises(ValueError, match="discriminator takes obs_dim=4"):
        VecDiscriminatorReward(make_venv(2), WGANGPDiscriminator(4, 2))


def test_bad_inputs_raise_clear_errors() -> None:
    venv = VecDiscriminatorReward(make_venv(2), stub_reward)
    with pytest.raises(RuntimeError, match="call reset"):
        venv.step(constant_actions(2))
    venv.reset()
    venv._last_obs[1, 0] = np.nan  # what a broken env would have returned
    with pytest.raises(ValueError, match=r"non-finite observation .* slots \[1\]"):
        venv.step(constant_actions(2))
    venv.reset()
    with pytest.raises(ValueError, match="non-finite action"):
        venv.step(np.array([[np.nan, 0.0], [0.0, 0.0]], dtype=np.float32))
    venv.reset()
    with pytest.raises(ValueError, match="expected actions of shape"):
        venv.step(np.zeros((3, 2), dtype=np.float32))
    bad_shape = VecDiscriminatorReward(make_venv(2), lambda o, a: np.zeros(3))
    bad_shape.reset()
    with pytest.raises(ValueError, match=r"must return shape \(2,\)"):
        bad_shape.step(constant_actions(2))
    nan_scores = VecDiscriminatorReward(make_venv(2), lambda o, a: np.array([0.0, np.nan]))
    nan_scores.reset()
    with pytest.raises(ValueError, match="non-finite scores"):
        nan_scores.step(constant_actions(2))
    discrete = DummyVecEnv([lambda: gym.make("CartPole-v1")])
    with pytest.raises(ValueError, match="flat Box action space"):
        VecDiscriminatorReward(discrete, stub_reward)


def test_record_samples_returns_the_scored_pairs() -> None:
    venv = VecDiscriminatorReward(make_venv(2), stub_reward, normalize_reward=False, record_samples=True)
    venv.reset()
    for _ in range(3):
        venv.step(np.array([[0.25, 0.0], [5.0, 0.0]], dtype=np.float32))
    obs, acts = venv.pop_samples()
    assert obs.shape == (6, 3) and acts.shape == (6, 2)
    np.testing.assert_array_equal(obs[:, 0], [0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(acts[:, 0], [0.25, 1.0] * 3)  # clipped, as scored
    with pytest.raises(ValueError, match="no samples"):
        venv.pop_samples()


class CaptureWriter(KVWriter):
    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        self.records.append(dict(key_values))

    def close(self) -> None:
        pass


def test_wrapped_reward_callback_logs_with_sb3() -> None:
    venv = VecDiscriminatorReward(make_venv(2), stub_reward, normalize_reward=False)
    writer = CaptureWriter()
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    model.learn(16, callback=WrappedRewardCallback(venv))

    last = writer.records[-1]
    episodes = list(venv.episode_rewards)
    assert len(episodes) == 16 // EPISODE_LENGTH
    assert last["rollout/ep_rew_wrapped_mean"] == pytest.approx(np.mean(episodes))
    # Each episode scores t = 0..3 plus the (clipped) first action component at each step.
    assert 60.0 - 4 <= min(episodes) and max(episodes) <= 60.0 + 4
    assert {"disc/reward_mean", "disc/reward_std"} <= last.keys()
    assert last["disc/reward_mean"] == pytest.approx(15.0, abs=1.0)


def test_original_reward_handling_clips_the_score_and_divides_by_a_moving_std() -> None:
    """The original: clip the score at ±c, divide by an EMA standard deviation, no centring."""
    scores = iter([np.array([1.0, 2.0, 300.0]), np.array([4.0, 5.0, 6.0])])
    venv = VecDiscriminatorReward(
        make_venv(),
        lambda obs, acts: next(scores),
        center_reward=False,
        score_clip=100.0,
        stats_momentum=0.5,
        clip_reward=1e9,
    )
    venv.reset()
    venv.step_async(constant_actions(3))
    _, first, *_ = venv.step_wait()
    clipped = np.array([1.0, 2.0, 100.0])
    # the first batch initialises the statistics exactly
    np.testing.assert_allclose(
        first, clipped / np.sqrt(clipped.var() + 1e-8), rtol=1e-4
    )  # RunningMeanStd starts at count 1e-4
    mean0, var0 = clipped.mean(), clipped.var()
    venv.step_async(constant_actions(3))
    _, second, *_ = venv.step_wait()
    batch = np.array([4.0, 5.0, 6.0])
    mean1 = 0.5 * mean0 + 0.5 * batch.mean()
    var1 = 0.5 * var0 + 0.5 * np.mean((batch - mean1) ** 2)
    np.testing.assert_allclose(second, batch / np.sqrt(var1 + 1e-8), rtol=1e-4)  # not centred
    with pytest.raises(ValueError, match="stats_momentum"):
        VecDiscriminatorReward(make_venv(), stub_reward, stats_momentum=0.0)
    with pytest.raises(ValueError, match="score_clip"):
        VecDiscriminatorReward(make_venv(), stub_reward, score_clip=-1.0)
