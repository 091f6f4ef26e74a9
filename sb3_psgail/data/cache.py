"""On-disk cache of preprocessed scenes, so that a 1.5 GB NGSIM file is parsed and smoothed once.

An entry is two files in the cache folder, named by the entry's key:

* ``<key>.npz`` (uncompressed) with every array: per scene ``s<i>/<field>`` for ``vehicle_ids, length, width, x, y,
  heading, speed, present``; per distinct roadway ``r<j>/l<k>/centerline`` and ``.../width``;
* ``<key>.json`` with everything else: format version, source path, per scene ``scene_id, dt, first_frame, source,
  meta`` and its roadway index, per roadway its name and each lane's ``left, right, lane_id``; the ``.npz`` holds its
  BLAKE2b hash (``meta_digest``), so an edited JSON is caught (the arrays themselves are CRC-checked by the zip).

Both are written to a temporary file in the same folder and moved into place with :func:`os.replace` (atomic), the
JSON last: an entry without its JSON is incomplete and ignored. A damaged entry is reported with a warning and
rebuilt.

The key is a BLAKE2b hash of: :data:`CACHE_FORMAT_VERSION` and the package version, the loader's name, the source
file's absolute path and content hash (BLAKE2b over 1 MiB chunks, about 1 s/GB), the loader options with defaults
filled in, and the content hash of any other file the options name (geometry files). Editing the file, changing an
option or upgrading the package therefore misses; bump :data:`CACHE_FORMAT_VERSION` when a loader's output changes
without a version change.

Scene ``meta`` must be JSON data; it is stored and returned in its JSON form (lists, not tuples), also on the
first, uncached load, so that a cached load equals a fresh one exactly.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import logging
import os
import tempfile
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sb3_psgail._version import __version__
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.datatypes.roadway import Lane, Roadway

logger = logging.getLogger(__name__)

#: Bump when the stored layout or a loader's output changes.
CACHE_FORMAT_VERSION = 2
#: Array of the ``.npz`` that holds the BLAKE2b hash of the ``.json`` (format 2).
_META_DIGEST = "meta_digest"
#: Environment variable naming the cache folder.
CACHE_ENV_VAR = "SB3_PSGAIL_CACHE"
#: Read size for hashing. Units: bytes
HASH_CHUNK = 1 << 20
_ARRAY_FIELDS = ("vehicle_ids", "length", "width", "x", "y", "heading", "speed", "present")


class _Default(enum.Enum):
    TOKEN = "default"


#: Pass as ``cache_dir`` for the default folder: ``$SB3_PSGAIL_CACHE``, else ``~/.cache/sb3_psgail``.
DEFAULT_CACHE = _Default.TOKEN
CacheDir = str | os.PathLike | None | _Default


def default_cache_dir() -> Path:
    """``$SB3_PSGAIL_CACHE`` when set and not empty, else ``~/.cache/sb3_psgail``."""
    env = os.environ.get(CACHE_ENV_VAR, "")
    return Path(env).expanduser() if env else Path("~/.cache/sb3_psgail").expanduser()


def resolve_cache_dir(cache_dir: CacheDir) -> Path | None:
    """The folder to use: None disables caching, :data:`DEFAULT_CACHE` gives :func:`default_cache_dir`."""
    if cache_dir is None:
        return None
    if cache_dir is DEFAULT_CACHE:
        return default_cache_dir()
    return Path(cache_dir).expanduser()  # type: ignore[arg-type]


def file_digest(path: str | os.PathLike, chunk_size: int = HASH_CHUNK) -> str:
    """BLAKE2b hex digest of a file's content, read in chunks (constant memory).

    :param path: the file
    :param chunk_size: bytes per read
    :return: 40 hex characters
    """
    h = hashlib.blake2b(digest_size=20)
    with open(path, "rb") as f:
        while chunk := f.read(chunk_size):
            h.update(chunk)
    return h.hexdigest()


def roadway_digest(roadway: Roadway) -> str:
    """BLAKE2b hex digest of a roadway's lanes (geometry, widths, neighbours, ids) and name."""
    h = hashlib.blake2b(digest_size=20)
    h.update(roadway.name.encode())
    for lane in roadway.lanes:
        h.update(np.ascontiguousarray(lane.centerline, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(lane.width, dtype=np.float64).tobytes())
        h.update(f"|{lane.left}|{lane.right}|{lane.lane_id}|".encode())
    return h.hexdigest()


def _canonical(value: Any, name: str) -> Any:
    """A JSON-ready, order-independent form of an option value for the key."""
    if isinstance(value, Roadway):
        return {"roadway": roadway_digest(value)}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_canonical(v, name) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _canonical(v, name) for k, v in sorted(value.items())}
    raise TypeError(f"option {name!r} of type {type(value).__name__} cannot be part of a cache key")


def cache_key(
    path: str | os.PathLike, loader: str, options: Mapping[str, Any], extra_files: Iterable[str | os.PathLike] = ()
) -> str:
    """The key of a loaded file: see the module docstring for what goes into it.

    :param path: the source file
    :param loader: loader name (``"ngsim"``, ``"commonroad"``)
    :param options: the loader's options, defaults included
    :param extra_files: other files the result depends on (hashed by content)
    :return: 32 hex characters
    """
    payload = {
        "format_version": CACHE_FORMAT_VERSION,
        "package_version": __version__,
        "loader": loader,
        "path": str(Path(path).resolve()),
        "content": file_digest(path),
        "options": {k: _canonical(v, k) for k, v in sorted(options.items())},
        "extra": [[str(Path(p).resolve()), file_digest(p)] for p in extra_files],
    }
    return hashlib.blake2b(json.dumps(payload, sort_keys=True).encode(), digest_size=16).hexdigest()


def _atomic_write(target: Path, write: Callable[[Any], None]) -> None:
    """Write through a temporary file in the target's folder, then move it into place."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _digest(text: bytes) -> np.ndarray:
    """(20,) uint8 BLAKE2b hash of the JSON half of an entry."""
    return np.frombuffer(hashlib.blake2b(text, digest_size=20).digest(), dtype=np.uint8)


def canonical_meta(scene: Scene) -> Scene:
    """The scene with its meta in JSON form (what the cache stores and returns).

    :raises TypeError: if meta holds something JSON cannot store
    """
    return dataclasses.replace(scene, meta=json.loads(json.dumps(scene.meta)))


def save_scenes(scenes: list[Scene], cache_dir: str | os.PathLike, key: str, source: str) -> None:
    """Store scenes under ``key`` (atomically; see the module docstring for the layout).

    :param scenes: scenes with JSON meta (see :func:`canonical_meta`)
    :param cache_dir: the cache folder (created if needed)
    :param key: entry name, from :func:`cache_key`
    :param source: the source path as the loader was given it
    """
    folder = Path(cache_dir)
    folder.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    roadways: list[Roadway] = []
    road_index: dict[int, int] = {}
    entries = []
    for i, s in enumerate(scenes):  # a few scenes per file
        if id(s.roadway) not in road_index:  # windows of one recording share their roadway: store it once
            road_index[id(s.roadway)] = len(roadways)
            roadways.append(s.roadway)
        for name in _ARRAY_FIELDS:
            arrays[f"s{i}/{name}"] = getattr(s, name)
        entries.append(
            {
                "scene_id": s.scene_id,
                "dt": s.dt,
                "first_frame": int(s.first_frame),
                "source": s.source,
                "meta": s.meta,
                "roadway": road_index[id(s.roadway)],
            }
        )
    road_entries = []
    for j, r in enumerate(roadways):
        for k, lane in enumerate(r.lanes):
            arrays[f"r{j}/l{k}/centerline"] = lane.centerline
            arrays[f"r{j}/l{k}/width"] = lane.width
        road_entries.append({"name": r.name, "lanes": [[ln.left, ln.right, ln.lane_id] for ln in r.lanes]})
    doc = {"format_version": CACHE_FORMAT_VERSION, "source": source, "roadways": road_entries, "scenes": entries}
    text = json.dumps(doc).encode()  # before writing anything: fails on non-JSON meta
    # the arrays file holds the JSON's hash: an edited JSON (dt 0.1 -> 0.7) no longer matches and is rebuilt
    arrays[_META_DIGEST] = _digest(text)
    _atomic_write(folder / f"{key}.npz", lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]
    _atomic_write(folder / f"{key}.json", lambda f: f.write(text))


def load_cached(cache_dir: str | os.PathLike, key: str, source: str | None = None) -> list[Scene] | None:
    """The scenes stored under ``key``, or None when there is no complete, readable entry.

    :param cache_dir: the cache folder
    :param key: entry name
    :param source: the source path as given now; scenes whose ``source`` was the stored path get this one
    """
    folder = Path(cache_dir)
    jpath, npath = folder / f"{key}.json", folder / f"{key}.npz"
    if not (jpath.is_file() and npath.is_file()):
        return None
    try:
        text = jpath.read_bytes()
        doc = json.loads(text)
        if doc.get("format_version") != CACHE_FORMAT_VERSION:
            return None
        with np.load(npath, allow_pickle=False) as z:
            if _META_DIGEST not in z.files or not np.array_equal(z[_META_DIGEST], _digest(text)):
                raise ValueError(f"{jpath.name} does not match the hash stored with its arrays (edited or mixed up)")
            roads = [
                Roadway(
                    tuple(
                        Lane(z[f"r{j}/l{k}/centerline"], z[f"r{j}/l{k}/width"], left, right, lane_id)
                        for k, (left, right, lane_id) in enumerate(r["lanes"])
                    ),
                    name=r["name"],
                )
                for j, r in enumerate(doc["roadways"])
            ]
            scenes = [
                Scene(
                    scene_id=e["scene_id"],
                    dt=e["dt"],
                    roadway=roads[e["roadway"]],
                    **{name: z[f"s{i}/{name}"] for name in _ARRAY_FIELDS},
                    first_frame=e["first_frame"],
                    source=source if source is not None and e["source"] == doc["source"] else e["source"],
                    meta=e["meta"],
                )
                for i, e in enumerate(doc["scenes"])
            ]
    except Exception as e:  # a damaged entry must not stop a load: it is rebuilt
        warnings.warn(f"cache entry {npath} is unreadable ({type(e).__name__}: {e}); reloading the source", stacklevel=2)
        return None
    return scenes


def cached_load(
    path: str | os.PathLike,
    loader: str,
    load: Callable[..., Scene | list[Scene]],
    options: Mapping[str, Any],
    cache_dir: CacheDir = DEFAULT_CACHE,
    extra_files: Iterable[str | os.PathLike] = (),
) -> list[Scene]:
    """Load a file through the cache: serve it from ``cache_dir`` when the key matches, else load and store.

    :param path: the source file
    :param loader: loader name, part of the key
    :param load: ``load(path, **options)`` returning a Scene or a list of Scenes
    :param options: the loader's options (complete them with their defaults so equal calls share an entry)
    :param cache_dir: cache folder, :data:`DEFAULT_CACHE`, or None to load without caching
    :param extra_files: other files the result depends on
    :return: the scenes, meta in JSON form
    """
    folder = resolve_cache_dir(cache_dir)
    if folder is not None:
        key = cache_key(path, loader, options, extra_files)
        hit = load_cached(folder, key, source=str(path))
        if hit is not None:
            logger.info("cache hit for %s (%s)", path, key)
            return hit
    out = load(path, **options)
    scenes = [out] if isinstance(out, Scene) else list(out)
    if folder is None:
        return scenes
    try:
        scenes = [canonical_meta(s) for s in scenes]
        save_scenes(scenes, folder, key, source=str(path))
        logger.info("cached %s as %s", path, key)
    except (OSError, TypeError, ValueError) as e:
        warnings.warn(f"could not cache {path} in {folder}: {type(e).__name__}: {e}", stacklevel=2)
    return scenes


def clear_cache(cache_dir: CacheDir = DEFAULT_CACHE) -> int:
    """Delete every cache entry (``*.npz``/``*.json`` pairs and stale temporaries) in the folder.

    :return: number of files removed
    """
    folder = resolve_cache_dir(cache_dir)
    if folder is None or not folder.is_dir():
        return 0
    n = 0
    for p in folder.iterdir():
        stem = p.name.split(".")[0] if not p.name.startswith(".") else p.name[1:].split(".")[0]
        if len(stem) == 32 and all(ch in "0123456789abcdef" for ch in stem) and p.suffix in (".npz", ".json", ".tmp"):
            p.unlink(missing_ok=True)
            n += 1
    return n
