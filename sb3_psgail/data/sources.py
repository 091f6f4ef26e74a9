"""Training data from several sources: each source a path with a share of the controlled vehicles and a rule for
which of its vehicles are controlled (and are experts).

A source is written ``PATH[:OPTION...]``; several are separated by commas. An option is ``share=S`` (or a bare
number), ``controlled=RULE`` (or a bare rule name), ``holdout=spread|last`` or ``val_split=F``::

    ../shared/data/ngsim_us101_commonroad:0.5
    ../shared/data/ngsim_i80_pairs:share=0.5:controlled=follower:holdout=last

- **share**: the share of the controlled vehicles that this source's scenes get in the training env (split evenly
  over its scenes; :func:`scene_weights`). Either every source has a share or none has (then every scene weighs the
  same); shares are normalised, so ``0.5`` and ``0.5`` mean half each.
- **controlled** (:data:`CONTROLLED_RULES`): ``all`` (default) lets every vehicle be controlled and be an expert;
  ``follower`` keeps only the follower of each leader-follower pair (:func:`follower_mask`): the leader's own leader
  is not in a pair recording, so its braking cannot be imitated from what it observes. A ``follower`` source is
  judged by car following (its follower driven, its leader replaying).
- **holdout**: how the validation share of this source is chosen: ``spread`` (default: evenly in load order, every
  4th for 0.25) or ``last`` (the latest scenes by start time: first frame, then file name, so validation comes
  after training in time).
- **val_split**: this source's share held out for validation (default: the command's ``--val-split``).

The synthetic traffic is the path ``synthetic`` (``synthetic:SEED`` for another seed). Paths may not contain ``,``
or ``:``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_psgail.datatypes.scene import Scene

#: rules of :attr:`DataSource.controlled`
CONTROLLED_RULES = ("all", "follower")
#: rules of :attr:`DataSource.holdout`
HOLDOUT_RULES = ("spread", "last")
#: how the synthetic traffic is named among the sources (``synthetic`` or ``synthetic:SEED``)
SYNTHETIC = "synthetic"
#: the options of a source, as they are written in a spec and in a recipe's mapping
SOURCE_KEYS = ("path", "share", "controlled", "holdout", "val_split")


@dataclass(frozen=True)
class DataSource:
    """One source of training recordings.

    :param path: a file or folder of recordings, or ``synthetic`` / ``synthetic:SEED``
    :param share: its share of the controlled vehicles (None: the scenes weigh the same as every other scene)
    :param controlled: which vehicles are controlled and are experts, one of :data:`CONTROLLED_RULES`
    :param holdout: how its validation scenes are chosen, one of :data:`HOLDOUT_RULES`
    :param val_split: its share held out for validation, in [0, 0.5] (None: the command's ``--val-split``)
    """

    path: str
    share: float | None = None
    controlled: str = "all"
    holdout: str = "spread"
    val_split: float | None = None

    def spec(self) -> str:
        """The source written back as ``PATH[:OPTION...]`` (default options left out)."""
        parts = [self.path]
        if self.share is not None:
            parts.append(f"share={self.share:g}")
        if self.controlled != "all":
            parts.append(f"controlled={self.controlled}")
        if self.holdout != "spread":
            parts.append(f"holdout={self.holdout}")
        if self.val_split is not None:
            parts.append(f"val_split={self.val_split:g}")
        return ":".join(parts)


def _check_share(text: Any, where: str) -> float:
    try:
        share = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: share must be a number > 0, got {text!r}") from None
    if not math.isfinite(share) or share <= 0:
        raise ValueError(f"{where}: share must be a finite number > 0, got {text!r}")
    return share


def _check_choice(key: str, value: Any, choices: Sequence[str], where: str) -> str:
    if value not in choices:
        raise ValueError(f"{where}: unknown {key} rule {value!r}; known: {', '.join(choices)}")
    return str(value)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_source(text: str, where: str = "--data") -> DataSource:
    """One source from ``PATH[:OPTION...]``.

    :param text: the source as written
    :param where: how the user gave it, for error messages (``--data``, ``'data' in recipe us101-i80-long``)
    :raises ValueError: an empty path, a share that is not a number > 0, an unknown rule or option
    """
    pieces = text.strip().split(":")
    path, options = pieces[0].strip(), [p.strip() for p in pieces[1:]]
    if not path:
        raise ValueError(f"{where} {text!r}: the path is empty")
    if path == SYNTHETIC and options and options[0].isdigit():  # synthetic:SEED
        path, options = f"{SYNTHETIC}:{options[0]}", options[1:]
    values: dict[str, Any] = {}
    for opt in options:
        key, sep, value = opt.partition("=")
        if not sep:  # a bare number is a share, a bare word a controlled rule
            key, value = ("share", opt) if _is_number(opt) else ("controlled", opt)
        key = key.strip()
        if key not in SOURCE_KEYS[1:]:
            raise ValueError(f"{where} {text!r}: unknown option {key!r}; known: {', '.join(SOURCE_KEYS[1:])}")
        if key in values:
            raise ValueError(f"{where} {text!r}: {key} given twice")
        values[key] = value.strip()
    return _source(path, values, f"{where} {text!r}")


def _source(path: str, values: Mapping[str, Any], where: str) -> DataSource:
    share = values.get("share")
    val_split = values.get("val_split")
    if val_split is not None:
        try:
            val_split = float(val_split)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: val_split must be a number in [0, 0.5], got {val_split!r}") from None
        if not 0 <= val_split <= 0.5:
            raise ValueError(f"{where}: val_split must be a number in [0, 0.5], got {val_split!r}")
    return DataSource(
        path=path,
        share=None if share is None else _check_share(share, where),
        controlled=_check_choice("controlled", values.get("controlled", "all"), CONTROLLED_RULES, where),
        holdout=_check_choice("holdout", values.get("holdout", "spread"), HOLDOUT_RULES, where),
        val_split=val_split,
    )


def parse_sources(value: str | Sequence[str | Mapping[str, Any]], where: str = "--data") -> list[DataSource]:
    """The sources of a data argument: a comma-separated string, or a list of specs or mappings (a recipe's form).

    :param value: ``"A:0.5,B:0.5:follower"``, or ``["A:0.5", {"path": "B", "share": 0.5, "controlled": "follower"}]``
    :param where: how the user gave it, for error messages
    :raises ValueError: a bad source (named), shares on some sources only, or no source at all
    """
    if isinstance(value, str):
        items: list[str | Mapping[str, Any]] = []
        for part in value.split(","):
            if not part.strip():
                raise ValueError(f"{where} {value!r}: an empty path between commas")
            items.append(part)
    elif isinstance(value, Sequence):
        items = list(value)
    else:
        raise ValueError(f"{where}: expected a path, a comma-separated list or a list of sources, got {value!r}")
    sources = []
    for item in items:
        if isinstance(item, str):
            sources.append(parse_source(item, where))
        elif isinstance(item, Mapping):
            unknown = sorted(set(map(str, item)) - set(SOURCE_KEYS))
            if unknown or "path" not in item or not isinstance(item["path"], str) or not item["path"].strip():
                raise ValueError(
                    f"{where}: a source must be a mapping with a 'path' and optionally {', '.join(SOURCE_KEYS[1:])}, "
                    f"got {dict(item)!r}"
                )
            path = str(item["path"]).strip()
            if "," in path or ":" in path.removeprefix(SYNTHETIC + ":"):
                raise ValueError(f"{where}: the path {path!r} may not contain ',' or ':'")
            sources.append(_source(path, item, f"{where} {path!r}"))
        else:
            raise ValueError(f"{where}: expected a source (a path or a mapping with 'path'), got {item!r}")
    if not sources:
        raise ValueError(f"{where}: no source given")
    with_share = [s.share is not None for s in sources]
    if any(with_share) and not all(with_share):
        missing = [s.path for s, w in zip(sources, with_share, strict=True) if not w]
        raise ValueError(f"{where}: give a share to every source or to none (no share: {', '.join(missing)})")
    return sources


def format_sources(sources: Sequence[DataSource]) -> str:
    """The sources as one comma-separated string, as ``--data`` takes it (what ``config.json`` records)."""
    return ",".join(s.spec() for s in sources)


def is_plain(sources: Sequence[DataSource]) -> bool:
    """Whether the sources use no option: plain paths, which train exactly as one list of scenes."""
    return all(s.share is None and s.controlled == "all" and s.holdout == "spread" and s.val_split is None for s in sources)


def check_paths(sources: Sequence[DataSource], where: str = "--data") -> None:
    """Refuse sources whose path does not exist, before anything is loaded.

    :raises FileNotFoundError: naming the argument and the path
    """
    for s in sources:
        if not s.path.startswith(SYNTHETIC) and not Path(s.path).exists():
            raise FileNotFoundError(f"{where}: {s.path} does not exist (from {s.spec()!r})")


# ----------------------------------------------------------------------------------------------------------------------
# the controlled rules
#: the file names of leader-follower pair recordings: ``trajectories-i80-pair-<follower>-<leader>``
PAIR_PREFIX = ("trajectories", "i80", "pair")


def pair_follower_id(scene: Scene) -> int:
    """The follower's vehicle id of a pair recording, from its file name ``trajectories-i80-pair-<follower>-<leader>``.

    :param scene: a scene loaded from such a file (its ``source``, else its ``scene_id``, carries the name)
    :raises ValueError: the name does not follow that pattern
    """
    stem = Path(str(scene.source or scene.scene_id)).stem
    parts = stem.split("-")
    if len(parts) != 5 or tuple(parts[:3]) != PAIR_PREFIX or not parts[3].isdigit() or not parts[4].isdigit():
        raise ValueError(
            f"{scene.source or scene.scene_id}: not named trajectories-i80-pair-<follower>-<leader>, so the follower "
            "is unknown (controlled=follower needs pair recordings named that way)"
        )
    return int(parts[3])


def follower_mask(scene: Scene) -> np.ndarray:
    """Boolean mask over the scene's vehicles, True for the follower of a pair recording only.

    :param scene: a pair recording (:func:`pair_follower_id`)
    :return: (num_vehicles,) bool, exactly one True
    :raises ValueError: the follower's id is not among the scene's vehicles exactly once
    """
    vid = pair_follower_id(scene)
    mask = np.asarray(scene.vehicle_ids) == vid
    if int(mask.sum()) != 1:
        raise ValueError(f"{scene.source or scene.scene_id}: follower {vid} not found once among {scene.vehicle_ids}")
    return mask


def controllable_mask(scene: Scene, rule: str) -> np.ndarray | None:
    """The vehicles of a scene that a rule lets be controlled (and be experts).

    :param scene: the recording
    :param rule: one of :data:`CONTROLLED_RULES`
    :return: (num_vehicles,) bool, or None for ``all`` (every vehicle)
    """
    if rule == "all":
        return None
    if rule == "follower":
        return follower_mask(scene)
    raise ValueError(f"unknown controlled rule {rule!r}; known: {', '.join(CONTROLLED_RULES)}")


def scene_weights(sizes: Sequence[int], shares: Sequence[float]) -> list[float]:
    """Per-scene sampling weights that give each source its share, split evenly over its scenes.

    :param sizes: scenes per source
    :param shares: share per source (> 0; normalised)
    :return: one weight per scene, in source order, summing to 1
    """
    if len(sizes) != len(shares):
        raise ValueError(f"{len(sizes)} sources but {len(shares)} shares")
    total = float(sum(shares))
    out: list[float] = []
    for n, share in zip(sizes, shares, strict=True):
        if n < 1:
            raise ValueError("every source needs at least one scene")
        out += [share / total / n] * n
    return out


def held_out(scenes: Sequence[Scene], share: float, holdout: str = "spread") -> list[int]:
    """Indices of the scenes held out for validation.

    ``spread``: evenly in the given order, ``floor((i + 1) f) > floor(i f)`` (every 4th for 0.25; the last scene when
    that picks none). ``last``: the ``round(n f)`` latest by start time (first frame, then file name).

    :param scenes: the scenes of one source, in load order
    :param share: share held out, in [0, 0.5]
    :param holdout: one of :data:`HOLDOUT_RULES`
    :return: ascending indices; none when ``len(scenes) < 2`` or ``share == 0``
    """
    n = len(scenes)
    if n < 2 or share <= 0:
        return []
    if holdout == "last":
        k = max(1, round(n * share))
        order = sorted(range(n), key=lambda i: (int(scenes[i].first_frame), Path(str(scenes[i].source)).name))
        return sorted(order[-k:])
    if holdout != "spread":
        raise ValueError(f"unknown holdout rule {holdout!r}; known: {', '.join(HOLDOUT_RULES)}")
    return spread_indices(n, share)


def spread_indices(n: int, share: float) -> list[int]:
    """Indices held out evenly: ``floor((i + 1) f) > floor(i f)`` (every 4th for 0.25).

    :param n: scenes
    :param share: share held out, in [0, 0.5]
    :return: ascending indices; at least one when ``n >= 2`` and ``share > 0`` (the last scene), none otherwise
    """
    if n < 2 or share <= 0:
        return []
    held = [i for i in range(n) if math.floor((i + 1) * share + 1e-9) > math.floor(i * share + 1e-9)]
    return held or [n - 1]


__all__ = [
    "CONTROLLED_RULES",
    "HOLDOUT_RULES",
    "DataSource",
    "check_paths",
    "controllable_mask",
    "follower_mask",
    "format_sources",
    "held_out",
    "is_plain",
    "pair_follower_id",
    "parse_source",
    "parse_sources",
    "scene_weights",
    "spread_indices",
]
