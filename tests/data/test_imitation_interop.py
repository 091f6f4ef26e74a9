"""Interoperability with the `imitation` library (the `imitation` extra): demonstrations as Trajectory objects."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sb3_psgail.adversarial import PSGAIL, demonstration_arrays
from sb3_psgail.common.envs import make_straight_road_scene
from sb3_psgail.data.demonstrations import extract_demonstrations, to_imitation_trajectories
from sb3_psgail.envs import DrivingVecEnv

types = pytest.importorskip("imitation.data.types", reason="the 'imitation' extra is not installed")


@pytest.fixture(scope="module")
def demos():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return extract_demonstrations([make_straight_road_scene(12, 60, rng=np.random.default_rng(0))])


def test_trajectories_hold_the_demonstrations(demos):
    trajs = to_imitation_trajectories(demos)
    assert len(trajs) == len(demos)
    for traj, demo in zip(trajs, demos, strict=True):
        assert isinstance(traj, types.Trajectory)
        np.testing.assert_array_equal(traj.obs, demo.observations)
        np.testing.assert_array_equal(traj.acts, demo.actions[:-1])  # one more observation than actions
        assert traj.terminal


def test_psgail_accepts_imitation_trajectories(demos):
    trajs = to_imitation_trajectories(demos)
    obs, acts = demonstration_arrays(trajs)
    assert obs.shape == (sum(len(d) - 1 for d in demos), 66) and acts.shape == (len(obs), 2)
    env = DrivingVecEnv(
        [make_straight_road_scene(12, 60, rng=np.random.default_rng(0))], n_slots=4, agents_per_scene=2, horizon=20
    )
    model = PSGAIL(
        "MlpGruPolicy", env, trajs, n_steps=10, batch_size=40, critic_trainer_kwargs={"n_epochs": 1, "batch_size": 20}
    )
    model.learn(40)
    assert model.n_iterations == 1
