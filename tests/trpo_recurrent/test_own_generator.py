"""Training draws from the model's own generator: whatever else uses torch's and numpy's global generators between
iterations (another model, a user's sampling) leaves the training result unchanged."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.testing.envs import make_pendulum_no_velocity
from sb3_psgail.trpo_recurrent import RecurrentTRPO


class DisturbTheGlobalGenerators(BaseCallback):
    """Between each rollout and its train(), reseed torch's and numpy's global generators; put them back before the
    next rollout, so that the rollouts (whose action noise is SB3's, from the global generator) stay the same."""

    def __init__(self, disturb: bool) -> None:
        super().__init__()
        self.disturb = disturb
        self._saved: tuple[Any, Any] | None = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._saved = (th.get_rng_state(), np.random.get_state())
        if self.disturb:
            th.manual_seed(12345 + self.n_calls)
            np.random.seed(54321 + self.n_calls)

    def _on_rollout_start(self) -> None:
        if self._saved is not None:
            th.set_rng_state(self._saved[0])
            np.random.set_state(self._saved[1])


def train(disturb: bool, policy_kwargs: dict[str, Any]) -> dict[str, th.Tensor]:
    env = DummyVecEnv([make_pendulum_no_velocity, make_pendulum_no_velocity])
    env.seed(0)
    # batch_size below the rollout: the value fit draws its minibatches (feedforward: a permutation; recurrent: the
    # split of contrib's padded minibatches)
    model = RecurrentTRPO(
        "MlpGruPolicy", env, n_steps=16, batch_size=8, n_critic_updates=2, seed=3, policy_kwargs=policy_kwargs
    )
    model.learn(3 * 16 * 2, callback=DisturbTheGlobalGenerators(disturb))
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize(
    "policy_kwargs",
    [{"gru_hidden_size": 8}, {"gru_hidden_size": 8, "enable_critic_gru": True}],
    ids=["feedforward-value", "recurrent-value"],
)
def test_the_global_generators_do_not_change_training(policy_kwargs):
    quiet, disturbed = train(False, policy_kwargs), train(True, policy_kwargs)
    assert [k for k in quiet if not th.equal(quiet[k], disturbed[k])] == []


def test_train_leaves_the_global_generators_as_they_were():
    env = DummyVecEnv([make_pendulum_no_velocity, make_pendulum_no_velocity])
    env.seed(0)
    model = RecurrentTRPO("MlpGruPolicy", env, n_steps=16, batch_size=8, seed=3, policy_kwargs={"gru_hidden_size": 8})
    model.learn(32)  # fills the buffer
    before = (th.get_rng_state(), np.random.get_state()[1].copy())
    model.train()
    assert th.equal(th.get_rng_state(), before[0]) and np.array_equal(np.random.get_state()[1], before[1])
