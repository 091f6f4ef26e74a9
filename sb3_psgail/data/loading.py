"""One entry point for every recording format: :func:`load_scenes` takes a file or a folder.

Formats are recognised by content, not by extension (:func:`detect_format`):

* ``"commonroad"``: XML whose root element is ``commonRoad`` (loaded by
  :func:`sb3_psgail.data.commonroad.load_commonroad`);
* ``"ngsim"``: a raw NGSIM file, the 18-column txt or the portal's 25-column CSV
  (:func:`sb3_psgail.data.ngsim.load_ngsim`).

A folder is read one level deep, every entry in sorted name order. An entry that is not a recognised file (another
format, a subfolder, a hidden file) is an error listing all such entries, unless ``ignore_unknown=True``, which
skips them with a warning that counts and names them. Options are passed on to the loader of each file; an option
that a file's loader does not take raises :class:`TypeError` naming it, before anything is loaded.
"""

from __future__ import annotations

import inspect
import logging
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from sb3_psgail.data.cache import DEFAULT_CACHE, CacheDir, cached_load
from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.datatypes.scene import Scene

logger = logging.getLogger(__name__)

Format = Literal["commonroad", "ngsim"]
#: Bytes read to recognise a file.
SNIFF_BYTES = 4096


def _xml_root(path: Path) -> str | None:
    """Local name of the root element, or None if the file is not well-formed XML at its start."""
    try:
        for _, el in ET.iterparse(path, events=("start",)):
            return el.tag.rsplit("}", 1)[-1]
    except (ET.ParseError, OSError, UnicodeDecodeError):
        return None
    return None


def detect_format(path: str | os.PathLike) -> Format | None:
    """Recognise a recording file by its content.

    :param path: any path
    :return: ``"commonroad"``, ``"ngsim"``, or None (not a regular file, empty, or another format)
    """
    from sb3_psgail.data.ngsim import sniff_ngsim_layout

    p = Path(path)
    if not p.is_file():
        return None
    try:
        with open(p, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        return None
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if text.startswith(b"<"):
        return "commonroad" if _xml_root(p) == "commonRoad" else None
    return "ngsim" if sniff_ngsim_layout(p) is not None else None


def _loader(fmt: Format) -> Callable[..., Scene | list[Scene]]:
    """The loader function of a format, looked up at call time (the CommonRoad module is imported lazily)."""
    if fmt == "ngsim":
        from sb3_psgail.data import ngsim

        return ngsim.load_ngsim
    from sb3_psgail.data import commonroad

    return commonroad.load_commonroad


def _bind(fmt: Format, load: Callable[..., Any], path: Path, options: dict[str, Any]) -> dict[str, Any]:
    """Check ``options`` against the loader's signature; return them with the loader's defaults filled in."""
    params = list(inspect.signature(load).parameters.values())
    accepted = [p.name for p in params[1:] if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise TypeError(
            f"option(s) {', '.join(map(repr, unknown))} do not apply to {fmt} file {path}; "
            f"the {fmt} loader takes: {', '.join(accepted) or 'no options'}"
        )
    bound = inspect.signature(load).bind(path, **options)
    bound.apply_defaults()
    return {k: v for k, v in bound.arguments.items() if k != params[0].name}


def _extra_files(fmt: Format, options: dict[str, Any]) -> list[Path]:
    """Files besides the source that a load depends on (NGSIM geometry and its boundaries sibling)."""
    geometry = options.get("geometry") if fmt == "ngsim" else None
    if geometry is None or not isinstance(geometry, (str, os.PathLike)):
        return []
    from sb3_psgail.data.ngsim import geometry_files

    return [p for p in geometry_files(geometry) if p is not None]


def load_scenes(
    path: str | os.PathLike,
    *,
    cache_dir: CacheDir = DEFAULT_CACHE,
    ignore_unknown: bool = False,
    **options: Any,
) -> list[Scene]:
    """Load every scene of a recording file, or of every recording file in a folder.

    :param path: a CommonRoad XML or NGSIM txt/csv file, or a folder of them
    :param cache_dir: folder of the preprocessed-scene cache (:mod:`sb3_psgail.data.cache`); the default is
        ``$SB3_PSGAIL_CACHE`` or ``~/.cache/sb3_psgail``; None loads without caching
    :param ignore_unknown: in a folder, skip (and count in a warning) entries that are not recognised recordings
    :param options: passed to the loader of each file (e.g. ``smoothing_time``; NGSIM: ``geometry``,
        ``max_frames_per_scene``, ...)
    :return: the scenes, file by file in sorted name order
    :raises DataError: for a missing path, an unrecognised file, or a folder with unrecognised entries
    :raises TypeError: for an option the loader of one of the files does not take
    """
    root = Path(path)
    if root.is_dir():
        entries = sorted(root.iterdir())
    elif root.is_file():
        entries = [root]
    else:
        raise DataError("no such file or folder", str(root))
    found = [(e, detect_format(e)) for e in entries]
    unknown = [e for e, fmt in found if fmt is None]
    if root.is_file() and unknown:
        raise DataError("not a recognised recording (expected CommonRoad XML or an NGSIM txt/csv file)", str(root))
    if unknown and not ignore_unknown:
        names = ", ".join(e.name + ("/" if e.is_dir() else "") for e in unknown[:10])
        more = f" and {len(unknown) - 10} more" if len(unknown) > 10 else ""
        raise DataError(
            f"{len(unknown)} entr{'y is' if len(unknown) == 1 else 'ies are'} not a recognised recording: {names}{more} "
            "(expected CommonRoad XML or NGSIM txt/csv; pass ignore_unknown=True to skip them)",
            str(root),
        )
    if unknown:
        warnings.warn(
            f"{root}: skipped {len(unknown)} unrecognised entr{'y' if len(unknown) == 1 else 'ies'}: "
            + ", ".join(e.name for e in unknown),
            stacklevel=2,
        )
    known: list[tuple[Path, Format]] = [(e, fmt) for e, fmt in found if fmt is not None]
    if not known:
        raise DataError("folder holds no recognised recording", str(root))
    # check every file's options before loading any, so a typo fails at once rather than after an hour of parsing
    jobs = []
    for e, fmt in known:
        load = _loader(fmt)
        jobs.append((e, fmt, load, _bind(fmt, load, e, options)))
    scenes: list[Scene] = []
    for e, fmt, load, bound in jobs:  # once per file
        scenes += cached_load(e, fmt, load, bound, cache_dir=cache_dir, extra_files=_extra_files(fmt, bound))
    logger.info("loaded %d scene(s) from %d file(s) under %s", len(scenes), len(jobs), root)
    return scenes
