"""``train --data`` with source options (``PATH:SHARE:controlled=follower``, :mod:`sb3_psgail.data.sources`): each
source loaded and split on its own, the controllable masks and scene weights of the training env, the experts kept
to the controllable vehicles, and a verdict per source with the protocol its rule calls for.

Plain paths (no option) keep the one-list behaviour of :func:`~sb3_psgail.cli.protocol.split_for_training`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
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
    """What ``train`` trains on when its sources have options.

    :param scenes: the training scenes, in source order
    :param controllable: per scene, the mask of the vehicles that may be controlled (None: all of every scene)
    :param weights: per-scene sampling weights (None: uniform)
    :param validation: the held-out scenes per source (None: nothing held out)
    :param per_source: training scenes per source, for the first lines
    """

    scenes: list[Any]
    controllable: list[np.ndarray | None] | None
    weights: list[float] | None
    validation: SourcesValidation | None
    per_source: list[tuple[DataSource, int]]

    def env_kwargs(self, min_horizon: int) -> dict[str, Any]:
        """The ``DrivingVecEnv`` arguments of the sources (and ``min_horizon``, 0 for none)."""
        out: dict[str, Any] = {}
        if self.controllable is not None:
            out["controllable"] = self.controllable
        if self.weights is not None:
            out["scene_weights"] = self.weights
        if min_horizon > 0:
            out["min_horizon"] = min_horizon
        return out

    def words(self) -> str:
        """The training scenes per source, in words."""
        parts = []
        for src, n in self.per_source:
            opts = [f"share {src.share:g}" if src.share is not None else "", "only followers controlled" if src.controlled ==
                    "follower" else ""]  # fmt: skip
            extra = ", ".join(o for o in opts if o)
            parts.append(f"{n} of {describe_data(src.path)}" + (f" ({extra})" if extra else ""))
        return "; ".join(parts)


def load_sources(
    sources: Sequence[DataSource], data: str, val_split: float, load: Any, where: str = "--data"
) -> TrainingData:
    """Load every source, hold out its ``val_split`` share by its rule, and build the masks and weights.

    :param sources: the sources
    :param data: the data argument as written (recorded)
    :param val_split: share of each source held out
    :param load: ``load(path) -> scenes`` with the command's loader options
    :param where: how the user gave the sources, for error messages
    :raises FileNotFoundError: a path does not exist (named with the argument)
    :raises ConfigError: a source gives no scene, or its rule does not fit its scenes
    """
    check_paths(sources, where)
    train: list[Any] = []
    masks: list[np.ndarray | None] = []
    parts: list[SourcePart] = []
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
    weights = scene_weights(sizes, [float(s) for s in shares if s is not None]) if all(s is not None for s in shares) else None
    controllable = masks if any(m is not None for m in masks) else None
    validation = SourcesValidation(parts, data, val_split) if parts else None
    return TrainingData(train, controllable, weights, validation, per_source)


def car_following_followers(scenes: Sequence[Any]) -> list[int]:
    """The follower ids of pair recordings by the ``controlled=follower`` rule (the file name's first id)."""
    from sb3_psgail.data.sources import pair_follower_id

    return [pair_follower_id(s) for s in scenes]


__all__ = ["SourcePart", "SourcesValidation", "TrainingData", "car_following_followers", "load_sources"]
