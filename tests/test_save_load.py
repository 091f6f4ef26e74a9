"""Every setting of every trainer and of its components survives ``save``/``load`` and ``load_checkpoint``.

The test is generic: it reads each class's constructor signature (the trainer's, the reward wrapper's, the
discriminator's, its trainer's and the policy's), builds a model with a non-default value for every argument it can
(:data:`NON_DEFAULT`; an argument missing from it fails the test, so a new one cannot go untested), saves it, loads
it, and compares every setting and every normaliser's state between the two models. A model of the same class built
with the defaults must differ in each setting, so a value that never reaches its component is caught too.
"""

from __future__ import annotations

import inspect
import re
import io
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.running_mean_std import RunningMeanStd
from torch import nn

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
from sb3_psgail.adversarial.checkpoint import load_checkpoint, save_checkpoint
from sb3_psgail.adversarial.discriminator import WGANGPDiscriminator
from sb3_psgail.adversarial.presets import _MERGED, PRESETS
from sb3_psgail.adversarial.trainer import AdversarialTrainer
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.common.recurrent.buffers import RecurrentSequenceRolloutBuffer
from sb3_psgail.trpo_recurrent import RecurrentTRPO

ALGOS = [PSGAIL, GAIL, RAIL]


class TinyDiscriminator(WGANGPDiscriminator):
    """A discriminator subclass: the non-default ``*_class`` (importable, so the zip names it by reference)."""


class TaggedBuffer(RecurrentSequenceRolloutBuffer):
    """A rollout buffer subclass with a keyword of its own: the non-default ``rollout_buffer_class`` / ``_kwargs``."""

    def __init__(self, *args: Any, tag: str = "", **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.tag = tag


#: A non-default value for every constructor argument of the trainers and of the components their ``*_kwargs`` build,
#: by argument name. Settings only: the model is saved and loaded, not trained.
NON_DEFAULT: dict[str, Any] = {
    # RecurrentTRPO
    "learning_rate": 5e-4,
    "n_steps": 8,
    "batch_size": 16,
    "gamma": 0.9,
    "gae_lambda": 0.9,
    "cg_max_steps": 7,
    "cg_damping": 0.05,
    "line_search_shrinking_factor": 0.5,
    "line_search_max_iter": 7,
    "n_critic_updates": 3,
    "normalize_advantage": False,
    "target_kl": 0.02,
    "fisher_sub_sampling_factor": 2,
    "stats_window_size": 50,
    "verbose": 1,
    "seed": 7,
    "rollout_buffer_class": TaggedBuffer,
    "rollout_buffer_kwargs": {"tag": "non-default"},
    # AdversarialTrainer and its variants
    "discriminator_class": TinyDiscriminator,
    "normalize_observations": False,
    "discriminator_action": "sampled",
    "discriminator_obs_normalization": "expert",
    "discriminator_normalize_actions": False,
    "discriminator_sequence_length": 3,
    "window_encoder": "flat",
    "bc_epochs": 1,
    "bc_kwargs": {"seq_len": 5, "batch_size": 4},
    "log_diagnostics": False,
    "curriculum": {"start": 2, "increment": 2, "every_n_iterations": 1, "max_agents": 6},
    "penalty_weight": 0.5,
    # the reward wrapper (reward_kwargs)
    "normalize_reward": False,
    "update_stats": False,
    "clip_reward": 5.0,
    "env_reward_weight": 0.5,  # RAIL: equal to penalty_weight
    "clip_actions": True,  # discriminator_action="sampled" defaults it to False
    "epsilon": 1e-6,
    "center_reward": False,
    "score_clip": 50.0,
    "stats_momentum": 0.5,
    "record_samples": True,
    # the discriminator (discriminator_kwargs)
    "net_arch": (16,),
    "activation_fn": nn.LeakyReLU,
    "dropout": 0.1,
    # the discriminator's trainer (discriminator_trainer_kwargs)
    "n_epochs": 2,
    "n_batches_per_epoch": 1,
    "gp_weight": 1.0,
    "optimizer_class": th.optim.RMSprop,
    "optimizer_kwargs": {"lr": 1e-4},
    "max_grad_norm": 20.0,
    "n_replay_iterations": 2,
    "dropout_rng": "pcg64",
    "compute_dtype": "float32",
    # the policy (policy_kwargs)
    "ortho_init": False,
    "log_std_init": -0.5,
    "share_features_extractor": False,
    "normalize_images": False,
    "gru_hidden_size": 8,
    "n_gru_layers": 2,
    "enable_critic_gru": True,
    "gru_kwargs": {"dropout": 0.1},
}

#: Per component, values that differ from the trainer-level ones of the same name.
COMPONENT_NON_DEFAULT: dict[str, dict[str, Any]] = {
    "discriminator_trainer": {"batch_size": 64},
    "reward_wrapper": {"stats_window_size": 30},
    "policy": {"net_arch": {"pi": [8], "vf": [8]}, "activation_fn": nn.ReLU, "optimizer_kwargs": {"alpha": 0.9}},
}

#: Arguments that are not settings, or that another argument sets (the reason given).
NOT_SET_HERE = {
    "policy": "the policy class: MlpGruPolicy is the only built-in one",
    "env": "an input",
    "demonstrations": "an input",
    "device": "the host's device",
    "tensorboard_log": "a path: compared, but left unset to keep the test from writing logs",
    "preset": "parametrized",
    "_init_setup_model": "internal",
    # components' inputs and arguments the trainer passes itself
    "venv": "an input",
    "reward_fn": "the trainer's scoring function",
    "observation_dim": "the env's",
    "action_dim": "the env's",
    "discriminator": "the discriminator itself",
    "expert_obs": "the demonstrations",
    "expert_acts": "the demonstrations",
    "expert_windows": "the demonstrations' tracks and discriminator_sequence_length",
    "sequence_length": "discriminator_sequence_length (the discriminator's and the reward wrapper's)",
    "action_space": "the env's, per discriminator_action",
    "logger": "the model's",
    "observation_space": "the env's",
    "lr_schedule": "learning_rate",
    "squash_actions": "derived from discriminator_action (sampled needs False)",
    "squash_output": "needs gSDE, which RecurrentTRPO does not use",
    "features_extractor_class": "normalize_observations",
    "features_extractor_kwargs": "normalize_observations",
}


def _component(model: AdversarialTrainer, kwargs_name: str) -> tuple[str | None, Any]:
    """What a ``<name>_kwargs`` argument configures: the model's attribute ``<name>`` or ``<name>_wrapper``."""
    base = kwargs_name[: -len("_kwargs")]
    for name in (base, f"{base}_wrapper"):
        value = getattr(model, name, None)
        if value is not None:
            return name, value
    return None, None


def _params(fn: Any) -> dict[str, inspect.Parameter]:
    """The named parameters of a callable (no ``*args``/``**kwargs``)."""
    return {
        n: p
        for n, p in inspect.signature(fn).parameters.items()
        if n != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    }


def trainer_params(cls: type) -> dict[str, inspect.Parameter]:
    """The constructor arguments of ``cls`` and of every base class it forwards ``**kwargs`` to."""
    found: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        if klass is object or "__init__" not in vars(klass):
            continue
        if not issubclass(klass, RecurrentTRPO):
            break
        for name, p in _params(klass.__init__).items():
            found.setdefault(name, p)
    return found


def _value(name: str, component: str | None = None) -> Any:
    if component is not None and name in COMPONENT_NON_DEFAULT.get(component, {}):
        return COMPONENT_NON_DEFAULT[component][name]
    if name not in NON_DEFAULT:
        raise AssertionError(f"no non-default value for {component or 'the trainer'}'s argument {name!r}: add one")
    return NON_DEFAULT[name]


def _preset_sets(preset: str | None, name: str, key: str | None = None) -> bool:
    if preset is None:
        return False
    given = PRESETS[preset]
    if key is None:  # a dict the preset merges key by key is set here too, less the preset's keys
        return name in given and name not in _MERGED
    return name in _MERGED and key in (given.get(name) or {})


def non_default_kwargs(cls: type, default_model: AdversarialTrainer, preset: str | None) -> dict[str, Any]:
    """Constructor arguments of ``cls`` with every setting off its default, the preset's own ones left to it."""
    kwargs: dict[str, Any] = {}
    for name in trainer_params(cls):
        if name in NOT_SET_HERE or _preset_sets(preset, name):
            continue
        if name.endswith("_kwargs"):
            attr, component = _component(default_model, name)
            # bc_kwargs: arguments of a function, not of a kept component; rollout_buffer_kwargs: the buffer's own
            # constructor arguments (sizes, spaces, gamma) are the algorithm's, only its extra keywords are settings
            if component is None or name == "rollout_buffer_kwargs":
                kwargs[name] = dict(_value(name))
                continue
            sub = {}
            for key in _params(type(component).__init__):
                if key in NOT_SET_HERE or _preset_sets(preset, name, key) or key in ("seed",):
                    continue
                sub[key] = _value(key, attr)
            kwargs[name] = sub
        else:
            kwargs[name] = _value(name)
    return kwargs


def same(a: Any, b: Any) -> bool:
    """Deep equality of settings and states: tensors, arrays, RunningMeanStd, optimizers, dicts and sequences."""
    if isinstance(a, th.Tensor) or isinstance(b, th.Tensor):
        return isinstance(a, th.Tensor) and isinstance(b, th.Tensor) and a.shape == b.shape and th.equal(a, b)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, RunningMeanStd):
        return isinstance(b, RunningMeanStd) and same(vars(a), vars(b))
    if isinstance(a, th.optim.Optimizer):
        return type(a) is type(b) and same(a.defaults, b.defaults)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


#: attributes under another name than their argument: SB3's own
_STORED_AS = {"policy": "policy_class", "stats_window_size": "_stats_window_size"}


#: components' arguments that are inputs, not settings
_INPUTS = ("venv", "reward_fn", "discriminator", "expert_obs", "expert_acts", "expert_windows", "logger", "lr_schedule")


def settings(model: AdversarialTrainer) -> dict[str, Any]:
    """Every setting of the model and of its components, by ``component.argument``, plus the normalisers' states."""
    out: dict[str, Any] = {}
    for name in trainer_params(type(model)):
        if name in ("env", "demonstrations", "_init_setup_model"):
            continue
        attr = _STORED_AS.get(name, name)
        assert hasattr(model, attr), f"{type(model).__name__} does not keep its argument {name!r}"
        out[name] = getattr(model, attr)
        if not name.endswith("_kwargs"):
            continue
        where, component = _component(model, name)
        if component is None:
            continue
        for key in _params(type(component).__init__):
            if key in _INPUTS:
                continue
            if key in ("observation_space", "action_space") and where == "policy":
                continue
            assert hasattr(component, key), f"{where} ({type(component).__name__}) does not keep its argument {key!r}"
            out[f"{where}.{key}"] = getattr(component, key)
    out["policy.constructor_parameters"] = {
        k: v for k, v in model.policy._get_constructor_parameters().items() if k not in ("observation_space", "lr_schedule")
    }
    # the normalisers: the policy's expert z-score, the discriminator's input normalisation, the reward's statistics
    out["policy.state_dict"] = model.policy.state_dict()
    out["discriminator.state_dict"] = model.discriminator.state_dict()
    out["discriminator_optimizer"] = model.discriminator_optimizer
    out["discriminator_trainer.optimizer"] = model.discriminator_trainer.optimizer
    out["reward_wrapper.score_rms"] = model.reward_wrapper.score_rms
    out["_policy_obs_stats"] = model._policy_obs_stats
    out["agents_per_scene"] = model.agents_per_scene
    return out


def assert_same_settings(a: AdversarialTrainer, b: AdversarialTrainer) -> None:
    sa, sb = settings(a), settings(b)
    assert sa.keys() == sb.keys()
    differ = {k: (sa[k], sb[k]) for k in sa if not same(sa[k], sb[k])}
    assert not differ, f"settings differ after the round trip (saved, loaded): {differ}"


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(12, 60, rng=np.random.default_rng(0), num_lanes=3)


@pytest.fixture(scope="module")
def demos(scene):
    return extract_demonstrations([scene])


def make_env(scene):
    return DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=20, seed=5)


def build(cls, scene, demos, preset, flavour):
    """The default model, and one with non-default settings: every argument (``"all"``) or only the trainer's own,
    leaving the components' settings to the values the trainer derives (``"derived"``)."""
    default = cls("MlpGruPolicy", make_env(scene), demos, preset=preset)
    kwargs = non_default_kwargs(cls, default, preset)
    if flavour == "derived":
        kwargs = {k: v for k, v in kwargs.items() if not k.endswith("_kwargs") or k == "bc_kwargs"}
    model = cls("MlpGruPolicy", make_env(scene), demos, preset=preset, **kwargs)
    # normaliser states off their initial values
    model.reward_wrapper.set_state({"mean": 1.5, "var": 2.5, "count": 10.0})
    model._policy_obs_stats = (np.full(model.observation_space.shape, 0.5), np.full(model.observation_space.shape, 2.0))
    return default, model


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("flavour", ["all", "derived"])
@pytest.mark.parametrize("preset", [None, *PRESETS])
@pytest.mark.parametrize("cls", ALGOS, ids=lambda c: c.__name__)
def test_every_setting_survives_save_and_load(cls, preset, flavour, scene, demos, tmp_path):
    default, model = build(cls, scene, demos, preset, flavour)
    if preset is None and flavour == "all":
        # the test exercises what it claims: every setting is off its default
        sd, sm = settings(default), settings(model)
        equal = sorted(k for k in sm if k in sd and same(sd[k], sm[k]) and not k.endswith("state_dict"))
        expected = {"device", "tensorboard_log", "preset", "agents_per_scene", "discriminator_trainer.device"}
        expected |= {"discriminator_trainer.action_space", "policy.squash_output", "policy.squash_actions"}
        expected |= {"policy.features_extractor_class", "policy.features_extractor_kwargs"}
        expected |= {"discriminator_trainer.seed", "policy", "discriminator.observation_dim", "discriminator.action_dim"}
        # discriminator_action="sampled" derives False, which the explicit True overrides: back to the default's value
        expected.add("reward_wrapper.clip_actions")
        assert set(equal) <= expected, f"not off their defaults: {sorted(set(equal) - expected)}"
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", make_env(scene), demonstrations=demos)
    assert_same_settings(model, loaded)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("preset", [None, *PRESETS])
@pytest.mark.parametrize("cls", ALGOS, ids=lambda c: c.__name__)
def test_every_setting_survives_a_checkpoint(cls, preset, scene, demos, tmp_path):
    _, model = build(cls, scene, demos, preset, "derived")
    save_checkpoint(model, tmp_path / "iter_000000")
    loaded = load_checkpoint(tmp_path / "iter_000000", make_env(scene), demos)
    assert type(loaded) is cls
    assert_same_settings(model, loaded)


def test_the_reported_losses(scene, demos, tmp_path):
    """The three settings the bug reports named, spelled out."""
    rail = RAIL("MlpGruPolicy", make_env(scene), demos, penalty_weight=0.5, n_steps=8, batch_size=16)
    rail.save(tmp_path / "rail.zip")
    assert RAIL.load(tmp_path / "rail.zip", make_env(scene)).reward_wrapper.env_reward_weight == 0.5
    original = PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="original", n_steps=8, batch_size=16)
    original.save(tmp_path / "original.zip")
    w = PSGAIL.load(tmp_path / "original.zip", make_env(scene)).reward_wrapper
    assert (w.clip_actions, w.center_reward, w.score_clip, w.stats_momentum) == (False, False, 100.0, 0.01)
    sampled = GAIL("MlpGruPolicy", make_env(scene), demos, discriminator_action="sampled", n_steps=8, batch_size=16)
    sampled.save(tmp_path / "sampled.zip")
    assert GAIL.load(tmp_path / "sampled.zip", make_env(scene)).reward_wrapper.clip_actions is False


#: a train run of the CLI small enough for a test (one scene of the embedded synthetic traffic)
CLI_TINY = [
    "--n-slots", "4", "--n-steps", "8", "--horizon", "20", "--agents-per-scene", "2", "--curriculum-increment", "0",
    "--disc-epochs", "1", "--disc-batch-size", "64", "--eval-rollouts", "0", "--no-progress-bar", "--no-tensorboard",
    "--verbose", "0", "--checkpoint-every", "1",
]  # fmt: skip


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize(("algo", "preset"), [("rail", "original"), ("gail", "legacy"), ("psgail", None)])
def test_every_setting_survives_train_resume(algo, preset, tmp_path, monkeypatch):
    """``train --resume`` continues with the settings the run was started with: the model that the first run saved
    last and the one the resumed run loads from that checkpoint agree in every setting and state."""
    import copy

    from sb3_psgail.adversarial import checkpoint
    from sb3_psgail.cli.main import main

    seen: list[dict[str, Any]] = []
    save, load = checkpoint.TrainingCheckpointCallback.save, checkpoint.load_checkpoint

    def saving(self, state=None):  # the first run's model as it writes its checkpoint
        seen.append(copy.deepcopy(settings(self.model)))
        return save(self, state)

    def loading(*args, **kwargs):  # the resumed run's model before it trains
        model = load(*args, **kwargs)
        seen.append(copy.deepcopy(settings(model)))
        return model

    monkeypatch.setattr(checkpoint.TrainingCheckpointCallback, "save", saving)
    monkeypatch.setattr(checkpoint, "load_checkpoint", loading)
    run = tmp_path / "run"
    extra = ["--preset", preset] if preset else []
    extra += ["--penalty-weight", "0.5"] if algo == "rail" else []
    assert main(["train", "--algo", algo, *extra, *CLI_TINY, "--iterations", "1", "--output", str(run)]) == 0
    assert main(["train", "--resume", str(run), "--iterations", "2", "--verbose", "0"]) == 0
    first, resumed = seen[0], seen[1]
    differ = {k: (first[k], resumed[k]) for k in first if not same(first[k], resumed[k])}
    assert not differ, f"train --resume changed settings (saved, resumed): {differ}"
    if algo == "rail":
        assert resumed["reward_wrapper.env_reward_weight"] == 0.5
    if preset == "original":
        assert (resumed["reward_wrapper.clip_actions"], resumed["reward_wrapper.score_clip"]) == (False, 100.0)


# ---------------------------------------------------------------------------------------------------------------------
# SB3's conventions: file objects, the positional order of load, a function as callback
@pytest.mark.parametrize("cls", [*ALGOS, RecurrentTRPO], ids=lambda c: c.__name__)
def test_save_and_load_take_file_objects(cls, scene, demos):
    extra = {} if cls is RecurrentTRPO else {"demonstrations": demos}
    model = cls("MlpGruPolicy", make_env(scene), n_steps=8, batch_size=16, seed=1, **extra)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = cls.load(buffer, make_env(scene), "cpu", **extra)
    assert type(loaded) is cls
    sa, sb = model.policy.state_dict(), loaded.policy.state_dict()
    assert [k for k in sa if not th.equal(sa[k], sb[k])] == []
    if cls is not RecurrentTRPO:
        assert_same_settings(model, loaded)


@pytest.mark.parametrize("cls", [*ALGOS, RecurrentTRPO], ids=lambda c: c.__name__)
def test_load_keeps_the_positional_order_of_sb3(cls):
    from stable_baselines3.common.base_class import BaseAlgorithm

    ours, sb3 = inspect.signature(cls.load).parameters, inspect.signature(BaseAlgorithm.load).parameters
    positional = [n for n, p in ours.items() if p.kind is p.POSITIONAL_OR_KEYWORD]
    assert positional == [n for n, p in sb3.items() if p.kind is p.POSITIONAL_OR_KEYWORD]
    if "demonstrations" in ours:
        assert ours["demonstrations"].kind is inspect.Parameter.KEYWORD_ONLY


def test_load_with_a_positional_device(scene, demos, tmp_path):
    PSGAIL("MlpGruPolicy", make_env(scene), demos, n_steps=8, batch_size=16).save(tmp_path / "m.zip")
    loaded = PSGAIL.load(tmp_path / "m.zip", make_env(scene), "cpu", demonstrations=demos)
    assert loaded.device == th.device("cpu") and loaded.discriminator_trainer is not None


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_learn_takes_a_function_as_callback(scene, demos):
    """SB3 wraps a callable ``callback(locals, globals) -> bool`` in a ConvertCallback; returning False stops."""
    calls: list[int] = []

    def stop_after_three(local_vars: dict[str, Any], global_vars: dict[str, Any]) -> bool:
        calls.append(local_vars["self"].num_timesteps)
        return len(calls) < 3

    model = GAIL(
        "MlpGruPolicy", make_env(scene), demos, n_steps=8, batch_size=16, discriminator_trainer_kwargs={"n_epochs": 1}
    )
    model.learn(64, callback=stop_after_three)
    assert len(calls) == 3 and model.num_timesteps == 3 * model.n_envs


# ---------------------------------------------------------------------------------------------------------------------
# loading by the saved class, and what is not a model
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("cls", [*ALGOS, RecurrentTRPO], ids=lambda c: c.__name__)
def test_load_model_loads_by_the_saved_class(cls, scene, demos, tmp_path):
    from sb3_psgail.adversarial.checkpoint import load_model

    extra = {} if cls is RecurrentTRPO else {"demonstrations": demos}
    cls("MlpGruPolicy", make_env(scene), n_steps=8, batch_size=16, **extra).save(tmp_path / "m.zip")
    assert type(load_model(tmp_path / "m.zip")) is cls
    if cls is not RecurrentTRPO:
        with pytest.raises(ValueError, match=rf"m\.zip: is a {cls.__name__} model, not a RecurrentTRPO one"):
            RecurrentTRPO.load(tmp_path / "m.zip")


def _not_models(tmp_path):
    """A damaged zip, a zip without the ``data`` record, and a folder, each with what the message must say."""
    import zipfile

    (tmp_path / "corrupt.zip").write_bytes(b"PK\x03\x04 not really a zip")
    with zipfile.ZipFile(tmp_path / "nodata.zip", "w") as z:
        z.writestr("policy.pth", b"")
    (tmp_path / "folder").mkdir()
    return [
        (tmp_path / "corrupt.zip", "not a readable model zip .*; was the save interrupted"),
        (tmp_path / "nodata.zip", r"not a readable model zip \(no 'data' record\); expected a model zip"),
        (tmp_path / "folder", "is a folder; expected a model zip"),
    ]


@pytest.mark.parametrize("cls", [*ALGOS, RecurrentTRPO], ids=lambda c: c.__name__)
def test_load_names_what_is_not_a_model(cls, tmp_path):
    from sb3_psgail.adversarial.checkpoint import load_model

    for path, expected in _not_models(tmp_path):
        for load in (cls.load, load_model):
            with pytest.raises(ValueError, match=str(path.name) + ".*" + expected):
                load(path)


@pytest.mark.parametrize("command", ["evaluate", "render"])
def test_the_cli_refuses_what_is_not_a_model_in_one_line(command, tmp_path, capsys):
    from sb3_psgail.cli.main import main

    for path, expected in _not_models(tmp_path):
        out = tmp_path / f"out_{path.stem}.gif"
        assert main([command, "--model", str(path), "--output", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert str(path) in err and re.search(expected, err), err


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluate_takes_a_rail_model(scene, demos, tmp_path):
    from sb3_psgail.cli.main import main

    RAIL("MlpGruPolicy", make_env(scene), demos, n_steps=8, batch_size=16).save(tmp_path / "rail" / "model.zip")
    args = ["--n-rollouts", "1", "--horizon", "10", "--n-controlled", "2", "--no-baselines"]
    assert main(["evaluate", "--model", str(tmp_path / "rail" / "model.zip"), "--output", str(tmp_path / "ev"), *args]) == 0
    assert (tmp_path / "ev" / "results.json").is_file()


# ---------------------------------------------------------------------------------------------------------------------
# the observation settings travel with the model
def _env_with(scene, config=None):
    return DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=20, seed=5, observation_config=config)


@pytest.mark.parametrize("cls", [PSGAIL, RecurrentTRPO], ids=lambda c: c.__name__)
def test_the_observation_config_is_saved_and_a_different_one_refused(cls, scene, demos, tmp_path):
    from sb3_psgail.sim.config import ObservationConfig

    config = ObservationConfig(lidar_range=100.0, censor_time=20.0)
    extra = {} if cls is RecurrentTRPO else {"demonstrations": demos}
    model = cls("MlpGruPolicy", _env_with(scene, config), n_steps=8, batch_size=16, **extra)
    assert model.observation_config == config
    model.save(tmp_path / "m.zip")
    assert cls.load(tmp_path / "m.zip").observation_config == config  # without an env too
    assert cls.load(tmp_path / "m.zip", _env_with(scene, config), **extra).observation_config == config
    expected = r"lidar_range: model 100\.0, the env 50\.0; censor_time: model 20\.0, the env 30\.0"
    with pytest.raises(ValueError, match=expected):
        cls.load(tmp_path / "m.zip", _env_with(scene), **extra)
    with pytest.raises(ValueError, match=expected):
        model.set_env(_env_with(scene))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluation_uses_the_model_observation_config(scene, demos, tmp_path):
    from sb3_psgail.evaluation import evaluate
    from sb3_psgail.sim.config import ObservationConfig
    from sb3_psgail.sim.simulator import Simulator

    config = ObservationConfig(lidar_range=100.0)
    PSGAIL("MlpGruPolicy", _env_with(scene, config), demos, n_steps=8, batch_size=16).save(tmp_path / "m.zip")
    model = PSGAIL.load(tmp_path / "m.zip")
    kwargs = {"n_controlled": 2, "n_rollouts": 2, "horizon": 10}
    implicit = evaluate(model, [scene], **kwargs)
    explicit = evaluate(model, [scene], observation_config=config, **kwargs)
    assert implicit.equals(explicit)
    with pytest.raises(ValueError, match=r"lidar_range: model 100\.0, the simulator 50\.0"):
        evaluate(model, None, simulator=Simulator([scene]), **kwargs)
    with pytest.raises(ValueError, match=r"lidar_range: model 100\.0, observation_config 60\.0"):
        evaluate(model, [scene], observation_config=ObservationConfig(lidar_range=60.0), **kwargs)
