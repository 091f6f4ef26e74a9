"""Hidden states of the GRU policy: carried across steps and rollouts, reset exactly at episode starts."""

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.common.recurrent import GruActorCriticPolicy
from sb3_psgail.trpo_recurrent import RecurrentTRPO

OBS_DIM = 3


class FixedLengthEnv(gym.Env):
    """Episodes of a fixed length with random observations; reward 1 per step."""

    def __init__(self, episode_length: int, seed: int):
        self.episode_length = episode_length
        self.observation_space = spaces.Box(-5.0, 5.0, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._rng = np.random.default_rng(seed)
        self._t = 0

    def _obs(self) -> np.ndarray:
        return self._rng.normal(size=OBS_DIM).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        return self._obs(), 1.0, self._t >= self.episode_length, False, {}


def make_model(episode_lengths: tuple[int, ...] = (3, 5, 7), n_steps: int = 12, **policy_kwargs: Any) -> RecurrentTRPO:
    """Small model; PyTorch's default init of the action head (not gain 0.01) makes log-probs sensitive to the state."""
    env = DummyVecEnv([lambda length=length, i=i: FixedLengthEnv(length, seed=i) for i, length in enumerate(episode_lengths)])
    return RecurrentTRPO(
        "MlpGruPolicy",
        env,
        n_steps=n_steps,
        batch_size=len(episode_lengths) * n_steps // 4,
        seed=0,
        policy_kwargs={"gru_hidden_size": 8, "ortho_init": False, **policy_kwargs},
    )


def collect(model: RecurrentTRPO, first: bool) -> None:
    """One rollout, exactly as learn() does it."""
    _, callback = model._setup_learn(10**6, reset_num_timesteps=first)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)


def reference_log_probs(
    model: RecurrentTRPO, initial_hidden: th.Tensor, reset: bool = True
) -> tuple[np.ndarray, np.ndarray, th.Tensor]:
    """
    Replay the buffer one env slot and one step at a time, zeroing the state where an episode starts.

    :return: log-probs (n_steps, n_envs), hidden state each step received before its reset
        (n_steps, n_layers, n_envs, hidden), and the final hidden (n_layers, n_envs, hidden)
    """
    policy = model.policy
    buffer = model.rollout_buffer
    n_steps, n_envs = buffer.buffer_size, buffer.n_envs
    log_probs = np.zeros((n_steps, n_envs))
    received = np.zeros((n_steps, *initial_hidden.shape))
    final = initial_hidden.clone()
    with th.no_grad():
        std = th.exp(policy.log_std)
        for env in range(n_envs):
            hidden = initial_hidden[:, env : env + 1].clone()
            for t in range(n_steps):
                received[t, :, env] = hidden[:, 0].numpy()
                if reset and buffer.episode_starts[t, env]:
                    hidden = th.zeros_like(hidden)
                obs = th.as_tensor(buffer.observations[t, env]).view(1, 1, OBS_DIM)
                output, hidden = policy.lstm_actor(obs, hidden)
                mean = policy.action_net(output[0])
                action = th.as_tensor(buffer.actions[t, env]).view(1, -1)
                log_probs[t, env] = th.distributions.Normal(mean, std).log_prob(action).sum().item()
            final[:, env] = hidden[:, 0]
    return log_probs, received, final


def test_collection_resets_exactly_at_episode_starts_and_carries_state_across_rollouts() -> None:
    model = make_model()
    buffer = model.rollout_buffer
    collect(model, first=True)
    zeros = th.zeros_like(model._last_lstm_states.pi[0])
    # Episode starts: every slot starts at step 0, then after each episode of its own length
    for env, length in enumerate((3, 5, 7)):
        np.testing.assert_array_equal(np.flatnonzero(buffer.episode_starts[:, env]), np.arange(0, 12, length))

    expected, received, final = reference_log_probs(model, zeros)
    np.testing.assert_allclose(buffer.log_probs, expected, atol=1e-5)
    # The buffer stores the state the policy received (the reset happens inside the policy)
    np.testing.assert_allclose(buffer.hidden_states_pi, received, atol=1e-6)
    np.testing.assert_allclose(model._last_lstm_states.pi[0].numpy(), final.numpy(), atol=1e-6)
    np.testing.assert_array_equal(model._last_lstm_states.pi[1].numpy(), 0.0)  # GRU: c stays zero
    # The check has teeth: without resets the replay differs after the first episode end
    no_reset, no_reset_received, _ = reference_log_probs(model, zeros, reset=False)
    assert np.abs(no_reset - buffer.log_probs).max() > 1e-2
    assert np.abs(no_reset_received - received).max() > 1e-1

    # Second rollout: starts from the state where the first ended, not from zeros
    carried = model._last_lstm_states.pi[0].clone()
    assert carried.abs().max() > 0
    collect(model, first=False)
    np.testing.assert_allclose(buffer.hidden_states_pi[0], carried.numpy(), atol=1e-6)
    expected, _, _ = reference_log_probs(model, carried)
    np.testing.assert_allclose(buffer.log_probs, expected, atol=1e-5)


@pytest.mark.parametrize("batch_size", [None, 5, 9])
def test_update_sequences_replay_the_collected_log_probs(batch_size: int | None) -> None:
    """Whole per-slot sequences (None) and contrib's padded minibatches both reset at the stored episode starts."""
    model = make_model()
    collect(model, first=True)
    collect(model, first=False)  # non-zero carried states at the start of the sequences
    n_samples = 0
    with th.no_grad():
        for batch in model.rollout_buffer.get(batch_size):
            mask = batch.mask > 1e-8
            distribution, _ = model.policy.get_distribution(batch.observations, batch.lstm_states.pi, batch.episode_starts)
            log_prob = distribution.log_prob(batch.actions)
            np.testing.assert_allclose(log_prob[mask].numpy(), batch.old_log_prob[mask].numpy(), atol=1e-5)
            n_samples += int(mask.sum())
    assert n_samples == 36
    if batch_size is None:
        assert bool(mask.all())  # one unpadded sequence per env slot


def test_full_sequences_are_the_same_before_and_after_contrib_flattening() -> None:
    model = make_model()
    collect(model, first=True)
    before = model.rollout_buffer.get_env_sequences()
    for _ in model.rollout_buffer.get(batch_size=9):  # contrib's get() flattens the storage in place
        pass
    after = model.rollout_buffer.get_env_sequences()
    for name in ("observations", "actions", "old_log_prob", "advantages", "returns", "episode_starts", "mask"):
        th.testing.assert_close(getattr(before, name), getattr(after, name), msg=name)
    th.testing.assert_close(before.lstm_states.pi[0], after.lstm_states.pi[0])
    assert before.lstm_states.pi[0].shape == (1, 3, 8)


@pytest.mark.parametrize("n_layers", [1, 2])
@pytest.mark.parametrize("reset_pattern", ["first_step_only", "scattered"])
def test_process_sequence_matches_step_by_step_reference(n_layers: int, reset_pattern: str) -> None:
    gen = th.Generator().manual_seed(0)
    n_seq, length, hidden_size = 4, 9, 5
    gru = th.nn.GRU(OBS_DIM, hidden_size, num_layers=n_layers)
    features = th.randn(n_seq * length, OBS_DIM, generator=gen)
    hidden = th.randn(n_layers, n_seq, hidden_size, generator=gen)
    starts = th.zeros(n_seq, length)
    starts[:, 0] = th.tensor([1.0, 0.0, 1.0, 0.0])
    if reset_pattern == "scattered":
        starts[0, 4] = starts[1, 2] = starts[1, 7] = starts[3, 8] = 1.0
    output, (final_h, final_c) = GruActorCriticPolicy._process_sequence(
        features, (hidden, th.ones_like(hidden)), starts.flatten(), gru
    )
    with th.no_grad():
        for seq in range(n_seq):
            state = hidden[:, seq : seq + 1]
            for t in range(length):
                if starts[seq, t]:
                    state = th.zeros_like(state)
                step_out, state = gru(features[seq * length + t].view(1, 1, -1), state)
                th.testing.assert_close(output[seq * length + t], step_out[0, 0], atol=1e-6, rtol=1e-5)
            th.testing.assert_close(final_h[:, seq], state[:, 0], atol=1e-6, rtol=1e-5)
    assert final_c.abs().max() == 0.0


class StartsRecorder(BaseCallback):
    """Record the episode starts the policy sees at each step of learn()."""

    def __init__(self) -> None:
        super().__init__()
        self.starts: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.starts.append(self.locals["episode_starts"].numpy().copy())
        return True


def test_learn_starts_each_slot_with_a_reset_and_then_follows_episode_ends() -> None:
    model = make_model(episode_lengths=(4, 6), n_steps=8)
    recorder = StartsRecorder()
    model.learn(32, callback=recorder)
    starts = np.stack(recorder.starts)  # (n_steps_total, n_envs)
    np.testing.assert_array_equal(np.flatnonzero(starts[:, 0]), np.arange(0, 16, 4))
    np.testing.assert_array_equal(np.flatnonzero(starts[:, 1]), np.arange(0, 16, 6))


def test_rollout_buffer_storage_is_allocated_once_and_zeroed_on_reset() -> None:
    model = make_model()
    buffer = model.rollout_buffer
    first = {name: getattr(buffer, name) for name in buffer._STORAGE}
    collect(model, first=True)
    for _ in buffer.get(batch_size=9):  # contrib's get() replaces the arrays with flattened copies
        pass
    assert buffer.observations is not first["observations"]
    collect(model, first=False)  # reset() puts the first arrays back, zeroed, and the rollout fills them again
    for name, array in first.items():
        # SB3's compute_returns_and_advantage() assigns returns = advantages + values, a new (small) array.
        assert getattr(buffer, name) is array or name == "returns", name
    sequences = buffer.get_env_sequences()
    assert sequences.observations.shape == (36, OBS_DIM) and sequences.lstm_states.pi[0].shape == (1, 3, 8)
    np.testing.assert_array_equal(buffer.rewards, 1.0)  # every step written again (FixedLengthEnv pays 1 a step)
    buffer.reset()
    assert not buffer.full and buffer.pos == 0 and not buffer.generator_ready
    assert all(not getattr(buffer, name).any() for name in buffer._STORAGE)
