"""One owner per setting: ``discriminator_class`` next to ``discriminator_kwargs``, and ``agents_per_scene`` held by the "
"env only."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_psgail.adversarial import GAIL, PSGAIL, WGANGPDiscriminator
from sb3_psgail.common.callbacks import CurriculumCallback
from sb3_psgail.envs import DrivingVecEnv

TINY = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 2, "batch_size": 200}, "seed": 0}


def make_env(scene, agents=5, seed=0):  # type: ignore[no-untyped-def]
    return DrivingVecEnv([scene], n_slots=10, agents_per_scene=agents, horizon=30, seed=seed)


class ScaledDiscriminator(WGANGPDiscriminator):
    """A custom discriminator: the WGAN-GP discriminator with its score multiplied by a constructor argument."""

    def __init__(self, observation_dim: int, action_dim: int, scale: float = 1.0, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(observation_dim, action_dim, **kwargs)
        self.scale = scale
        self.n_scored = 0

    def score_normalized(self, z: th.Tensor) -> th.Tensor:
        self.n_scored += 1
        return super().score_normalized(z) * self.scale


# ----------------------------------------------------------------------------------------------------------------------
# discriminator_class
def test_custom_critic_class_trains_saves_and_loads(scene, demos, tmp_path) -> None:  # type: ignore[no-untyped-def]
    model = PSGAIL(
        "MlpGruPolicy",
        make_env(scene),
        demos,
        discriminator_class=ScaledDiscriminator,
        discriminator_kwargs={"scale": 3.0},
        **TINY,
    )
    assert type(model.discriminator) is ScaledDiscriminator and model.discriminator.scale == 3.0
    model.learn(200)
    assert model.discriminator.n_scored > 0  # the custom score was what trained and rewarded
    obs, acts = demos[0].observations[:5], demos[0].actions[:5]
    base = WGANGPDiscriminator(obs.shape[1], acts.shape[1])
    base.load_state_dict(model.discriminator.state_dict())
    np.testing.assert_allclose(model.discriminator.predict_scores(obs, acts), 3.0 * base.predict_scores(obs, acts), rtol=1e-5)
    model.save(tmp_path / "m")
    loaded = PSGAIL.load(tmp_path / "m", env=make_env(scene), demonstrations=demos)
    assert (
        loaded.discriminator_class is ScaledDiscriminator
        and type(loaded.discriminator) is ScaledDiscriminator
        and loaded.discriminator.scale == 3.0
    )
    np.testing.assert_array_equal(
        loaded.discriminator.predict_scores(obs, acts), model.discriminator.predict_scores(obs, acts)
    )


def test_default_critic_class_is_wgan_gp(scene, demos) -> None:  # type: ignore[no-untyped-def]
    model = GAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    assert model.discriminator_class is WGANGPDiscriminator and type(model.discriminator) is WGANGPDiscriminator


class NotADiscriminator(nn.Module):
    def forward(self, x: th.Tensor) -> th.Tensor:
        return x


class WrongDims(WGANGPDiscriminator):
    def __init__(self, observation_dim: int, action_dim: int) -> None:
        super().__init__(observation_dim + 1, action_dim)


@pytest.mark.parametrize(
    ("discriminator_class", "error", "match"),
    [
        (WGANGPDiscriminator(3, 2), TypeError, "discriminator_class must be a class"),
        (dict, TypeError, "discriminator_class must subclass WGANGPDiscriminator"),
        (NotADiscriminator, TypeError, r"lacks its methods \['fit_input_normalization'"),
        (WrongDims, ValueError, "discriminator_class WrongDims built a discriminator of observation_dim=67"),
    ],
    ids=["instance", "not-a-module", "module-without-the-interface", "wrong-dims"],
)
def test_bad_critic_class(scene, demos, discriminator_class, error, match) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(error, match=match):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_class=discriminator_class, **TINY)


# ----------------------------------------------------------------------------------------------------------------------
# agents_per_scene: the env owns it
def test_model_reads_agents_per_scene_from_the_env(scene, demos) -> None:  # type: ignore[no-untyped-def]
    env = make_env(scene, agents=5)
    model = PSGAIL("MlpGruPolicy", env, demos, **TINY)
    assert model.agents_per_scene == 5
    env.set_agents_per_scene(2)
    assert model.agents_per_scene == 2  # no copy to drift
    with pytest.raises(AttributeError):
        model.agents_per_scene = 3  # type: ignore[misc]
    assert "agents_per_scene" not in vars(model)


def test_curriculum_writes_only_the_env_and_start_none_reads_it(scene, demos, tmp_path) -> None:  # type: ignore[no-untyped-def]
    env = make_env(scene, agents=3)
    schedule = {"start": None, "increment": 1, "every_n_iterations": 1, "max_agents": 5}
    model = PSGAIL("MlpGruPolicy", env, demos, curriculum=schedule, **TINY)
    model.learn(600)  # iterations 0, 1, 2 at 3, 4, 5 agents
    assert model.curriculum is not None and model.curriculum["start"] == 3  # fixed at the first learn, saved
    assert env.agents_per_scene == 5 and model.agents_per_scene == 5 and "agents_per_scene" not in vars(model)
    assert CurriculumCallback(**model.curriculum).agents_at(2) == 5
    model.save(tmp_path / "m")
    loaded = PSGAIL.load(tmp_path / "m", env=make_env(scene, agents=1, seed=3), demonstrations=demos)
    assert loaded.agents_per_scene == 5 and loaded.get_env().get_attr("agents_per_scene")[0] == 5
    no_env = PSGAIL.load(tmp_path / "m")
    assert no_env.agents_per_scene == 5  # the value saved with the model


def test_curriculum_start_none_errors(scene, demos) -> None:  # type: ignore[no-untyped-def]
    cb = CurriculumCallback(start=None, max_agents=4)
    with pytest.raises(RuntimeError, match="read from the training env"):
        cb.agents_at(0)
    model = PSGAIL("MlpGruPolicy", make_env(scene, agents=5), demos, **TINY)
    with pytest.raises(ValueError, match=r"max_agents \(4\) must be >= start \(the env's agents_per_scene, 5\)"):
        model.learn(200, callback=cb)
    with pytest.raises(ValueError, match="start must be an integer >= 1 or None"):
        CurriculumCallback(start=0)
