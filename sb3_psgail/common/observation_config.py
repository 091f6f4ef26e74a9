"""The observation settings a model was trained with: read from its env, saved with it, checked against any env or
simulator it is later run on, so that a model is never fed features computed another way without a word."""

from __future__ import annotations

import dataclasses
from typing import Any

from stable_baselines3.common.vec_env import VecEnvWrapper


def observation_config_of(env: Any) -> Any | None:
    """The ``observation_config`` of a driving env under any VecEnv wrappers (None for other envs).

    :param env: a VecEnv, possibly wrapped
    """
    inner = env
    while isinstance(inner, VecEnvWrapper):
        inner = inner.venv
    return getattr(inner, "observation_config", None)


def model_observation_config(model_or_driver: Any) -> Any | None:
    """The observation settings a model (or the model inside a policy driver) was trained with, if it records them.

    :param model_or_driver: a model, a :class:`~sb3_psgail.evaluation.drivers.PolicyDriver` or any driver
    """
    found = getattr(model_or_driver, "observation_config", None)
    if found is None and hasattr(model_or_driver, "model"):
        found = getattr(model_or_driver.model, "observation_config", None)
    return found if dataclasses.is_dataclass(found) else None


def check_observation_config(saved: Any | None, given: Any | None, where: str) -> None:
    """Refuse observation settings that differ from the model's, naming every differing field.

    :param saved: the model's settings (None: nothing to check)
    :param given: those of the env or simulator it is to run on (None: nothing to check)
    :param where: what ``given`` belongs to, for the message ("the env", "the simulator")
    :raises ValueError: the settings differ
    """
    if saved is None or given is None or saved == given:
        return
    if type(saved) is not type(given) or not dataclasses.is_dataclass(saved):
        raise ValueError(f"{where} observes with {given!r}, the model was trained with {saved!r}")
    differ = [
        f"{f.name}: model {getattr(saved, f.name)!r}, {where} {getattr(given, f.name)!r}"
        for f in dataclasses.fields(saved)
        if getattr(saved, f.name) != getattr(given, f.name)
    ]
    raise ValueError(
        f"{where} computes observations with other settings than the model was trained with ({'; '.join(differ)}); "
        "build it with observation_config=model.observation_config"
    )
