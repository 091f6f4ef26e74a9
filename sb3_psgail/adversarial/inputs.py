"""What the adversarial trainer is given, checked and put in shape: demonstrations in any accepted form, the driving
env under its wrappers, and a model zip before SB3 reads it.
"""

from __future__ import annotations

import base64
import io
import json
import os
import zipfile
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from sb3_psgail.adversarial.sequences import track_starts
from sb3_psgail.common.model_zip import read_model_data


def demonstration_arrays(demonstrations: Any) -> tuple[np.ndarray, np.ndarray]:
    """Expert observation-action pairs from any accepted form of demonstrations.

    :param demonstrations: a sequence of :class:`~sb3_psgail.experts.demonstrations.Demonstration`, a sequence of
        ``imitation`` ``Trajectory`` objects (their last observation, which has no action, is dropped), or an
        ``(observations, actions)`` pair of arrays
    :return: ``(observations (N, obs_dim), actions (N, act_dim))`` float32
    """
    if isinstance(demonstrations, tuple) and len(demonstrations) == 2 and isinstance(demonstrations[0], np.ndarray):
        obs, acts = (np.asarray(a, dtype=np.float32) for a in demonstrations)
    else:
        items = list(demonstrations)
        if not items:
            raise ValueError("demonstrations are empty")
        if all(hasattr(d, "observations") and hasattr(d, "actions") for d in items):
            obs = np.concatenate([np.asarray(d.observations) for d in items]).astype(np.float32)
            acts = np.concatenate([np.asarray(d.actions) for d in items]).astype(np.float32)
        elif all(hasattr(d, "obs") and hasattr(d, "acts") for d in items):
            obs = np.concatenate([np.asarray(d.obs)[: len(d.acts)] for d in items]).astype(np.float32)
            acts = np.concatenate([np.asarray(d.acts) for d in items]).astype(np.float32)
        else:
            raise TypeError(
                "demonstrations must be Demonstration objects, imitation Trajectory objects or an (obs, acts) tuple, "
                f"got {type(items[0]).__name__}"
            )
    if obs.ndim != 2 or acts.ndim != 2 or len(obs) != len(acts):
        raise ValueError(f"demonstrations: observations {obs.shape} and actions {acts.shape} must be (N, d) with equal N")
    for name, arr in (("observations", obs), ("actions", acts)):
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(
                f"demonstrations: {name} hold NaN or inf ({int(bad.sum())} values; first at row {row}, column {col})"
            )
    return obs, acts


def demonstration_sequences(demonstrations: Any) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The expert pairs as one ``(observations, actions)`` sequence per logged track, in time order.

    :param demonstrations: as for :func:`demonstration_arrays`
    :return: the sequences, or None for an ``(observations, actions)`` pair of arrays, which has no track structure
    """
    if isinstance(demonstrations, tuple) and len(demonstrations) == 2 and isinstance(demonstrations[0], np.ndarray):
        return None
    items = list(demonstrations)
    if all(hasattr(d, "observations") and hasattr(d, "actions") for d in items):
        return [(np.asarray(d.observations, np.float32), np.asarray(d.actions, np.float32)) for d in items]
    return [(np.asarray(d.obs, np.float32)[: len(d.acts)], np.asarray(d.acts, np.float32)) for d in items]


def demonstration_segment_starts(demonstrations: Any) -> np.ndarray | None:
    """Where the rows of :func:`demonstration_arrays` start a run of consecutive pairs of one track: each track's first
    pair and, for :class:`~sb3_psgail.experts.demonstrations.Demonstration` objects, each pair after a gap in its
    ``frames`` (a window of pairs never crosses either).

    :param demonstrations: as for :func:`demonstration_arrays`
    :return: (N,) bool, or None for an ``(observations, actions)`` pair of arrays, which has no track structure
    """
    sequences = demonstration_sequences(demonstrations)
    if sequences is None:
        return None
    items = list(demonstrations)
    frames = [np.asarray(d.frames) for d in items] if all(hasattr(d, "frames") for d in items) else None
    return track_starts(np.array([len(a) for _, a in sequences], dtype=np.int64), frames)


def unwrap_driving_env(env: VecEnv) -> Any:
    """The driving VecEnv under any VecEnv wrappers, or a ValueError if there is none.

    :param env: a ``DrivingVecEnv`` (or a multi-process one) possibly wrapped
    """
    inner = env
    while isinstance(inner, VecEnvWrapper):
        inner = inner.venv
    if not (hasattr(inner, "set_agents_per_scene") and hasattr(inner, "max_agents_per_scene")):
        raise ValueError(
            f"{type(env).__name__} is not a DrivingVecEnv (or SubprocDrivingVecEnv): GAIL and PS-GAIL need the "
            "slot-per-vehicle env of sb3_psgail.envs to control the number of agents per scene"
        )
    return inner


def _check_model_zip(path: str | os.PathLike | io.BufferedIOBase, cls: type) -> None:
    """Name the file in every way a load can fail before SB3's own messages (parameter names, an AssertionError)."""
    data, names = read_model_data(path)
    where = getattr(path, "name", "the file object") if hasattr(path, "read") else os.fspath(path)  # type: ignore[arg-type]
    saved = data.get("_saved_class")
    if "discriminator.pth" not in names and "critic.pth" not in names:
        policy = data.get("policy_class", {}).get("__module__", "?") if isinstance(data.get("policy_class"), dict) else "?"
        raise ValueError(
            f"{where}: not a {cls.__name__} model (it has no discriminator; a RecurrentTRPO or other SB3 zip? policy from "
            f"{policy}); load it with its own class"
        )
    if isinstance(saved, str) and saved != cls.__name__:
        raise ValueError(f"{where}: is a {saved} model, not a {cls.__name__} one: load it with {saved}.load")


#: zip members and saved attributes of models saved while the discriminator was still called "critic"
_OLD_MEMBERS = {"critic.pth": "discriminator.pth", "critic_optimizer.pth": "discriminator_optimizer.pth"}
_OLD_ATTRIBUTES = tuple(
    f"critic_{name}" for name in ("class", "kwargs", "trainer_kwargs", "action", "obs_normalization", "normalize_actions")
)


def renamed_model_zip(path: str) -> str | io.BytesIO:
    """``path``, or for a zip saved with the discriminator's old name ("critic"), an in-memory copy with today's names.

    The committed models of ``benchmarks/results`` were saved before the rename: their zip holds ``critic.pth``,
    ``critic_optimizer.pth`` and ``critic_*`` attributes. This explicit conversion, of names only, lets them load;
    a class pickled by its old path (``sb3_psgail.adversarial.critic...``), the default network before its rename,
    is dropped, so that the default :class:`~sb3_psgail.adversarial.discriminator.WGANGPDiscriminator` is built.

    :param path: a model zip that :func:`_check_model_zip` accepted
    """
    if not os.path.isfile(path):
        path += ".zip"
    with zipfile.ZipFile(path) as z:
        if "critic.pth" not in z.namelist():
            return path
        members = {info.filename: z.read(info) for info in z.infolist()}
    data = json.loads(members["data"])
    for old in _OLD_ATTRIBUTES:
        if old in data:
            data["discriminator_" + old.removeprefix("critic_")] = data.pop(old)
    saved_class = data.get("discriminator_class")
    if isinstance(saved_class, dict) and b"sb3_psgail.adversarial.critic" in base64.b64decode(
        saved_class.get(":serialized:", "")
    ):
        del data["discriminator_class"]
    members["data"] = json.dumps(data, indent=4).encode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, content in members.items():
            z.writestr(_OLD_MEMBERS.get(name, name), content)
    buffer.seek(0)
    return buffer


def _has_monitor(env: VecEnv) -> bool:
    inner = env
    while isinstance(inner, VecEnvWrapper):
        if isinstance(inner, VecMonitor):
            return True
        inner = inner.venv
    return False
