"""Interoperability with the `imitation` library (the `imitation` extra): demonstrations as Trajectory objects."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch as th

from sb3_psgail.adversarial import PSGAIL, demonstration_arrays
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations, to_imitation_trajectories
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
    """Trajectories train PS-GAIL exactly as the pairs they hold would: same expert data, same discriminator and policy after
    an iteration (the last action of each demonstration has no place in a Trajectory, so those pairs are not in it)."""
    trajs = to_imitation_trajectories(demos)
    obs, acts = demonstration_arrays(trajs)
    pairs = (np.concatenate([d.observations[:-1] for d in demos]), np.concatenate([d.actions[:-1] for d in demos]))
    np.testing.assert_array_equal(obs, pairs[0])
    np.testing.assert_array_equal(acts, pairs[1])
    scene = make_straight_road_scene(12, 60, rng=np.random.default_rng(0))
    models = []
    for expert in (trajs, pairs):  # one after the other: each seeds the global torch generator
        env = DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=20, seed=0)
        kwargs = {"n_steps": 10, "batch_size": 40, "discriminator_trainer_kwargs": {"n_epochs": 1, "batch_size": 20}}
        models.append(PSGAIL("MlpGruPolicy", env, expert, seed=0, **kwargs))
        models[-1].learn(40)
        assert models[-1].n_iterations == 1
    for name in ("discriminator", "policy"):
        a, b = (getattr(m, name).state_dict() for m in models)
        for key in a:
            assert th.equal(a[key], b[key]), f"{name}.{key}"
