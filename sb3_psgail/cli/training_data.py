"""``train --data`` with source options (``PATH:SHARE:controlled=follower``, :mod:`sb3_psgail.data.sources`): each
source loaded and split on its own, the controllable masks and scene weights of the training env, the experts kept
to the controllable vehicles, and a verdict per source with the protocol its rule calls for.

Plain paths (no option) keep the one-list behaviour of :func:`~sb3_psgail.cli.protocol.split_for_training`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_psgail.cli.config import ConfigError
from sb3_psgail.cli.data_commands import describe_data
from sb3_psgail.cli.protocol import Validation, file_names, scene_names
from sb3_psgail.data.sources import DataSource, check_paths, controllable_mask, held_out, scene_weights


@dataclass
class SourcePart:
    """The validation scenes of one source and how they are judged.

    :param source: the source
    :param validation: its held-out scenes
    :param protocol: ``"car_following"`` for a ``controlled=follower`` source, else ``"sampled"``
    """

    source: DataSource
    validation: Validation
    protocol: str


@dataclass
class SourcesValidation:
    """The validation of a run on several sources: one :class:`SourcePart` per source that holds scenes out."""

    parts: list[SourcePart]
    data: str
    val_split: float
    how: str = field(default="sources")

    @property
    def scenes(self) -> list[Any]:
        """Every validation scene, in source order."""
        return [s for p in self.parts for s in p.validation.scenes]

    def words(self) -> str:
        """Where the validation scenes came from, in words."""
        return "; ".join(
            f"{p.validation.words()}{' (car following)' if p.protocol == 'car_following' else ''}" for p in self.parts
        )

    def sampled(self) -> Validation | None:
        """The parts judged by sampled rollouts as one :class:`Validation` (for the compact lines), or None."""
        parts = [p for p in self.parts if p.protocol == "sampled"]
        if not parts:
            return None
        first = parts[0].validation
        return Validation([s for p in parts for s in p.validation.scenes], first.data, first.how, first.val_split, first.n_of)

    def record(self, train_scenes: Sequence[Any]) -> dict[str, Any]:
        """What ``config.json`` keeps (under ``"validation"``): every part, and all training scenes."""
        return {
            "how": self.how,
            "data": self.data,
            "val_split": self.val_split,
            "parts": [
                {**p.validation.record([]), "source": p.source.spec(), "protocol": p.protocol, "holdout": p.source.holdout}
                for p in self.parts
            ],
            "scenes": scene_names(self.scenes),
            "files": file_names(self.scenes),
            "train_scenes": scene_names(train_scenes),
            "train_files": file_names(train_scenes),
        }


@dataclass
class TrainingData:
    """What ``train`` trains on.

    :param scenes: the training scenes, in source order
    :param validation: the held-out scenes (a :class:`~sb3_psgail.cli.protocol.Validation` for plain paths, a
        :class:`SourcesValidation` for sources with options; None: nothing held out)
    :param controllable: per scene, the mask of the vehicles that may be controlled (None: all of every scene)
    :param env_kwargs: the ``DrivingVecEnv`` arguments of the sources and ``--min-horizon`` (``controllable``,
        ``scene_weights``, ``min_horizon``); empty for plain paths of fixed-length episodes
    :param words: the training scenes in words, per source
    :param selection: with ``--keep-best``, the scenes that choose the checkpoint kept, held out of training and of
        the verdict (same types as ``validation``); None otherwise
    """

    scenes: list[Any]
    validation: Any
    controllable: list[np.ndarray | None] | None
    env_kwargs: dict[str, Any]
    words: str
    selection: Any = None


def _source_words(per_source: Sequence[tuple[DataSource, int]]) -> str:
    parts = []
    for src, n in per_source:
        opts = [f"share {src.share:g}" if src.share is not None else "", "only followers controlled" if src.controlled ==
                "follower" else ""]  # fmt: skip
        extra = ", ".join(o for o in opts if o)
        parts.append(f"{n} of {describe_data(src.path)}" + (f" ({extra})" if extra else ""))
    return "; ".join(parts)


def training_scenes(args: Any, load: Any) -> TrainingData:
    """The training scenes and the validation of ``train``, held out before anything else sees the scenes.

    Plain paths: one list, split by :func:`~sb3_psgail.cli.protocol.split_for_training` (or ``--val-data``). Sources
    with options: :func:`load_sources`.

    :param args: the run's :class:`~sb3_psgail.cli.config.TrainArgs`
    :param load: ``load(data) -> scenes`` with the command's loader options
    """
    from sb3_psgail.cli.protocol import split_for_training

    sources = data_sources(args)
    base: dict[str, Any] = {"min_horizon": args.min_horizon} if args.min_horizon > 0 else {}
    select_split = args.select_split if args.keep_best > 0 else 0.0
    if sources is None:
        val_scenes = load(args.val_data) if args.val_data else None
        scenes, validation = split_for_training(load(args.data), args.data, args.val_split, val_scenes, args.val_data)
        scenes, selection = split_selection(scenes, args.data, select_split)
        return TrainingData(
            scenes, validation, None, base, f"{len(scenes)} training scene(s) of {describe_data(args.data)}", selection
        )
    if args.val_data:
        raise ConfigError(
            f"--val-data with the source options of --data {args.data}: each source holds out its own --val-split share "
            "(and is judged by its own protocol); drop --val-data"
        )
    return load_sources(sources, args.data, args.val_split, load, args.min_horizon, data_where(args), select_split)


def split_selection(scenes: list[Any], data: str | None, select_split: float) -> tuple[list[Any], Validation | None]:
    """The selection scenes of ``--keep-best`` on plain paths, held out of the training scenes that remain.

    :param scenes: the training scenes (the verdict's are already out)
    :param data: ``--data`` (None: the synthetic traffic, which selects on a fresh recording of a third seed)
    :param select_split: ``--select-split`` (0: no selection)
    :return: ``(training scenes, selection or None)``
    :raises ConfigError: fewer than two training scenes to split
    """
    from sb3_psgail.cli.data_commands import synthetic_seed
    from sb3_psgail.cli.protocol import held_out_indices

    if select_split <= 0:
        return scenes, None
    seed = synthetic_seed(data)
    if seed is not None and len(scenes) == 1:
        from sb3_psgail.cli.data_commands import load_data

        spec = f"synthetic:{seed + 2}"  # seed + 1 is the verdict's recording
        return scenes, Validation(load_data(spec), spec, "synthetic", n_of=1)
    held = set(held_out_indices(len(scenes), select_split))
    if len(scenes) < 2 or not held:
        raise ConfigError(
            f"--keep-best: {len(scenes)} training scene(s) of {describe_data(data)} cannot spare selection scenes; "
            "give more recordings, or drop --keep-best"
        )
    train = [s for i, s in enumerate(scenes) if i not in held]
    select = [s for i, s in enumerate(scenes) if i in held]
    return train, Validation(select, data if data is not None else "synthetic", "select", select_split, n_of=len(scenes))


def load_sources(
    sources: Sequence[DataSource],
    data: str,
    val_split: float,
    load: Any,
    min_horizon: int = 0,
    where: str = "--data",
    select_split: float = 0.0,
) -> TrainingData:
    """Load every source, hold out its ``val_split`` share by its rule, and build the masks and weights.

    :param sources: the sources
    :param data: the data argument as written (recorded)
    :param val_split: share of each source held out
    :param load: ``load(path) -> scenes`` with the command's loader options
    :param min_horizon: ``--min-horizon`` (0: fixed-length episodes)
    :param where: how the user gave the sources, for error messages
    :param select_split: share of each source's remaining training scenes held out, by the same rule, to select the
        checkpoint kept (``--keep-best``; 0: none)
    :raises FileNotFoundError: a path does not exist (named with the argument)
    :raises ConfigError: a source gives no scene, or its rule does not fit its scenes
    """
    check_paths(sources, where)
    train: list[Any] = []
    masks: list[np.ndarray | None] = []
    parts: list[SourcePart] = []
    select_parts: list[SourcePart] = []
    per_source: list[tuple[DataSource, int]] = []
    sizes = []
    for src in sources:
        scenes = list(load(src.path))
        if not scenes:
            raise ConfigError(f"{where}: {src.path} holds no recording")
        share = val_split if src.val_split is None else src.val_split
        held = set(held_out(scenes, share, src.holdout))
        kept = [s for i, s in enumerate(scenes) if i not in held]
        val = [s for i, s in enumerate(scenes) if i in held]
        if not kept:
            raise ConfigError(f"{where}: every scene of {src.path} is held out; lower its val_split")
        if select_split > 0:
            chosen = set(held_out(kept, select_split, src.holdout))
            if not chosen or len(chosen) == len(kept):
                raise ConfigError(
                    f"--keep-best: {len(kept)} training scene(s) of {src.path} cannot spare selection scenes; give more "
                    "recordings, or drop --keep-best"
                )
            select = [s for i, s in enumerate(kept) if i in chosen]
            kept = [s for i, s in enumerate(kept) if i not in chosen]
            how = "select" if src.holdout == "spread" else "select_last"
            protocol = "car_following" if src.controlled == "follower" else "sampled"
            part = Validation(select, src.path, how, select_split, n_of=len(chosen) + len(kept))
            select_parts.append(SourcePart(src, part, protocol))
        try:
            masks += [controllable_mask(s, src.controlled) for s in kept]
            for s in val:  # the rule must hold for the validation scenes too (their protocol uses it)
                controllable_mask(s, src.controlled)
        except ValueError as exc:
            raise ConfigError(f"{where} {src.spec()!r}: {exc}") from exc
        train += kept
        sizes.append(len(kept))
        per_source.append((src, len(kept)))
        if val:
            protocol = "car_following" if src.controlled == "follower" else "sampled"
            v = Validation(val, src.path, "split" if src.holdout == "spread" else "split_last", share, n_of=len(scenes))
            parts.append(SourcePart(src, v, protocol))
    shares = [s.share for s in sources]
    kwargs: dict[str, Any] = {"min_horizon": min_horizon} if min_horizon > 0 else {}
    if all(s is not None for s in shares):
        kwargs["scene_weights"] = scene_weights(sizes, [float(s) for s in shares if s is not None])
    controllable = masks if any(m is not None for m in masks) else None
    if controllable is not None:
        kwargs["controllable"] = controllable
    validation = SourcesValidation(parts, data, val_split) if parts else None
    selection = SourcesValidation(select_parts, data, select_split) if select_parts else None
    return TrainingData(train, validation, controllable, kwargs, _source_words(per_source), selection)


def data_sources(args: Any) -> list[Any] | None:
    """The sources of ``--data`` when any has an option (share, controlled, holdout), else None (plain paths)."""
    if args.data is None:
        return None
    from sb3_psgail.data.sources import is_plain, parse_sources

    try:
        sources = parse_sources(args.data, data_where(args))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return None if is_plain(sources) else sources


def data_where(args: Any) -> str:
    """How the user gave ``--data``: the flag, or the recipe whose default it is."""
    if args.recipe:
        from sb3_psgail.recipes import get_recipe

        if get_recipe(args.recipe).train.get("data") is not None and _recipe_data(args.recipe) == args.data:
            return f"'data' of recipe {args.recipe} (give --data to train on other paths)"
    return "--data"


def _recipe_data(name: str) -> str | None:
    from sb3_psgail.cli.config import recipe_values
    from sb3_psgail.data.sources import format_sources, parse_sources

    value = recipe_values(name).get("data")
    if value is None:
        return None
    return value if isinstance(value, str) else format_sources(parse_sources(value))


def init_from(model: Any, source: str, device: str = "auto") -> None:
    """``train --init-from``: the weights of a saved model or a pretrained driver, copied into a new model
    (:func:`~sb3_psgail.adversarial.checkpoint.copy_weights`).

    :param model: a new GAIL / PSGAIL / RAIL model
    :param source: a model zip or a pretrained driver's name (:data:`sb3_psgail.pretrained.PRETRAINED`)
    :param device: torch device to load on
    :raises ConfigError: no such model, or one whose networks do not fit
    """
    from sb3_psgail.adversarial.checkpoint import copy_weights, load_model
    from sb3_psgail.pretrained import PRETRAINED, load_pretrained_path

    path = load_pretrained_path(source) if source in PRETRAINED else Path(source)
    if not path.is_file():
        raise ConfigError(
            f"--init-from {source}: no such model file, and not a pretrained driver ({', '.join(sorted(PRETRAINED))})"
        )
    try:
        copy_weights(load_model(path, device=device), model)
    except ValueError as exc:
        raise ConfigError(f"--init-from {source}: {exc}") from exc


def car_following_followers(scenes: Sequence[Any]) -> list[int]:
    """The follower ids of pair recordings by the ``controlled=follower`` rule (the file name's first id)."""
    from sb3_psgail.data.sources import pair_follower_id

    return [pair_follower_id(s) for s in scenes]


__all__ = [
    "SourcePart",
    "SourcesValidation",
    "TrainingData",
    "car_following_followers",
    "data_sources",
    "data_where",
    "init_from",
    "load_sources",
    "split_selection",
    "training_scenes",
]
