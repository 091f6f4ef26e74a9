"""Stock SB3 and sb3-contrib algorithms train on a DrivingVecEnv of real US-101 scenes, unmodified."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from sb3_contrib import TRPO, RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from sb3_psgail.envs.vec_env import DrivingVecEnv

HORIZON = 40
N_SLOTS = 16


class CountEpisodeEnds(BaseCallback):
    """Counts the slots that ended, and checks that SB3 saw each end as a truncation with its last observation."""

    def __init__(self) -> None:
        super().__init__()
        self.n_ends = 0

    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        for i in np.flatnonzero(dones):
            assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == (66,)
        self.n_ends += int(dones.sum())
        return True


@pytest.mark.parametrize(
    ("algo", "policy", "kwargs"),
    [
        (PPO, "MlpPolicy", {"n_steps": 64, "batch_size": 256, "n_epochs": 2}),
        (TRPO, "MlpPolicy", {"n_steps": 64, "batch_size": 256}),
        (RecurrentPPO, "MlpLstmPolicy", {"n_steps": 32, "batch_size": 128, "n_epochs": 2}),
    ],
    ids=["PPO", "TRPO", "RecurrentPPO"],
)
def test_stock_algorithm_trains_on_real_scenes_through_truncations(real_scenes, real_sim, algo, policy, kwargs) -> None:
    """A stock SB3/contrib algorithm runs the env through its horizons and updates its policy (whether it gets better
    is not checked: 3000 steps of these penalties are too few to show it)."""
    env = DrivingVecEnv(real_scenes, n_slots=N_SLOTS, agents_per_scene=4, horizon=HORIZON, seed=0, simulator=real_sim)
    model = algo(policy, env, seed=0, device="cpu", **kwargs)
    before = [p.detach().clone() for p in model.policy.parameters()]
    callback = CountEpisodeEnds()
    model.learn(total_timesteps=3000, callback=callback)
    assert model.num_timesteps >= 3000
    assert any(not th.equal(p, q) for p, q in zip(before, model.policy.parameters(), strict=True))
    # 3000 steps over 16 slots is about 190 steps per slot: 4 horizons, every slot ending each time
    assert callback.n_ends >= 4 * N_SLOTS
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (N_SLOTS, 2) and np.isfinite(actions).all()
