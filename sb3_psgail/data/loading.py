"""One entry point for every recording format: :func:`load_scenes` takes a file or a folder.

Formats are recognised by content, not by extension (:func:`detect_format`), by the detectors of a registry of
loaders (format name → detector, loader, extra files), tried in registration order:

* ``"commonroad"``: XML whose root element is ``commonRoad`` (loaded by
  :func:`sb3_psgail.data.commonroad.load_commonroad`);
* ``"ngsim"``: a raw NGSIM file, the 18-column txt or the portal's 25-column CSV
  (:func:`sb3_psgail.data.ngsim.load_ngsim`).

:func:`register_loader` adds a format (the two above are registered through it); :func:`registered_formats` lists
them and :func:`unregister_loader` removes one.

A folder is read one level deep, every entry in sorted name order. An entry that is not a recognised file (another
format, a subfolder, a hidden file) is an error listing all such entries, unless ``ignore_unknown=True``, which
skips them with a warning that counts and names them. Options are passed on to the loader of each file; an option
that a file's loader does not take raises :class:`TypeError` naming it, before anything is loaded.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_psgail.data.cache import DEFAULT_CACHE, CacheDir, cached_load
from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.datatypes.scene import Scene

logger = logging.getLogger(__name__)

#: A format's name in the registry (``"commonroad"``, ``"ngsim"``, or one added by :func:`register_loader`).
Format = str
#: Bytes read to recognise a file.
SNIFF_BYTES = 4096
#: ``detect(path, head)``: whether a file is of the format; ``head`` is its first :data:`SNIFF_BYTES` bytes with a
#: UTF-8 byte-order mark and leading whitespace removed.
Detector = Callable[[Path, bytes], bool]
#: ``load(path, **options)``: the scene(s) of a file; its keyword parameters are the options it takes.
Loader = Callable[..., "Scene | list[Scene]"]
#: ``extra_files(options)``: files besides the source that a load with these (bound, defaulted) options reads; the
#: cache checks them too.
ExtraFiles = Callable[[dict[str, Any]], Iterable[Path]]


@dataclass(frozen=True)
class LoaderSpec:
    """One registered format.

    :param name: the format's name (the cache keys entries by it)
    :param detect: the :data:`Detector`
    :param load: the :data:`Loader`, or ``"module:attribute"`` to import it on first use (the attribute is looked up
        on every load, so a module can be imported late and its loader replaced)
    :param extra_files: the :data:`ExtraFiles`, or None when the loader reads only the source
    :param description: what the format is, for error messages (e.g. ``"CommonRoad XML"``)
    """

    name: str
    detect: Detector
    load: Loader | str
    extra_files: ExtraFiles | None = None
    description: str = ""

    def loader(self) -> Loader:
        """The loader function, imported now if it was given as ``"module:attribute"``."""
        if not isinstance(self.load, str):
            return self.load
        module, _, attr = self.load.partition(":")
        return getattr(importlib.import_module(module), attr)  # type: ignore[no-any-return]


_REGISTRY: dict[str, LoaderSpec] = {}


def register_loader(
    name: str,
    detect: Detector,
    load: Loader | str,
    *,
    extra_files: ExtraFiles | None = None,
    description: str | None = None,
    replace: bool = False,
) -> LoaderSpec:
    """Add a recording format to :func:`detect_format` and :func:`load_scenes` (the extension point for new formats).

    Detectors are tried in registration order, the built-in ones first; the first that accepts a file decides.

    :param name: the format's name, a non-empty string (``detect_format`` returns it)
    :param detect: ``detect(path, head) -> bool`` (see :data:`Detector`); it must not raise for files of other formats
    :param load: ``load(path, **options) -> Scene | list[Scene]``, or ``"module:attribute"`` naming it; the options
        :func:`load_scenes` accepts for the format are the loader's keyword parameters
    :param extra_files: ``extra_files(options) -> paths`` of the other files a load reads (None: only the source)
    :param description: the format in error messages (default: the name)
    :param replace: replace a format of the same name (it keeps its place in the detection order)
    :return: the registered entry
    :raises ValueError: for an empty or already registered ``name`` (without ``replace``) or a malformed ``load`` string
    :raises TypeError: for a ``detect``, ``load`` or ``extra_files`` that is not callable
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"register_loader: name must be a non-empty string, got {name!r}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"register_loader: format {name!r} is already registered (pass replace=True to replace it)")
    if not callable(detect):
        raise TypeError(f"register_loader: detect must be callable, got {type(detect).__name__}")
    if isinstance(load, str):
        module, sep, attr = load.partition(":")
        if not (module and sep and attr):
            raise ValueError(f"register_loader: load must be a callable or 'module:attribute', got {load!r}")
    elif not callable(load):
        raise TypeError(f"register_loader: load must be callable or 'module:attribute', got {type(load).__name__}")
    if extra_files is not None and not callable(extra_files):
        raise TypeError(f"register_loader: extra_files must be callable or None, got {type(extra_files).__name__}")
    spec = LoaderSpec(name, detect, load, extra_files, description or name)
    _REGISTRY[name] = spec
    return spec


def unregister_loader(name: str) -> LoaderSpec:
    """Remove a format from the registry.

    :param name: a registered format
    :return: its entry (to register it again)
    :raises KeyError: if ``name`` is not registered
    """
    try:
        return _REGISTRY.pop(name)
    except KeyError:
        raise KeyError(f"unregister_loader: no format {name!r}; registered: {', '.join(_REGISTRY)}") from None


def registered_formats() -> tuple[str, ...]:
    """The registered format names, in detection order."""
    return tuple(_REGISTRY)


def loader_spec(name: str) -> LoaderSpec:
    """The registry entry of a format.

    :raises KeyError: if ``name`` is not registered
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"no loader for format {name!r}; registered: {', '.join(_REGISTRY)}") from None


def _expected() -> str:
    """The registered formats, for error messages."""
    return " or ".join(spec.description for spec in _REGISTRY.values())


def detect_format(path: str | os.PathLike) -> Format | None:
    """Recognise a recording file by its content, with the registered detectors.

    :param path: any path
    :return: the name of the first format whose detector accepts the file (``"commonroad"``, ``"ngsim"``, ...), or
        None (not a regular file, unreadable, empty, or no format's)
    """
    p = Path(path)
    if not p.is_file():
        return None
    try:
        with open(p, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        return None
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    for spec in list(_REGISTRY.values()):  # in registration order
        if spec.detect(p, text):
            return spec.name
    return None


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


# ----------------------------------------------------------------------------------------------------------------
# the built-in formats, registered like any other
def _xml_root(path: Path) -> str | None:
    """Local name of the root element, or None if the file is not well-formed XML at its start."""
    try:
        for _, el in ET.iterparse(path, events=("start",)):
            return el.tag.rsplit("}", 1)[-1]
    except (ET.ParseError, OSError, UnicodeDecodeError):
        return None
    return None


def _is_commonroad(path: Path, head: bytes) -> bool:
    return head.startswith(b"<") and _xml_root(path) == "commonRoad"


def _is_ngsim(path: Path, head: bytes) -> bool:
    from sb3_psgail.data.ngsim import sniff_ngsim_layout

    return not head.startswith(b"<") and sniff_ngsim_layout(path) is not None


def _ngsim_extra_files(options: dict[str, Any]) -> list[Path]:
    """NGSIM's geometry file and its boundaries sibling, when ``geometry`` names a file."""
    geometry = options.get("geometry")
    if geometry is None or not isinstance(geometry, (str, os.PathLike)):
        return []
    from sb3_psgail.data.ngsim import geometry_files

    return [p for p in geometry_files(geometry) if p is not None]


register_loader("commonroad", _is_commonroad, "sb3_psgail.data.commonroad:load_commonroad", description="CommonRoad XML")
register_loader(
    "ngsim", _is_ngsim, "sb3_psgail.data.ngsim:load_ngsim", extra_files=_ngsim_extra_files, description="NGSIM txt/csv"
)


def load_scenes(
    path: str | os.PathLike,
    *,
    cache_dir: CacheDir = DEFAULT_CACHE,
    ignore_unknown: bool = False,
    **options: Any,
) -> list[Scene]:
    """Load every scene of a recording file, or of every recording file in a folder.

    :param path: a recording file of a registered format (CommonRoad XML, NGSIM txt/csv, ...), or a folder of them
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
        raise DataError(f"not a recognised recording (expected {_expected()})", str(root))
    if unknown and not ignore_unknown:
        names = ", ".join(e.name + ("/" if e.is_dir() else "") for e in unknown[:10])
        more = f" and {len(unknown) - 10} more" if len(unknown) > 10 else ""
        raise DataError(
            f"{len(unknown)} entr{'y is' if len(unknown) == 1 else 'ies are'} not a recognised recording: {names}{more} "
            f"(expected {_expected()}; pass ignore_unknown=True to skip them)",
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
        spec = loader_spec(fmt)
        load = spec.loader()
        jobs.append((e, spec, load, _bind(fmt, load, e, options)))
    scenes: list[Scene] = []
    for e, spec, load, bound in jobs:  # once per file
        extra = list(spec.extra_files(bound)) if spec.extra_files is not None else []
        scenes += cached_load(e, spec.name, load, bound, cache_dir=cache_dir, extra_files=extra)
    logger.info("loaded %d scene(s) from %d file(s) under %s", len(scenes), len(jobs), root)
    return scenes
