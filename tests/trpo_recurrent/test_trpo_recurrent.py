"""RecurrentTRPO end to end: trust region, smoke runs, save/load, predict, configuration errors."""

import copy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common import utils as sb3_utils
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import kl_divergence
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.common.recurrent.buffers import RecurrentSequenceRolloutBuffer
from sb3_psgail.testing.envs import make_cartpole_no_velocity_continuous, make_pendulum_no_velocity
from sb3_psgail.trpo_recurrent import MlpGruPolicy, RecurrentTRPO
from sb3_psgail.common.recurrent.parameters import actor_parameters, critic_parameters
from sb3_psgail.common.recurrent.sequences import every_kth_sequence

SMALL = {"n_steps": 16, "batch_size": 32, "seed": 0}


def pendulum(n_envs: int = 2) -> Any:
    return make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0)


class RecordingTRPO(RecurrentTRPO):
    """Checks every train() call from the outside: KL of the step actually taken, restoration on rejection."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self.records: list[dict[str, float]] = []

    def _distribution(self, data: Any) -> Any:
        with th.no_grad():
            return copy.copy(self.policy.get_distribution(data.observations, data.lstm_states.pi, data.episode_starts)[0])

    def train(self) -> None:
        data = self.rollout_buffer.get_env_sequences()
        before = [param.detach().clone() for param in actor_parameters(self.policy)]
        old = self._distribution(data)
        super().train()
        new = self._distribution(data)
        logged = self.logger.name_to_value
        self.records.append(
            {
                "kl": kl_divergence(old, new).sum(dim=-1).mean().item(),
                "success": logged["train/is_line_search_success"],
                "logged_kl": logged["train/kl_divergence_loss"],
                "moved": float(any(not th.equal(b, a) for b, a in zip(before, actor_parameters(self.policy), strict=True))),
            }
        )


def test_every_accepted_step_satisfies_the_kl_bound() -> None:
    model = RecordingTRPO("MlpGruPolicy", pendulum(4), n_steps=32, batch_size=64, target_kl=0.005, seed=0)
    model.learn(32 * 4 * 5)
    assert len(model.records) == 5
    accepted = [record for record in model.records if record["success"]]
    assert accepted, "no step was accepted"
    for record in accepted:
        assert 0.0 < record["kl"] < 0.005
        assert record["logged_kl"] == pytest.approx(record["kl"], rel=1e-3, abs=1e-7)
        assert record["moved"]


def test_rejected_step_restores_the_policy() -> None:
    model = RecordingTRPO("MlpGruPolicy", pendulum(), line_search_max_iter=1, **SMALL)
    original = model.fisher_vector_product

    def flat_curvature(*args: Any, **kwargs: Any) -> th.Tensor:
        # A curvature 1e6 times too small makes the "trust-region" step far too long for the KL bound
        return original(*args, **kwargs) * 1e-6

    model.fisher_vector_product = flat_curvature  # type: ignore[method-assign]
    model.learn(64)
    for record in model.records:
        assert record == {"kl": 0.0, "success": 0.0, "logged_kl": 0.0, "moved": 0.0}
    assert model.logger.name_to_value["train/line_search_steps"] == 1
    assert model.logger.name_to_value["train/surrogate_gain"] == 0.0


def assert_each_step_moved_its_parameters(model: RecurrentTRPO, before: dict[str, th.Tensor]) -> None:
    """The actor and critic parameter lists split the policy's parameters, the value step moved every critic one, and
    an accepted trust-region step moved the actor's RNN and action head."""
    names = {id(p): name for name, p in model.policy.named_parameters()}
    actor = [names[id(p)] for p in actor_parameters(model.policy)]
    critic = [names[id(p)] for p in critic_parameters(model.policy)]
    assert not set(actor) & set(critic) and set(actor) | set(critic) == set(names.values())
    moved = {name for name, p in model.policy.named_parameters() if not th.equal(before[name], p)}
    assert set(critic) <= moved, f"critic parameters the value step left alone: {set(critic) - moved}"
    if model.logger.name_to_value["train/is_line_search_success"] > 0:
        for prefix in ("lstm_actor.", "action_net."):
            assert any(name.startswith(prefix) for name in moved), prefix


@pytest.mark.parametrize(
    ("env_fn", "policy_kwargs"),
    [
        (pendulum, {}),
        (lambda: make_vec_env(make_cartpole_no_velocity_continuous, n_envs=2, seed=0), {}),
        (lambda: make_vec_env(make_pendulum_no_velocity, n_envs=2, seed=0), {"enable_critic_gru": True}),
        (lambda: make_vec_env("CartPole-v1", n_envs=2, seed=0), {"n_gru_layers": 2, "gru_hidden_size": 16}),
    ],
    ids=["pendulum", "cartpole_box_no_vel", "recurrent_critic", "discrete_two_layers"],
)
def test_learn_smoke(env_fn: Any, policy_kwargs: dict[str, Any]) -> None:
    model = RecurrentTRPO("MlpGruPolicy", env_fn(), policy_kwargs=policy_kwargs, **SMALL)
    before = {name: p.detach().clone() for name, p in model.policy.named_parameters()}
    model.learn(96)
    assert model.num_timesteps == 96
    assert_each_step_moved_its_parameters(model, before)
    logged = model.logger.name_to_value
    for key in (
        "train/policy_objective",
        "train/kl_divergence_loss",
        "train/is_line_search_success",
        "train/value_loss",
        "train/explained_variance",
        "train/n_updates",
        "train/surrogate_gain",
        "train/line_search_steps",
    ):
        assert np.isfinite(logged[key]), key
    if isinstance(model.action_space, spaces.Box):
        assert logged["train/std"] > 0


def test_learn_with_contrib_lstm_policy() -> None:
    """Any contrib RecurrentActorCriticPolicy works, not only the GRU one."""
    model = RecurrentTRPO(RecurrentActorCriticPolicy, pendulum(), policy_kwargs={"lstm_hidden_size": 8}, **SMALL)
    assert isinstance(model.policy.lstm_actor, th.nn.LSTM)
    before = {name: p.detach().clone() for name, p in model.policy.named_parameters()}
    model.learn(64)
    assert model.logger.name_to_value["train/n_updates"] == 2
    assert_each_step_moved_its_parameters(model, before)


class ConstantEnv(gym.Env):
    """Cheapest possible env with the driving task's shapes: 66 features, 2 actions, episodes of 7 steps."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(66,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        return np.full(66, 0.1, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        return np.full(66, 0.1 * self._t, dtype=np.float32), float(action[0]), False, self._t >= 7, {}


def test_many_env_slots_with_time_limit_truncation() -> None:
    model = RecurrentTRPO("MlpGruPolicy", DummyVecEnv([ConstantEnv] * 120), n_steps=8, batch_size=240, seed=0)
    model.learn(2 * 8 * 120)
    assert model._last_lstm_states is not None
    assert model._last_lstm_states.pi[0].shape == (1, 120, 64)
    buffer = model.rollout_buffer  # holds the second rollout: global steps 8..15, truncation at global step 13
    np.testing.assert_array_equal(np.flatnonzero(buffer.episode_starts[:, 0]), [6])
    assert buffer.episode_starts[6].all()
    # The truncated step's reward gets gamma * V(terminal observation): same terminal observation in every slot
    bootstrap = buffer.rewards - np.clip(buffer.actions[..., 0], -1, 1)
    np.testing.assert_allclose(np.delete(bootstrap, 5, axis=0), 0.0, atol=1e-6)
    assert np.abs(bootstrap[5]).min() > 1e-4
    np.testing.assert_allclose(bootstrap[5], bootstrap[5, 0], rtol=1e-5)


def test_default_architecture_and_parameter_split() -> None:
    model = RecurrentTRPO("MlpGruPolicy", DummyVecEnv([ConstantEnv]), n_steps=8, batch_size=8)
    policy = model.policy
    assert isinstance(policy, MlpGruPolicy)
    assert isinstance(policy.lstm_actor, th.nn.GRU)
    assert (policy.lstm_actor.input_size, policy.lstm_actor.hidden_size) == (66, 64)  # observation fed straight in
    assert len(policy.mlp_extractor.policy_net) == 0
    assert policy.action_net.in_features == 64
    assert policy.log_std.shape == (2,)
    linear = [m for m in policy.mlp_extractor.value_net if isinstance(m, th.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [(66, 32), (32, 32)]  # MLP on the raw observation
    assert policy.lstm_critic is None
    actor = {id(p) for p in actor_parameters(policy)}
    critic = {id(p) for p in critic_parameters(policy)}
    assert not actor & critic
    assert actor | critic == {id(p) for p in policy.parameters()}
    assert id(policy.log_std) in actor and id(policy.value_net.weight) in critic
    assert model.device.type == ("cuda" if th.cuda.is_available() else "cpu")  # device="auto"


def rollout_predictions(model: RecurrentTRPO, observations: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic actions (T, n_envs, act_dim) and final state (n_layers, n_envs, hidden), carrying the state."""
    state = None
    actions = []
    for obs, start in zip(observations, starts, strict=True):
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        actions.append(action)
    assert state is not None
    return np.stack(actions), state[0]


def test_save_load_round_trip_gives_identical_predictions(tmp_path: Path) -> None:
    model = RecurrentTRPO("MlpGruPolicy", pendulum(), **SMALL)
    model.learn(64)
    rng = np.random.default_rng(0)
    observations = rng.uniform(-1, 1, size=(6, 2, 3)).astype(np.float32)
    starts = np.zeros((6, 2), dtype=bool)
    starts[0] = starts[3, 1] = True
    expected_actions, expected_state = rollout_predictions(model, observations, starts)

    path = tmp_path / "recurrent_trpo.zip"
    model.save(path)
    data, _, _ = load_from_zip_file(path)
    assert data is not None and "_last_lstm_states" not in data
    loaded = RecurrentTRPO.load(path, device="cpu")
    actions, state = rollout_predictions(loaded, observations, starts)
    np.testing.assert_array_equal(actions, expected_actions)
    np.testing.assert_array_equal(state, expected_state)
    for (name, param), loaded_param in zip(
        model.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True
    ):
        assert th.equal(param.cpu(), loaded_param.cpu()), name
    assert loaded._last_lstm_states is not None and loaded._last_lstm_states.pi[0].shape == (1, 2, 64)
    loaded.set_env(pendulum())
    loaded.learn(32)  # training continues after a reload


def test_predict_with_state() -> None:
    model = RecurrentTRPO("MlpGruPolicy", pendulum(), policy_kwargs={"ortho_init": False}, **SMALL)
    rng = np.random.default_rng(1)
    observations = rng.uniform(-1, 1, size=(4, 3, 3)).astype(np.float32)
    actions, state = rollout_predictions(model, observations, np.zeros((4, 3), dtype=bool))
    assert actions.shape == (4, 3, 1) and state.shape == (1, 3, 64)

    obs = observations[-1]
    fresh, fresh_state = model.predict(obs, deterministic=True)
    assert fresh_state is not None
    np.testing.assert_array_equal(fresh_state[1], 0.0)  # c is always zero for a GRU
    carried, _ = model.predict(obs, state=(state, np.zeros_like(state)), episode_start=np.zeros(3), deterministic=True)
    reset, _ = model.predict(obs, state=(state, np.zeros_like(state)), episode_start=np.ones(3), deterministic=True)
    np.testing.assert_array_equal(reset, fresh)  # an episode start discards the given state
    assert np.abs(carried - fresh).max() > 1e-4  # otherwise the state matters

    single, single_state = model.predict(obs[0], deterministic=True)  # one unbatched observation
    assert single.shape == (1,) and single_state is not None and single_state[0].shape == (1, 1, 64)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target_kl": 0.0}, "target_kl > 0"),
        ({"cg_max_steps": 0}, "cg_max_steps >= 1"),
        ({"line_search_shrinking_factor": 1.0}, "line_search_shrinking_factor"),
        ({"gamma": 1.5}, "gamma"),
    ],
)
def test_invalid_hyperparameters_raise(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RecurrentTRPO("MlpGruPolicy", pendulum(), **{**SMALL, **kwargs})


def test_dict_observations_and_single_sample_batches_raise() -> None:
    class DictEnv(ConstantEnv):
        observation_space = spaces.Dict({"x": spaces.Box(-1.0, 1.0, shape=(2,))})  # type: ignore[assignment]

    with pytest.raises(ValueError, match="Dict observation"):
        RecurrentTRPO("MlpGruPolicy", DummyVecEnv([DictEnv]), n_steps=4, batch_size=4)
    with pytest.raises(ValueError, match="n_steps \\* n_envs must be > 1"):
        RecurrentTRPO("MlpGruPolicy", DummyVecEnv([ConstantEnv]), n_steps=1, batch_size=1)
    with pytest.raises(ValueError, match="gru_hidden_size"):
        RecurrentTRPO("MlpGruPolicy", pendulum(), policy_kwargs={"gru_hidden_size": 0}, **SMALL)


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device")
def test_learn_on_cuda() -> None:
    """The Fisher-vector products differentiate the GRU twice, which cuDNN's kernels cannot; train() disables cuDNN."""
    model = RecurrentTRPO("MlpGruPolicy", pendulum(), device="cuda", **SMALL)
    model.learn(64)
    assert model.policy.lstm_actor.weight_hh_l0.is_cuda
    assert np.isfinite(model.logger.name_to_value["train/policy_objective"])


def test_fisher_sub_sampling_keeps_whole_sequences() -> None:
    kwargs = {**SMALL, "batch_size": 40, "fisher_sub_sampling_factor": 2, "target_kl": 0.005}
    model = RecordingTRPO("MlpGruPolicy", pendulum(5), **kwargs)
    model.learn(16 * 5 * 3)
    assert any(record["success"] for record in model.records)
    assert all(record["kl"] < 0.005 for record in model.records if record["success"])  # bound checked on all data
    data = model.rollout_buffer.get_env_sequences()
    kept = every_kth_sequence(data, 2)
    assert kept.lstm_states.pi[0].shape == (1, 3, 64)  # slots 0, 2, 4
    th.testing.assert_close(kept.observations, data.observations.reshape(5, 16, 3)[::2].reshape(-1, 3))
    th.testing.assert_close(kept.lstm_states.pi[0], data.lstm_states.pi[0][:, ::2])
    th.testing.assert_close(kept.episode_starts, data.episode_starts.reshape(5, 16)[::2].flatten())


def test_learning_improves_the_return_on_masked_cartpole() -> None:
    """6 144 steps on CartPole with the velocities hidden (the benchmark's task, 1/25 of its budget) lift the mean
    deterministic return of 10 episodes from the untrained policy's ~9 (it pushes one way until the pole falls).

    Measured here (one torch thread), seeds 0-4 of this setup: 9.2-9.6 before, 24.1-29.3 after (train episodes of the
    last iterations 30.7-34.1). The assertion keeps about half that gain as margin.
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    hyper = {"n_steps": 32, "batch_size": 128, "learning_rate": 1e-3, "cg_max_steps": 10, "n_critic_updates": 10}
    env = make_vec_env(make_cartpole_no_velocity_continuous, n_envs=8, seed=0)
    model = RecurrentTRPO("MlpGruPolicy", env, seed=0, **hyper)
    evaluation = make_vec_env(make_cartpole_no_velocity_continuous, n_envs=1, seed=100)
    before, _ = evaluate_policy(model, evaluation, n_eval_episodes=10, deterministic=True)
    model.learn(6144)
    after, _ = evaluate_policy(model, evaluation, n_eval_episodes=10, deterministic=True)
    assert before < 12.0 and after > before + 8.0, (before, after)


class CountingBuffer(RecurrentSequenceRolloutBuffer):
    """A buffer subclass with one extra keyword argument, counting its resets."""

    def __init__(self, *args: Any, label: str = "", **kwargs: Any) -> None:
        self.label = label
        self.resets = 0
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        self.resets = getattr(self, "resets", 0) + 1
        super().reset()


def test_rollout_buffer_class_and_kwargs_are_used() -> None:
    model = RecurrentTRPO(
        "MlpGruPolicy", pendulum(), rollout_buffer_class=CountingBuffer, rollout_buffer_kwargs={"label": "mine"}, **SMALL
    )
    assert type(model.rollout_buffer) is CountingBuffer and model.rollout_buffer.label == "mine"
    resets = model.rollout_buffer.resets
    model.learn(16 * 2 * 2)
    assert model.rollout_buffer.resets > resets  # the algorithm collected into it
    assert type(RecurrentTRPO("MlpGruPolicy", pendulum(), **SMALL).rollout_buffer) is RecurrentSequenceRolloutBuffer
    with pytest.raises(TypeError, match="rollout_buffer_class must be RecurrentSequenceRolloutBuffer or a subclass"):
        RecurrentTRPO("MlpGruPolicy", pendulum(), rollout_buffer_class=RolloutBuffer, **SMALL)


def test_learn_names_the_tensorboard_run_after_the_class(monkeypatch: pytest.MonkeyPatch) -> None:
    names: list[str] = []
    configure_logger = sb3_utils.configure_logger

    def spy(verbose: int, tensorboard_log: Any, tb_log_name: str, reset_num_timesteps: bool = True) -> Any:
        names.append(tb_log_name)
        return configure_logger(verbose, tensorboard_log, tb_log_name, reset_num_timesteps)

    monkeypatch.setattr(sb3_utils, "configure_logger", spy)
    model = RecurrentTRPO("MlpGruPolicy", pendulum(), **SMALL)
    model.learn(0)
    model.learn(0, tb_log_name="mine")
    assert names == ["RecurrentTRPO", "mine"]
