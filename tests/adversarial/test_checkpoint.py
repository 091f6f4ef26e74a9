"""Checkpoints: a run stopped after k iterations and resumed equals the run that never stopped, bit for bit on CPU."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
from sb3_psgail.adversarial.checkpoint import (
    TrainingCheckpointCallback,
    find_checkpoints,
    load_checkpoint,
    save_checkpoint,
    write_folder_atomically,
)
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv

# horizon 30 against rollouts of 20 steps: every checkpoint falls in the middle of episodes
TINY = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 2, "batch_size": 200}, "seed": 3}
CURRICULUM = {"start": 2, "increment": 2, "every_n_iterations": 1, "max_agents": 6}
BATCH = 10 * 20
N, K = 4, 2


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(40, 200, rng=np.random.default_rng(0), num_lanes=4)


@pytest.fixture(scope="module")
def demos(scene):
    return extract_demonstrations([scene])


def make_env(scene):
    return DrivingVecEnv([scene], n_slots=10, agents_per_scene=2, horizon=30, seed=5)


def make_model(algo, scene, demos):
    kwargs = {"curriculum": CURRICULUM} if algo is PSGAIL else {}
    return algo("MlpGruPolicy", make_env(scene), demos, **kwargs, **TINY)


def assert_same_training(a, b):
    """Every parameter and optimizer moment, the counters, the reward normaliser and the env sampler agree exactly."""
    assert (a.n_iterations, a.num_timesteps, a.agents_per_scene) == (b.n_iterations, b.num_timesteps, b.agents_per_scene)
    for name in ("policy", "discriminator"):
        sa, sb = getattr(a, name).state_dict(), getattr(b, name).state_dict()
        assert sa.keys() == sb.keys()
        for key in sa:
            assert th.equal(sa[key], sb[key]), f"{name}.{key} differs"
    for name in ("discriminator_optimizer",):
        sa, sb = getattr(a, name).state_dict()["state"], getattr(b, name).state_dict()["state"]
        for key in sa:
            for field in ("exp_avg", "exp_avg_sq"):
                assert th.equal(sa[key][field], sb[key][field]), f"{name} {key} {field} differs"
    assert a.reward_wrapper.get_state() == b.reward_wrapper.get_state()
    assert a.discriminator_trainer.n_updates == b.discriminator_trainer.n_updates
    ea, eb = a.env.unwrapped if hasattr(a.env, "unwrapped") else a.env, b.env
    del ea, eb
    from sb3_psgail.adversarial.inputs import unwrap_driving_env

    assert unwrap_driving_env(a.env)._rng.bit_generator.state == unwrap_driving_env(b.env)._rng.bit_generator.state
    np.testing.assert_array_equal(a._last_obs, b._last_obs)


@pytest.mark.parametrize("algo", [PSGAIL, GAIL])
def test_resume_from_a_periodic_checkpoint_equals_the_straight_run(algo, scene, demos, tmp_path):
    straight = make_model(algo, scene, demos)
    straight.learn(N * BATCH, callback=TrainingCheckpointCallback(tmp_path / "ckpt", save_freq=K, keep=None))
    assert [p.name for p in find_checkpoints(tmp_path / "ckpt")] == ["iter_000002", "iter_000004"]

    resumed = load_checkpoint(tmp_path / "ckpt" / "iter_000002", make_env(scene), demos)
    assert type(resumed) is algo and resumed.n_iterations == K and resumed.num_timesteps == K * BATCH
    resumed.learn((N - K) * BATCH, reset_num_timesteps=False)
    assert_same_training(straight, resumed)


def test_a_zip_alone_does_not_resume_exactly(scene, demos, tmp_path):
    """The control: without the training state (the discriminator replay, the env sampler, ...) the runs part ways."""
    straight = make_model(PSGAIL, scene, demos)
    straight.learn(N * BATCH, callback=TrainingCheckpointCallback(tmp_path / "ckpt", save_freq=K, keep=None))
    zip_only = PSGAIL.load(tmp_path / "ckpt" / "iter_000002" / "model.zip", env=make_env(scene), demonstrations=demos)
    zip_only.learn((N - K) * BATCH, reset_num_timesteps=False)
    with pytest.raises(AssertionError):
        assert_same_training(straight, zip_only)


class StopAfter(BaseCallback):
    """Asks the checkpoint callback to stop a few steps into iteration ``k`` (as the CLI's SIGINT handler does)."""

    def __init__(self, ckpt: TrainingCheckpointCallback, k: int) -> None:
        super().__init__()
        self.ckpt, self.k, self.steps = ckpt, k, 0

    def _on_step(self) -> bool:
        if self.model.n_iterations == self.k:
            self.steps += 1
            if self.steps == 7:
                self.ckpt.request_stop()
        return True


def test_stop_mid_rollout_saves_the_last_boundary_and_resumes_exactly(scene, demos, tmp_path):
    straight = make_model(PSGAIL, scene, demos)
    straight.learn(N * BATCH)

    stopped = make_model(PSGAIL, scene, demos)
    ckpt = TrainingCheckpointCallback(tmp_path / "ckpt", save_freq=0)
    stopped.learn(N * BATCH, callback=[StopAfter(ckpt, K), ckpt])
    assert stopped.n_iterations == K and stopped.num_timesteps == K * BATCH + 7 * 10
    assert ckpt.restore_last_boundary()
    assert stopped.num_timesteps == K * BATCH
    folder = ckpt.save()
    assert folder.name == "iter_000002"

    resumed = load_checkpoint(folder, make_env(scene), demos)
    resumed.learn(N * BATCH - resumed.num_timesteps, reset_num_timesteps=False)
    assert_same_training(straight, resumed)


def test_keep_deletes_the_oldest_checkpoints(scene, demos, tmp_path):
    model = make_model(PSGAIL, scene, demos)
    model.learn(N * BATCH, callback=TrainingCheckpointCallback(tmp_path / "ckpt", save_freq=1, keep=2))
    assert [p.name for p in find_checkpoints(tmp_path / "ckpt")] == ["iter_000003", "iter_000004"]


def test_a_half_written_checkpoint_is_ignored_and_cleaned_up(scene, demos, tmp_path):
    model = make_model(PSGAIL, scene, demos)
    target = tmp_path / "ckpt" / "iter_000000"

    def killed(tmp):
        (tmp / "model.zip").write_bytes(b"PK")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_folder_atomically(target, killed)
    assert not target.exists() and find_checkpoints(tmp_path / "ckpt") == []
    save_checkpoint(model, target, {"seed": 3})
    assert find_checkpoints(tmp_path / "ckpt") == [target]
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["iter_000000"]  # the partial folder is gone


def test_a_rail_checkpoint_loads_as_rail_without_naming_the_class(scene, demos, tmp_path):
    model = RAIL("MlpGruPolicy", make_env(scene), demos, curriculum=CURRICULUM, **TINY)
    model.learn(BATCH)
    save_checkpoint(model, tmp_path / "c")
    resumed = load_checkpoint(tmp_path / "c", make_env(scene), demos)
    assert type(resumed) is RAIL and resumed.n_iterations == 1


def test_checkpoint_of_another_class_is_refused(scene, demos, tmp_path):
    model = make_model(GAIL, scene, demos)
    save_checkpoint(model, tmp_path / "c")
    with pytest.raises(ValueError, match="is a GAIL model, not a PSGAIL one"):
        load_checkpoint(tmp_path / "c", make_env(scene), demos, cls=PSGAIL)


# ----------------------------------------------------------------------------------------------------------------
# the model zip itself
def test_load_names_the_file_and_checks_the_class(scene, demos, tmp_path):
    from sb3_psgail.trpo_recurrent import RecurrentTRPO

    gail = make_model(GAIL, scene, demos)
    gail.save(tmp_path / "gail.zip")
    with pytest.raises(ValueError, match=r"gail\.zip: is a GAIL model, not a PSGAIL one: load it with GAIL\.load"):
        PSGAIL.load(tmp_path / "gail.zip")
    assert type(GAIL.load(tmp_path / "gail.zip")) is GAIL
    RecurrentTRPO("MlpGruPolicy", make_env(scene), n_steps=20, batch_size=100).save(tmp_path / "trpo.zip")
    with pytest.raises(ValueError, match=r"trpo\.zip: not a PSGAIL model \(it has no discriminator"):
        PSGAIL.load(tmp_path / "trpo.zip")
    with pytest.raises(FileNotFoundError, match=r"nope\.zip: no such model file"):
        PSGAIL.load(tmp_path / "nope.zip")  # not "nope.zip.zip"
    data = (tmp_path / "gail.zip").read_bytes()
    (tmp_path / "cut.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut\.zip: not a readable model zip"):
        GAIL.load(tmp_path / "cut.zip")


def test_save_leaves_no_stray_temporary_and_uses_the_umask(scene, demos, tmp_path):
    import os

    model = make_model(PSGAIL, scene, demos)
    stale = tmp_path / ".model.zip.partial"  # left by a save that was killed
    stale.write_bytes(b"half a zip")
    old = os.umask(0o022)
    try:
        model.save(tmp_path / "model.zip")
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]
    assert (tmp_path / "model.zip").stat().st_mode & 0o777 == 0o644  # was 0600 (mkstemp)
