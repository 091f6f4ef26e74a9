"""PSGAIL and GAIL end to end: logging, curriculum, save/load/continue, and the errors raised before training."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common import utils as sb3_utils
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
from sb3_psgail.common.callbacks import CurriculumCallback
from sb3_psgail.envs import DrivingVecEnv

TINY = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 2, "batch_size": 200}, "seed": 0}


def make_env(scene, agents=5, seed=0):
    return DrivingVecEnv([scene], n_slots=10, agents_per_scene=agents, horizon=30, seed=seed)


@pytest.mark.parametrize("algo", [PSGAIL, GAIL, RAIL])
def test_learn_names_the_tensorboard_run_after_the_algorithm(algo, scene, demos, monkeypatch):
    names = []
    configure_logger = sb3_utils.configure_logger

    def spy(verbose, tensorboard_log, tb_log_name, reset_num_timesteps=True):
        names.append(tb_log_name)
        return configure_logger(verbose, tensorboard_log, tb_log_name, reset_num_timesteps)

    monkeypatch.setattr(sb3_utils, "configure_logger", spy)
    model = algo("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.learn(0)
    model.learn(0, tb_log_name="mine")
    assert names == [algo.__name__, "mine"]


@pytest.mark.parametrize("algo", [PSGAIL, GAIL])
def test_learn_logs_every_quantity(algo, scene, demos, tmp_path):
    model = algo("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(400)
    import pandas as pd

    log = pd.read_csv(tmp_path / "progress.csv")
    for key in (
        "disc/loss",
        "disc/gradient_penalty",
        "disc/wasserstein",
        "disc/score_expert_mean",
        "disc/score_gen_mean",
        "disc/reward_mean",
        "disc/reward_std",
        "train/policy_objective",
        "train/kl_divergence_loss",
        "train/is_line_search_success",
        "train/explained_variance",
        "train/std",
        "train/value_loss",
        "rollout/ep_rew_mean",
        "rollout/ep_rew_wrapped_mean",
    ):
        assert key in log.columns, key
        assert log[key].notna().any(), key
    assert model.n_iterations == 2


def test_gail_controls_one_vehicle_per_scene(scene, demos):
    env = make_env(scene, agents=5)
    GAIL("MlpGruPolicy", env, demos, **TINY)
    env.reset()
    assert env.controlled_per_instance() == [1] * 10


def test_curriculum_grows_agents_and_resumes_after_load(scene, demos, tmp_path):
    env = make_env(scene, agents=1)
    curriculum = {"start": 2, "increment": 2, "every_n_iterations": 1, "max_agents": 6}
    model = PSGAIL("MlpGruPolicy", env, demos, curriculum=curriculum, **TINY)
    model.learn(600)  # 3 iterations of 10 slots x 20 steps
    # iteration 2 ran at 2 + 2 * 2 = 6 agents per scene (the cap), and the env is still packed that way
    assert model.agents_per_scene == 6
    assert env.controlled_per_instance() == [6, 4]
    model.save(tmp_path / "psgail")
    loaded = PSGAIL.load(tmp_path / "psgail", env=make_env(scene, agents=1, seed=3), demonstrations=demos)
    assert loaded.n_iterations == 3 and loaded.agents_per_scene == 6
    assert loaded.get_env().get_attr("agents_per_scene")[0] == 6


class PackingRecorder(BaseCallback):
    """Records, for every rollout step, the policy iteration and the agents per instance of the packing that stepped."""

    def __init__(self) -> None:
        super().__init__()
        self.steps: list[tuple[int, tuple[int, ...]]] = []
        self.logged: list[tuple[int, float]] = []
        self._packing: tuple[int, ...] = ()

    def _counts(self) -> tuple[int, ...]:
        return tuple(self.training_env.env_method("controlled_per_instance", indices=[0])[0])

    def _on_rollout_start(self) -> None:
        # the curriculum callback runs before this one, so any re-pack it makes for this iteration is already done
        self._packing = self._counts()

    def _on_step(self) -> bool:
        # the packing read now is the one after the step (an ended episode is re-packed inside step)
        self.steps.append((self.model.n_iterations, self._packing))
        self._packing = self._counts()
        return True

    def _on_rollout_end(self) -> None:
        self.logged.append((self.model.n_iterations, self.logger.name_to_value["curriculum/agents_per_scene"]))


def packing_at(k: int, n_slots: int = 10) -> tuple[int, ...]:
    """The instance sizes of a fresh packing of ``n_slots`` at ``k`` agents per scene: full instances, then the rest."""
    return (k,) * (n_slots // k) + ((n_slots % k,) if n_slots % k else ())


@pytest.mark.parametrize(
    ("n_steps", "every", "via"),
    [(20, 1, "constructor"), (45, 2, "constructor"), (20, 1, "learn")],
    ids=["n_steps<horizon", "n_steps>horizon-every-2", "callback-passed-to-learn"],
)
def test_curriculum_every_rollout_step_runs_at_its_iterations_stage(scene, demos, n_steps, every, via):
    """Iteration i runs at ``agents_at(i)`` from its first step to its last, including iteration 0."""
    env = make_env(scene, agents=1)  # the env's own value differs from every stage of the schedule
    schedule = {"start": 2, "increment": 2, "every_n_iterations": every, "max_agents": 6}
    kwargs = {**TINY, "n_steps": n_steps, "batch_size": 10 * n_steps // 2}
    recorder = PackingRecorder()
    if via == "constructor":
        model = PSGAIL("MlpGruPolicy", env, demos, curriculum=schedule, **kwargs)
        model.learn(10 * n_steps * 5, callback=recorder)
    else:
        model = PSGAIL("MlpGruPolicy", env, demos, **kwargs)
        model.learn(10 * n_steps * 5, callback=[CurriculumCallback(**schedule), recorder])
    cb = CurriculumCallback(**schedule)
    assert model.n_iterations == 5
    assert len(recorder.steps) == 5 * n_steps
    wrong = [(i, packing) for i, packing in recorder.steps if packing != packing_at(cb.agents_at(i))]
    assert not wrong, f"{len(wrong)} of {len(recorder.steps)} steps off the schedule, first: {wrong[:3]}"
    assert recorder.logged == [(i, cb.agents_at(i)) for i in range(5)]
    assert model.agents_per_scene == cb.agents_at(4)


@pytest.mark.parametrize("algo", [PSGAIL, GAIL])
def test_save_load_identical_then_continue(algo, scene, demos, tmp_path):
    model = algo("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.learn(400)
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=make_env(scene), demonstrations=demos)
    for name in ("policy", "discriminator"):
        a, b = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert th.equal(a[k], b[k]), f"{name}.{k}"
    assert loaded.reward_wrapper.get_state() == model.reward_wrapper.get_state()
    obs = make_env(scene).reset()
    act_a, _ = model.predict(obs, deterministic=True)
    act_b, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(act_a, act_b)
    before = [p.detach().clone() for p in loaded.policy.parameters()]
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.n_iterations == model.n_iterations + 1
    assert any(not th.equal(p, q) for p, q in zip(before, loaded.policy.parameters(), strict=True))


def test_save_is_atomic_and_leaves_no_temp_files(scene, demos, tmp_path, monkeypatch):
    """A save that fails half-way (here: the disk fills after half the zip) leaves the previous model loadable and
    unchanged, and no temporary file behind."""
    import stable_baselines3.common.base_class as base_class

    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.save(tmp_path / "m")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]
    saved = (tmp_path / "m.zip").read_bytes()
    real_save = base_class.save_to_zip_file

    def disk_full(save_path, *args, **kwargs):
        real_save(save_path, *args, **kwargs)
        with open(save_path, "r+b") as f:  # what a crash mid-write leaves: a truncated zip
            f.truncate(len(saved) // 2)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(base_class, "save_to_zip_file", disk_full)
    with th.no_grad():
        next(model.policy.parameters()).add_(1.0)  # so a completed save would have changed the file
    with pytest.raises(OSError, match="No space left"):
        model.save(tmp_path / "m")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]
    assert (tmp_path / "m.zip").read_bytes() == saved
    PSGAIL.load(tmp_path / "m", env=make_env(scene))


def test_load_without_demonstrations_predicts_but_refuses_to_learn(scene, demos, tmp_path):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.save(tmp_path / "m")
    loaded = PSGAIL.load(tmp_path / "m", env=make_env(scene))
    loaded.predict(make_env(scene).reset())
    with pytest.raises(ValueError, match="no demonstrations"):
        loaded.learn(100)


def test_bad_inputs_fail_before_training(scene, demos):
    obs = np.concatenate([d.observations for d in demos])
    acts = np.concatenate([d.actions for d in demos])
    with pytest.raises(ValueError, match="observations have shape"):
        PSGAIL("MlpGruPolicy", make_env(scene), (obs[:, :10], acts), **TINY)
    with pytest.raises(ValueError, match="actions have shape"):
        PSGAIL("MlpGruPolicy", make_env(scene), (obs, acts[:, :1]), **TINY)
    bad = obs.copy()
    bad[3, 7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        PSGAIL("MlpGruPolicy", make_env(scene), (bad, acts), **TINY)
    with pytest.raises(ValueError, match="not a DrivingVecEnv"):
        PSGAIL("MlpGruPolicy", DummyVecEnv([lambda: __import__("gymnasium").make("Pendulum-v1")]), (obs, acts), **TINY)
    with pytest.raises(ValueError, match="needs demonstrations"):
        PSGAIL("MlpGruPolicy", make_env(scene), None, **TINY)
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, curriculum={"start": 5, "increment": 50, "max_agents": 500}, **TINY)
    with pytest.raises(ValueError, match="at most"):
        model.learn(100)


def test_curriculum_callback_schedule():
    cb = CurriculumCallback(start=10, increment=10, every_n_iterations=200, max_agents=50)
    assert [cb.agents_at(i) for i in (0, 199, 200, 799, 800, 5000)] == [10, 10, 20, 40, 50, 50]
    assert cb.stage_at(5000) == 4
    with pytest.raises(ValueError):
        CurriculumCallback(start=0)
    with pytest.raises(ValueError):
        CurriculumCallback(start=10, max_agents=5)


def test_nan_in_critic_stops_training_with_a_message(scene, demos, tmp_path):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    model.save(tmp_path / "good")
    with th.no_grad():
        next(model.discriminator.parameters()).fill_(float("nan"))
    with pytest.raises((FloatingPointError, ValueError), match=r"(?i)nan|non-finite"):
        model.learn(400)
    reloaded = PSGAIL.load(tmp_path / "good", env=make_env(scene), demonstrations=demos)
    assert all(th.isfinite(p).all() for p in reloaded.discriminator.parameters())
