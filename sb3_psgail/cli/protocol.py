"""One verdict protocol for ``train`` and ``evaluate``: which scenes validate, how they are rolled out, and the first
line that says so in words.

``train`` splits its ``--data`` (or takes ``--val-data``) before anything sees the scenes, records the split and the
verdict's settings in ``config.json``, and ends with the verdict; ``evaluate`` on that model, without ``--data``,
reloads the same validation scenes and uses the same settings, so the two print the same table. Scenes are told
apart by their ``scene_id`` (the file stem, plus a suffix when one file holds several scenes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_psgail.cli.config import ConfigError
from sb3_psgail.cli.data_commands import describe_data, synthetic_seed
from sb3_psgail.data.sources import spread_indices


def held_out_indices(n: int, val_split: float) -> list[int]:
    """Indices of the scenes held out: evenly spread, ``floor((i + 1) f) > floor(i f)`` (every 4th for 0.25).

    :param n: scenes
    :param val_split: share held out, in [0, 0.5]
    :return: ascending indices; at least one when ``n >= 2`` and ``val_split > 0`` (the last scene), none otherwise
    """
    return spread_indices(n, val_split)


def scene_names(scenes: Sequence[Any]) -> list[str]:
    """The scenes' ids, as ``config.json`` records them."""
    return [str(s.scene_id) for s in scenes]


def file_names(scenes: Sequence[Any]) -> list[str]:
    """The files the scenes came from, once each, in order (the scene id for a scene without a file)."""
    seen: dict[str, None] = {}
    for s in scenes:
        seen.setdefault(str(s.source) if getattr(s, "source", "") else str(s.scene_id), None)
    return list(seen)


def _ordinal(k: int) -> str:
    return f"{k}{ {1: 'st', 2: 'nd', 3: 'rd'}.get(k if k < 20 else k % 10, 'th') }"


@dataclass
class Validation:
    """The validation scenes of a run and where they came from.

    :param scenes: the scenes
    :param data: the data argument that loads them (``--data`` for a split, ``--val-data``, ``synthetic:SEED``)
    :param how: ``"split"`` (held out of ``data`` by ``val_split``), ``"val_data"`` or ``"synthetic"`` (a fresh
        synthetic recording of another seed)
    :param val_split: the share held out when ``how == "split"``
    """

    scenes: list[Any]
    data: str
    how: str
    val_split: float = 0.0
    n_of: int = field(default=0)
    """scenes of ``data`` before the split"""

    def words(self) -> str:
        """Where the validation scenes came from, in words."""
        n = len(self.scenes)
        if self.how == "split":
            k = round(1 / self.val_split)
            rule = f"every {_ordinal(k)}, " if abs(1 / self.val_split - k) < 1e-9 else ""
            return (
                f"{n} validation scene(s) of {self.n_of} in {describe_data(self.data)}, held out from training "
                f"({rule}--val-split {self.val_split:g})"
            )
        if self.how == "split_last":
            return (
                f"{n} validation scene(s) of {self.n_of} in {describe_data(self.data)}, the latest by start time, held "
                f"out from training (--val-split {self.val_split:g})"
            )
        if self.how in ("select", "select_last"):
            rule = "the latest by start time" if self.how == "select_last" else "evenly spread"
            return (
                f"{n} selection scene(s) of the {self.n_of} training scenes in {describe_data(self.data)} ({rule}, "
                f"--select-split {self.val_split:g}), held out of training and of the verdict"
            )
        if self.how == "synthetic":
            return f"a fresh recording of {describe_data(self.data)}, never trained on"
        return f"{n} scene(s) of --val-data {describe_data(self.data)}"

    def record(self, train_scenes: Sequence[Any]) -> dict[str, Any]:
        """What ``config.json`` keeps of the split (under ``"validation"``)."""
        return {
            "how": self.how,
            "data": self.data,
            "val_split": self.val_split,
            "n_of": self.n_of,
            "scenes": scene_names(self.scenes),
            "files": file_names(self.scenes),
            "train_scenes": scene_names(train_scenes),
            "train_files": file_names(train_scenes),
        }


def split_for_training(
    scenes: list[Any], data: str | None, val_split: float, val_scenes: list[Any] | None, val_data: str | None
) -> tuple[list[Any], Validation | None]:
    """The training scenes and the validation set of ``train``; the same whether or not a verdict is printed.

    :param scenes: the scenes of ``--data``
    :param data: ``--data`` (None: the synthetic traffic)
    :param val_split: ``--val-split``
    :param val_scenes: the scenes of ``--val-data``, when given
    :param val_data: ``--val-data``
    :return: ``(training scenes, validation or None when nothing can be held out)``
    :raises ConfigError: ``--val-data`` shares scenes with ``--data``
    """
    if val_scenes is not None:
        assert val_data is not None
        shared = sorted(set(scene_names(scenes)) & set(scene_names(val_scenes)))
        if shared:
            raise ConfigError(
                f"--val-data {val_data} shares {len(shared)} scene(s) with --data ({', '.join(shared[:3])}"
                f"{', ...' if len(shared) > 3 else ''}): the verdict would be on training scenes"
            )
        return list(scenes), Validation(list(val_scenes), val_data, "val_data", n_of=len(val_scenes))
    seed = synthetic_seed(data)
    if seed is not None and len(scenes) == 1 and val_split > 0:
        from sb3_psgail.cli.data_commands import load_data

        spec = f"synthetic:{seed + 1}"
        return list(scenes), Validation(load_data(spec), spec, "synthetic", n_of=1)
    held = set(held_out_indices(len(scenes), val_split))
    if not held:
        return list(scenes), None
    train = [s for i, s in enumerate(scenes) if i not in held]
    val = [s for i, s in enumerate(scenes) if i in held]
    return train, Validation(val, data if data is not None else "synthetic", "split", val_split, n_of=len(scenes))


def validation_from_record(record: dict[str, Any], load: Any) -> Validation:
    """The validation scenes a ``config.json`` names, reloaded, and checked to be the same scenes.

    :param record: its ``"validation"`` entry
    :param load: ``load(data) -> scenes`` (the command's loader options)
    :raises ConfigError: the data no longer gives the recorded scenes
    """
    how, data = record["how"], record["data"]
    scenes = load(data)
    n_of = len(scenes)
    if how == "split":
        held = set(held_out_indices(len(scenes), float(record["val_split"])))
        scenes = [s for i, s in enumerate(scenes) if i in held]
    names = scene_names(scenes)
    if names != list(record["scenes"]):
        raise ConfigError(
            f"the model's validation scenes ({', '.join(record['scenes'][:3])}, ...) are not what {data} gives now "
            f"({', '.join(names[:3])}, ...): give --data to evaluate on something else"
        )
    return Validation(scenes, data, how, float(record.get("val_split", 0.0)), n_of=n_of)


def check_no_overlap(scenes: Sequence[Any], run_config: dict[str, Any] | None, what: str) -> None:
    """Refuse to evaluate on scenes the model was trained on.

    :param scenes: the scenes to evaluate on
    :param run_config: the model's ``config.json`` (None: unknown, nothing to check)
    :param what: the data argument, for the message
    :raises ConfigError: some scene is among the recorded training scenes
    """
    if not run_config or "validation" not in run_config:
        return
    trained = set(run_config["validation"].get("train_scenes", []))
    shared = [n for n in scene_names(scenes) if n in trained]
    if shared:
        raise ConfigError(
            f"{what}: {len(shared)} of its {len(scenes)} scene(s) trained this model ({', '.join(shared[:3])}"
            f"{', ...' if len(shared) > 3 else ''}); evaluate on its validation scenes (no --data), pass --val-split "
            "as in training, or --allow-overlap to do it anyway"
        )


def read_run_config(model_path: str) -> dict[str, Any] | None:
    """The ``config.json`` that ``train`` wrote beside a model zip, if there is one."""
    import json

    p = Path(model_path)
    cfg = p.parent / "config.json"
    if not p.is_file() or not cfg.is_file():
        return None
    try:
        data = json.loads(cfg.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def protocol_words(
    label: str, where: str, n_rollouts: int, horizon: int, dt: float, n_controlled: Any, n_vehicles: int, seed: int
) -> str:
    """The first line of a verdict: what, on which data, how many rollouts of how long, how many vehicles.

    :param label: the method's name
    :param where: the data in words (:meth:`Validation.words` or the ``--data`` described)
    :param n_rollouts: rollouts per method
    :param horizon: steps per rollout
    :param dt: seconds per step
    :param n_controlled: controlled vehicles per rollout, or ``"all"``
    :param n_vehicles: vehicles controlled over all rollouts
    :param seed: seed of the sampled instances
    """
    control = "every vehicle controlled" if n_controlled == "all" else f"{n_controlled} controlled per rollout"
    return (
        f"{label} against constant velocity and IDM + MOBIL on {where}: {n_rollouts} rollouts of "
        f"{horizon * dt:g} s ({horizon} steps), {control} ({n_vehicles} vehicles in all), seed {seed}"
    )
