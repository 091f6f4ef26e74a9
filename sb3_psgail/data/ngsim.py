"""Loader for raw NGSIM trajectory files, as published by US DOT / FHWA.

Two layouts are accepted, told apart from the first line (:func:`sniff_ngsim_layout`):

``"txt"``
    the original ``trajectories-*.txt``: 18 whitespace-separated numeric columns, no header
    (:data:`TXT_COLUMNS`). All 18 are read, so a row with too few or too many fields is an error.
``"csv"``
    the data.transportation.gov export: a header row with 25 named columns (:data:`CSV_REQUIRED` are used, matched
    case-insensitively; ``Location`` when present). Rows may come in any order; they are sorted.

Conversions and decisions, in the order they are applied:

* **Units.** Feet → metres and ft/s → m/s (× 0.3048) for positions, sizes and ``v_Vel``.
* **Recordings in one file.** The portal export mixes locations (``Location``) and, per location, recording
  periods whose Vehicle_ID and Frame_ID both restart. A period is recognised by its clock offset
  ``Global_Time - ticks_per_frame * Frame_ID``, which is constant within a period. Each (location, period) is loaded
  on its own and becomes its own scene(s).
* **Global_Time** is only used for that and for checking the frame period. The 13-digit values of the original
  files are milliseconds since the epoch and must advance 100 ms per frame. The portal's 10-digit values (e.g. the
  Peachtree export) are not milliseconds since the epoch: they still advance 100 per frame, but their absolute value
  is no date. They are reported as a relative clock in ``meta["global_time"]`` and never read as a date.
* **Frame period.** ``dt`` = 0.1 s (NGSIM is sampled at 10 Hz; consecutive Frame_IDs are one period apart).
* **Frames per vehicle** must be unique (a repeat raises :class:`FrameError` naming file, vehicle, frame and lines).
  In the txt layout they must also increase in file order. A *gap* in a vehicle's frames ends its track: the rest
  becomes a new track (``gaps="split"``, counted in meta) or raises (``gaps="error"``). This also separates a
  Vehicle_ID that the file reuses for a later vehicle. A jump of more than :data:`MAX_STEP` between consecutive
  frames is treated the same way (a reused id with no gap). Tracks after the first of a Vehicle_ID get the id
  ``Vehicle_ID + k * TRACK_ID_STRIDE`` (k = 1, 2, ...); ``meta["renamed_tracks"]`` maps them back.
* **Short tracks.** A track with fewer than ``min_track_frames`` frames (default 2: a single frame has no motion)
  raises :class:`FrameError`, or is dropped and counted with ``short_tracks="drop"``.
* **Coordinates.** With ``geometry`` the positions are Global_X/Global_Y in metres and the roadway is that
  geometry; vehicles must lie on it and drive along its centrelines (else :class:`GeometryError`). Without it the
  local frame is used: ``x = Local_Y`` (longitudinal, driving direction) and ``y = -Local_X`` (NGSIM's Local_X
  grows to the right, away from lane 1 at the left edge), and the roadway is estimated from ``Lane_ID`` by
  :func:`sb3_psgail.data.geometry.estimate_roadway`.
* **Smoothing.** Positions are smoothed per track by :func:`smooth_trajectories` (symmetric EMA, ``smoothing_time``);
  heading and speed come from the smoothed motion. ``v_Vel`` is not used as speed; the mean absolute difference
  between the two is reported in ``meta["speed_check"]`` (and warned about above :data:`SPEED_DISAGREEMENT_WARN`).
* **Reference point.** NGSIM positions are the *front centre* of the vehicle. The Scene holds the centre, so each
  smoothed position is moved back by half the vehicle length along the heading (``shift_to_center=True``).
  Heading and speed are those of the smoothed front point (the same as the centre's up to length/2 × yaw rate).
* **Vehicle size** from ``v_Length``/``v_Width`` of the track's first row (NGSIM repeats it on every row).
* **Scenes.** One scene per recording, or consecutive windows of ``max_frames_per_scene`` frames (a vehicle
  crossing a window boundary appears in both, each time cut to the window; smoothing is done on whole tracks first,
  so a window edge adds no smoothing artefact). Scene ids get a ``_w<k>`` suffix per window and a
  ``_<location>_p<k>`` suffix when the file holds several recordings.

Everything dropped on purpose is counted in ``scene.meta`` and announced with ``warnings.warn``.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from sb3_psgail.data.plausibility import OnImplausible, check_plausibility
from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.geometry import DEFAULT_LANE_WIDTH, FEET, estimate_roadway, lateral_offsets, read_ngsim_geometry
from sb3_psgail.datatypes.scene import DEFAULT_DT, Scene
from sb3_psgail.data.smoothing import DEFAULT_SMOOTHING_TIME, smooth_trajectories
from sb3_psgail.datatypes.roadway import Roadway

logger = logging.getLogger(__name__)

#: The 18 columns of the original ``trajectories-*.txt`` files, in order.
TXT_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
#: Columns the loader uses (canonical spelling; the portal CSV writes ``v_length``).
CSV_REQUIRED = (
    "Vehicle_ID",
    "Frame_ID",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Vel",
    "Lane_ID",
)
#: Layout names returned by :func:`sniff_ngsim_layout`.
Layout = Literal["txt", "csv"]
#: Offset added per extra track of a Vehicle_ID (NGSIM ids are below 10 000).
TRACK_ID_STRIDE = 1_000_000
#: Plausible ranges of the median vehicle (length, width), as ((low length, low width), (high length, high width)):
#: NGSIM's median car is 4.6 m by 1.8 m (15 ft by 6 ft); a metric file read as feet gives about 1.4 m by 0.55 m.
#: Units: m
PLAUSIBLE_MEDIAN_SIZE_M = ((2.5, 1.2), (12.0, 3.0))
#: Ids (Vehicle_ID, Frame_ID, Lane_ID) must be below this: integers are exact in float64 up to 2^53.
MAX_ID = 2.0**53
#: A step between consecutive frames longer than this is not one vehicle's motion (150 m/s). Units: m
MAX_STEP = 15.0
#: Gaps longer than this are counted as Vehicle_ID reuse rather than tracking dropouts (meta only). Units: frames
REUSE_GAP_FRAMES = 100
#: Mean |derived speed - v_Vel| above which a warning is issued. Units: m/s
SPEED_DISAGREEMENT_WARN = 2.0
#: With geometry, median distance from the nearest centreline above which the geometry does not fit. Units: m
MAX_MEDIAN_OFFSET = 5.0
#: States with at least this speed are used for the direction check. Units: m/s
DIRECTION_CHECK_SPEED = 2.0
#: Cells per smoothing chunk (bounds memory on 1.5 GB files).
CHUNK_CELLS = 4_000_000
#: At most this many states are projected onto the roadway for the off-road and direction checks.
CHECK_SAMPLE = 200_000
#: Global_Time ticks per frame accepted, by the unit they imply: 100 (ms), 1 (ds), 0.1 (s). Relative tolerance 1 %.
_TICKS = {100.0: 1e-3, 1.0: 0.1, 0.1: 1.0}
#: Epoch seconds between 2000-01-01 and 2030-01-01: a Global_Time in this range (after scaling) is a date.
_PLAUSIBLE_EPOCH_S = (946_684_800.0, 1_893_456_000.0)


# ----------------------------------------------------------------------------------------------------------------
# reading
def _first_line(path: str) -> str:
    try:
        with open(path, "rb") as f:
            head = f.read(65536)
    except OSError as e:
        raise DataError(f"cannot read file: {e}", path) from e
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    for line in text.splitlines():
        if line.strip():
            return line
    return ""


def sniff_ngsim_layout(path: str | os.PathLike) -> Layout | None:
    """Tell an NGSIM file's layout from its first non-blank line.

    :param path: a file
    :return: ``"txt"`` for 18 whitespace-separated numbers, ``"csv"`` for a comma-separated header naming at least
        Vehicle_ID and Frame_ID (the loader then names any other required column that is missing), None otherwise
        (empty files included)
    """
    line = _first_line(str(path))
    if "," in line:
        names = {c.strip().lower() for c in line.split(",")}
        return "csv" if {"vehicle_id", "frame_id"} <= names else None
    parts = line.split()
    if len(parts) != len(TXT_COLUMNS):
        return None
    try:
        [float(p) for p in parts]
    except ValueError:
        return None
    return "txt"


@dataclass
class _Rows:
    """The used columns of a file as float64 arrays, one entry per row, plus where each row came from."""

    line: np.ndarray  # (num_rows,) 1-based line number in the file
    columns: dict[str, np.ndarray]
    location: np.ndarray  # (num_rows,) int64 code into ``locations``
    locations: list[str]


def _as_float(col: pd.Series, name: str, first: int, path: str) -> np.ndarray:
    """A parsed column as float64; a column pandas could not parse as numbers names its first bad line."""
    if pd.api.types.is_numeric_dtype(col.dtype) and not pd.api.types.is_bool_dtype(col.dtype):
        return col.to_numpy(dtype=np.float64)
    num = pd.to_numeric(col, errors="coerce")
    bad = num.isna() & col.notna()
    i = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
    raise ColumnError(f"line {first + i}: column {name} holds {col.iloc[i]!r}, expected a number", path)


def _read_rows(path: str, layout: Layout) -> _Rows:
    """Read the used columns with pandas' C parser (all 18 txt columns, so malformed rows are caught)."""
    # dtypes are inferred (integers parse faster than floats) and checked per column afterwards
    kwargs: dict[str, Any]
    if layout == "txt":
        kwargs = {"sep": r"\s+", "header": None, "names": list(TXT_COLUMNS), "index_col": False}
        first = 1
    else:
        header = [c.strip() for c in _first_line(path).split(",")]
        lower = {c.lower(): c for c in header}
        missing = [c for c in CSV_REQUIRED if c.lower() not in lower]
        if missing:
            raise ColumnError(
                f"missing column(s) {', '.join(missing)} in the header (expected the NGSIM 25-column layout)", path
            )
        wanted = [lower[c.lower()] for c in CSV_REQUIRED]
        loc_col = lower.get("location")
        usecols = [*wanted, loc_col] if loc_col else wanted
        kwargs = {"usecols": usecols, "skipinitialspace": True, "dtype": {loc_col: "category"} if loc_col else None}
        first = 2
    try:
        df = pd.read_csv(path, engine="c", **kwargs)
    except pd.errors.EmptyDataError:
        raise DataError("file is empty (expected NGSIM rows)", path) from None
    except pd.errors.ParserError as e:
        raise ColumnError(f"malformed row: {str(e).strip()} (expected {len(TXT_COLUMNS)} fields per row)", path) from None
    if len(df) == 0:
        raise DataError("file has no data rows", path)
    if layout == "txt":
        columns = {c: _as_float(df[c], c, first, path) for c in TXT_COLUMNS}
    else:
        columns = {c: _as_float(df[lower[c.lower()]], c, first, path) for c in CSV_REQUIRED}
    for name, values in columns.items():
        bad = np.isnan(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {first + i}: {name} is missing (empty or too few fields; expected a number)", path)
        bad = np.isinf(values)
        if bad.any():  # named here: further on it would look like a position jump or a short track
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {first + i}: {name} is {values[i]} (expected a finite number)", path)
    if layout == "csv" and loc_col:
        loc = df[loc_col]
        if loc.isna().any():
            i = int(np.flatnonzero(loc.isna().to_numpy())[0])
            raise ColumnError(f"line {first + i}: Location is missing", path)
        cat = loc.cat.remove_unused_categories()
        locations = [str(c) for c in cat.cat.categories]
        location = cat.cat.codes.to_numpy().astype(np.int64)
    else:
        locations, location = [""], np.zeros(len(df), dtype=np.int64)
    return _Rows(np.arange(first, first + len(df), dtype=np.int64), columns, location, locations)


def _check_values(rows: _Rows, path: str) -> None:
    """Ids must be integers and sizes positive; name the first offending line."""
    c = rows.columns
    for name in ("Vehicle_ID", "Frame_ID", "Lane_ID"):
        bad = c[name] != np.round(c[name])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} must be an integer, got {c[name][i]}", path)
        # ids become int64 further on; above 2^53 they are not even exact in the float64 they are read as
        bad = np.abs(c[name]) >= MAX_ID
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} is {c[name][i]:.0f}, expected an integer below 2^53", path)
    for name in ("v_Length", "v_Width"):
        bad = ~(c[name] > 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} must be > 0 ft, got {c[name][i]}", path)
    if (c["Vehicle_ID"] < 0).any():
        i = int(np.flatnonzero(c["Vehicle_ID"] < 0)[0])
        raise ColumnError(f"line {rows.line[i]}: Vehicle_ID must be >= 0, got {c['Vehicle_ID'][i]}", path)


def _check_units(rows: _Rows, units: str, path: str) -> float:
    """The factor to metres, after checking that the median vehicle size is plausible in ``units``.

    :return: metres per file unit
    """
    scale = FEET if units == "ft" else 1.0
    length = float(np.median(rows.columns["v_Length"])) * scale
    width = float(np.median(rows.columns["v_Width"])) * scale
    low, high = PLAUSIBLE_MEDIAN_SIZE_M
    if not (low[0] <= length <= high[0] and low[1] <= width <= high[1]):
        other = "m" if units == "ft" else "ft"
        raise ColumnError(
            f"median v_Length {length / scale:.3g} {units} and v_Width {width / scale:.3g} {units} are {length:.2g} m by "
            f"{width:.2g} m, not the size of road vehicles ({low[0]:g}-{high[0]:g} m by {low[1]:g}-{high[1]:g} m): "
            f"is the file in {'metres' if units == 'ft' else 'feet'}? pass units={other!r} to load it so",
            path,
        )
    return scale


# ----------------------------------------------------------------------------------------------------------------
# recordings, tracks
def _global_time(rows: _Rows, path: str) -> tuple[np.ndarray, dict[str, Any]]:
    """Split rows into recording periods by their clock offset and describe what Global_Time is.

    :return: ``(period, info)``: (num_rows,) int64 period index within each location, and meta
    """
    gt = rows.columns["Global_Time"]
    frame = rows.columns["Frame_ID"]
    vid = rows.columns["Vehicle_ID"]
    order = np.lexsort((gt, frame, vid, rows.location))
    same = (rows.location[order][1:] == rows.location[order][:-1]) & (vid[order][1:] == vid[order][:-1])
    step = same & (np.diff(frame[order]) == 1)
    dgt = np.diff(gt[order])[step]
    digits = len(str(int(abs(np.median(gt))))) if np.median(gt) >= 1 else 1
    info: dict[str, Any] = {"digits": digits}
    if len(dgt) == 0:
        info.update(ticks_per_frame=None, unit_s=None, epoch_start_s=None, note="no consecutive frames to check")
        return np.zeros(len(gt), dtype=np.int64), info
    ticks = float(np.median(dgt))
    unit = next((u for t, u in _TICKS.items() if abs(ticks - t) <= 0.01 * t), None)
    if unit is None:
        raise ColumnError(
            f"Global_Time advances {ticks:g} per frame: expected 100 (ms), 1 (ds) or 0.1 (s) at NGSIM's 10 Hz "
            f"(e.g. lines {rows.line[order][:-1][step][0]} and {rows.line[order][1:][step][0]})",
            path,
        )
    if digits == 13 and unit != 1e-3:
        raise ColumnError(f"Global_Time has 13 digits (epoch ms) but advances {ticks:g} per frame, expected 100 ms", path)
    offset = gt - ticks * frame
    start = float(gt.min()) * unit
    is_date = _PLAUSIBLE_EPOCH_S[0] <= start <= _PLAUSIBLE_EPOCH_S[1]
    info.update(
        ticks_per_frame=ticks,
        unit_s=unit,
        epoch_start_s=start if is_date else None,
        note="epoch time" if is_date else f"{digits}-digit relative clock, not an epoch date (used to separate periods only)",
    )
    # periods: offsets within one second belong together (the offset is constant within a period)
    tol = 10 * ticks
    period = np.zeros(len(gt), dtype=np.int64)
    for loc in range(len(rows.locations)):  # once per location
        m = rows.location == loc
        u = np.unique(np.round(offset[m]))
        starts = u[np.concatenate([[True], np.diff(u) > tol])]
        period[m] = np.searchsorted(starts, offset[m] + tol / 2, side="right") - 1
    return period, info


@dataclass
class _Tracks:
    """Rows sorted into tracks: every track is one vehicle's run of consecutive frames."""

    order: np.ndarray  # (num_rows,) permutation of the file rows into track order
    start: np.ndarray  # (num_tracks,) first sorted row of each track
    count: np.ndarray  # (num_tracks,) rows (= frames) of each track
    track_id: np.ndarray  # (num_tracks,) int64 Scene vehicle id
    group: np.ndarray  # (num_tracks,) recording index
    stats: dict[str, int]
    renamed: dict[str, int]


def _make_tracks(
    rows: _Rows,
    group: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    path: str,
    *,
    sort_frames: bool,
    gaps: str,
    short_tracks: str,
    min_track_frames: int,
) -> _Tracks:
    """Sort rows by (recording, vehicle, frame), check frames and cut tracks at gaps and jumps."""
    vid = rows.columns["Vehicle_ID"]
    frame = rows.columns["Frame_ID"]
    # lexsort is stable: without sort_frames the frames of a vehicle keep their file order, to be checked below
    order = np.lexsort((frame, vid, group)) if sort_frames else np.lexsort((vid, group))
    g, v, f, line = group[order], vid[order], frame[order], rows.line[order]
    same = (g[1:] == g[:-1]) & (v[1:] == v[:-1])
    df = np.diff(f)
    for bad, what in ((same & (df == 0), "twice"), (same & (df < 0), "out of order")):
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            detail = f"on lines {line[k]} and {line[k + 1]}" if what == "twice" else f"(frame {int(f[k])} on line {line[k]}"
            detail += "" if what == "twice" else f" comes before frame {int(f[k + 1])} on line {line[k + 1]})"
            raise FrameError(
                f"vehicle {int(v[k])}: frame {int(f[k + 1])} appears {what} {detail}; frames of a vehicle must be "
                "unique and increasing",
                path,
            )
    gap = same & (df > 1)
    step = np.hypot(np.diff(px[order]), np.diff(py[order]))
    jump = same & (df == 1) & (step > MAX_STEP)
    if gaps == "error" and gap.any():
        k = int(np.flatnonzero(gap)[0])
        raise FrameError(
            f"vehicle {int(v[k])}: frames jump from {int(f[k])} (line {line[k]}) to {int(f[k + 1])} (line {line[k + 1]}); "
            "pass gaps='split' to cut the track there",
            path,
        )
    new = np.concatenate([[True], ~same | gap | jump])
    start = np.flatnonzero(new)
    count = np.diff(np.append(start, len(order)))
    stats = {
        "gap_splits": int((gap & (df <= REUSE_GAP_FRAMES)).sum()),
        "id_reuse_splits": int((gap & (df > REUSE_GAP_FRAMES)).sum()),
        "jump_splits": int(jump.sum()),
    }
    short = count < min_track_frames
    if short.any() and short_tracks == "error":
        k = int(np.flatnonzero(short)[0])
        r = start[k]
        cut = " (after a gap or jump split)" if r > 0 and same[r - 1] else ""
        raise FrameError(
            f"vehicle {int(v[r])}: only {int(count[k])} frame(s) from frame {int(f[r])} (line {line[r]}){cut}; a track "
            f"needs at least {min_track_frames} frames (pass short_tracks='drop' to drop and count such tracks)",
            path,
        )
    stats["short_tracks_dropped"] = int(short.sum())
    stats["short_track_rows_dropped"] = int(count[short].sum())
    if short.all():
        raise FrameError(
            f"no track is left after dropping {int(short.sum())} track(s) shorter than {min_track_frames} frames "
            f"({stats['jump_splits']} cut where a vehicle moves more than {MAX_STEP:g} m in one frame: are the "
            "positions in feet?)",
            path,
        )
    if short.any():
        keep_rows = np.repeat(~short, count)
        order = order[keep_rows]
        count = count[~short]
        start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    v_track = vid[order][start].astype(np.int64)
    g_track = group[order][start]
    # k-th track of the same (recording, vehicle): k = 0 keeps the source id
    first_of_vehicle = np.concatenate([[True], (v_track[1:] != v_track[:-1]) | (g_track[1:] != g_track[:-1])])
    idx = np.arange(len(start))
    nth = idx - np.maximum.accumulate(np.where(first_of_vehicle, idx, 0))
    if (nth > 0).any() and v_track.max() >= TRACK_ID_STRIDE:
        raise ColumnError(f"Vehicle_ID up to {v_track.max()} leaves no room for split-track ids (< {TRACK_ID_STRIDE})", path)
    track_id = v_track + nth * TRACK_ID_STRIDE
    renamed = {str(int(t)): int(s) for t, s in zip(track_id[nth > 0], v_track[nth > 0], strict=True)}
    return _Tracks(order, start, count, track_id, g_track, stats, renamed)


# ----------------------------------------------------------------------------------------------------------------
# smoothing
def _smooth_tracks(
    x: np.ndarray, y: np.ndarray, length: np.ndarray, tracks: _Tracks, smoothing_time: float, shift_to_center: bool
) -> tuple[np.ndarray, ...]:
    """Smooth every track; return per sorted row ``(x, y, heading, speed)``.

    Tracks are laid out one per row of a (num_tracks, max_track_frames) block, starting at column 0 (the smoother is
    per-row); tracks are sorted by length and processed in chunks of about :data:`CHUNK_CELLS` cells.

    :param x: (num_rows,) raw x in track order. Units: m
    :param y: (num_rows,) raw y in track order. Units: m
    :param length: (num_rows,) vehicle length per row. Units: m
    """
    n = len(x)
    out = [np.empty(n) for _ in range(4)]
    by_len = np.argsort(tracks.count, kind="stable")
    i = 0
    while i < len(by_len):  # one iteration per chunk of tracks
        j = i + 1
        while j < len(by_len) and (j + 1 - i) * tracks.count[by_len[j]] <= CHUNK_CELLS:
            j += 1
        sel = by_len[i:j]
        width = int(tracks.count[sel].max())
        cols = np.arange(width)
        present = cols[None, :] < tracks.count[sel][:, None]  # (chunk, width)
        rows = np.minimum(tracks.start[sel][:, None] + cols[None, :], n - 1)  # (chunk, width) row of each cell
        xs, ys, heading, speed = smooth_trajectories(
            np.where(present, x[rows], np.nan), np.where(present, y[rows], np.nan), present, DEFAULT_DT,
            smoothing_time=smoothing_time,
        )  # fmt: skip
        if shift_to_center:
            half = length[rows] / 2
            xs = xs - half * np.cos(heading)
            ys = ys - half * np.sin(heading)
        flat = rows[present]
        for a, b in zip(out, (xs, ys, heading, speed), strict=True):
            a[flat] = b[present]
        i = j
    return tuple(out)


# ----------------------------------------------------------------------------------------------------------------
# checks against the roadway
def _check_on_roadway(
    roadway: Roadway, x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray, path: str, strict: bool
) -> dict[str, Any]:
    """Project (a sample of) states onto the roadway; report off-lane and wrong-way fractions.

    :param strict: raise :class:`GeometryError` when the roadway clearly does not fit (given geometry)
    """
    stride = max(1, len(x) // CHECK_SAMPLE)
    sx, sy, sh, sv = x[::stride], y[::stride], heading[::stride], speed[::stride]
    t, lane_heading, lane_w = lateral_offsets(roadway, sx, sy)
    off = np.abs(t) > lane_w / 2
    moving = sv >= DIRECTION_CHECK_SPEED
    against = np.cos(sh - lane_heading)[moving] < 0
    info = {
        "states_checked": len(sx),
        "median_offset_from_centerline_m": float(np.median(np.abs(t))),
        "fraction_outside_lanes": float(off.mean()),
        "fraction_against_lane_direction": float(against.mean()) if len(against) else 0.0,
    }
    if strict and info["median_offset_from_centerline_m"] > MAX_MEDIAN_OFFSET:
        raise GeometryError(
            f"vehicles are {info['median_offset_from_centerline_m']:.1f} m (median) from the nearest centreline of "
            f"{roadway.name!r}, expected < {MAX_MEDIAN_OFFSET} m: is it the geometry of this recording (US-101 / I-80)?",
            path,
        )
    if strict and info["fraction_against_lane_direction"] > 0.5:
        raise GeometryError(
            f"{100 * info['fraction_against_lane_direction']:.0f} % of moving vehicles drive against the centrelines of "
            f"{roadway.name!r}: the centrelines must follow the driving direction",
            path,
        )
    if info["fraction_against_lane_direction"] > 0.05:
        warnings.warn(
            f"{path}: {100 * info['fraction_against_lane_direction']:.1f} % of moving states drive against their lane's "
            "direction",
            stacklevel=3,
        )
    return info


def geometry_files(geometry: str | os.PathLike) -> tuple[Path, Path | None]:
    """The centrelines file and its boundaries sibling (``centerlines`` → ``boundaries`` in the name) if it exists.

    :param geometry: path of an NGSIM.jl centrelines file
    :return: ``(centerlines, boundaries or None)``
    """
    centerlines = Path(geometry)
    sibling = centerlines.with_name(centerlines.name.replace("centerlines", "boundaries"))
    return centerlines, (sibling if sibling != centerlines and sibling.is_file() else None)


def _resolve_geometry(geometry: str | os.PathLike | Roadway, lane_width: float) -> tuple[Roadway, dict[str, Any]]:
    """A Roadway as given, or read from a centrelines file (with its boundaries sibling when one exists)."""
    if isinstance(geometry, Roadway):
        return geometry, {"roadway": geometry.name, "from": "Roadway object"}
    centerlines, boundaries = geometry_files(geometry)
    stamp = tuple((str(p.resolve()), p.stat().st_mtime_ns, p.stat().st_size) for p in (centerlines, boundaries) if p)
    roadway = _read_geometry_once(str(centerlines), str(boundaries) if boundaries else None, lane_width, stamp)
    return roadway, {"centerlines": str(centerlines), "boundaries": str(boundaries) if boundaries else None}


@functools.lru_cache(maxsize=8)
def _read_geometry_once(centerlines: str, boundaries: str | None, lane_width: float, stamp: tuple) -> Roadway:
    """Geometry files read once per process (and file version): every scene on it shares one immutable Roadway,
    so the simulator builds its projection grid once."""
    return read_ngsim_geometry(centerlines, boundaries, lane_width=lane_width)


# ----------------------------------------------------------------------------------------------------------------
# the loader
def _check_options(gaps: str, short_tracks: str, min_track_frames: int, max_frames: int | None, smoothing: float) -> None:
    if gaps not in ("split", "error"):
        raise ValueError(f"gaps must be 'split' or 'error', got {gaps!r}")
    if short_tracks not in ("error", "drop"):
        raise ValueError(f"short_tracks must be 'error' or 'drop', got {short_tracks!r}")
    if min_track_frames < 1:
        raise ValueError(f"min_track_frames must be >= 1, got {min_track_frames}")
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames_per_scene must be >= 1 or None, got {max_frames}")
    if not (math.isfinite(smoothing) and smoothing >= 0):
        raise ValueError(f"smoothing_time must be >= 0 s, got {smoothing}")


def load_ngsim(
    path: str | os.PathLike,
    geometry: str | os.PathLike | Roadway | None = None,
    smoothing_time: float = DEFAULT_SMOOTHING_TIME,
    max_frames_per_scene: int | None = None,
    *,
    gaps: Literal["split", "error"] = "split",
    short_tracks: Literal["error", "drop"] = "error",
    min_track_frames: int = 2,
    shift_to_center: bool = True,
    lane_bin_length: float | None = 25.0,
    lane_width: float = DEFAULT_LANE_WIDTH,
    sort_rows: bool | None = None,
    implausible: OnImplausible = "error",
    units: Literal["ft", "m"] = "ft",
) -> list[Scene]:
    """Load a raw NGSIM file (txt or portal csv) into scenes; the module docstring lists every decision.

    :param path: ``trajectories-*.txt`` or the portal CSV
    :param geometry: NGSIM.jl centrelines file (its ``boundaries`` sibling is used when present) or a Roadway in
        NGSIM global metres; None uses the local frame and estimates lanes from Lane_ID
    :param smoothing_time: EMA time constant of the position smoothing, 0 disables it. Units: s
    :param max_frames_per_scene: cut each recording into consecutive windows of this many frames (None: one scene)
    :param gaps: ``"split"`` cuts a track at a gap in its frames, ``"error"`` raises
    :param short_tracks: ``"error"`` raises on a track shorter than ``min_track_frames``, ``"drop"`` drops it
    :param min_track_frames: fewest frames of a track
    :param shift_to_center: move NGSIM's front-centre positions to the vehicle centre
    :param lane_bin_length: bin length along x of the estimated lane centres (None: straight lanes). Units: m
    :param lane_width: width where nothing else tells it (estimate and geometry files). Units: m
    :param sort_rows: sort each vehicle's rows by frame (default: True for the csv layout, whose rows are unordered;
        False for txt, whose frames must then increase in file order)
    :param implausible: ``"error"`` raises on a vehicle moving beyond physical limits (speed, step or acceleration;
        see :func:`~sb3_psgail.data.plausibility.check_plausibility`), ``"drop"`` drops and counts it
    :param units: ``"ft"`` (NGSIM's unit) or ``"m"`` for a file already in metres; the median vehicle length and
        width must be plausible in that unit, so a metric file is not loaded as feet by mistake (or the reverse)
    :return: the scenes, in recording then time order
    :raises DataError: (ColumnError, FrameError, GeometryError) naming the file, line or vehicle
    """
    src = str(path)
    _check_options(gaps, short_tracks, min_track_frames, max_frames_per_scene, smoothing_time)
    if implausible not in ("error", "drop"):
        raise ValueError(f"implausible must be 'error' or 'drop', got {implausible!r}")
    if units not in ("ft", "m"):
        raise ValueError(f"units must be 'ft' or 'm', got {units!r}")
    if not Path(src).is_file():
        raise DataError("no such file", src)
    layout = sniff_ngsim_layout(src)
    if layout is None:
        raise DataError(
            f"not an NGSIM file: the first line is neither {len(TXT_COLUMNS)} whitespace-separated numbers nor a CSV "
            f"header with Vehicle_ID, Frame_ID, Local_X, Local_Y (got {_first_line(src)[:80]!r})",
            src,
        )
    # geometry first: a bad geometry file should fail before a 1.5 GB file is parsed
    given, geo_info = _resolve_geometry(geometry, lane_width) if geometry is not None else (None, {})
    rows = _read_rows(src, layout)
    _check_values(rows, src)
    scale = _check_units(rows, units, src)
    c = rows.columns
    period, gt_info = _global_time(rows, src)
    n_periods = int(period.max()) + 1
    group = rows.location * n_periods + period  # recording index, dense below
    _, group = np.unique(group, return_inverse=True)
    if geometry is not None:
        px, py = c["Global_X"] * scale, c["Global_Y"] * scale
    else:
        px, py = c["Local_Y"] * scale, -c["Local_X"] * scale
    tracks = _make_tracks(
        rows, group, px, py, src,
        sort_frames=layout == "csv" if sort_rows is None else sort_rows,
        gaps=gaps, short_tracks=short_tracks, min_track_frames=min_track_frames,
    )  # fmt: skip
    if len(tracks.start) == 0:
        raise FrameError("no track is left after dropping short tracks", src)
    o = tracks.order
    length, width = c["v_Length"][o] * scale, c["v_Width"][o] * scale
    sx, sy, heading, speed = _smooth_tracks(px[o], py[o], length, tracks, smoothing_time, shift_to_center)
    diff = np.abs(speed - c["v_Vel"][o] * scale)
    speed_check = {"mean_abs_diff_mps": float(diff.mean()), "rows": len(diff)}
    if speed_check["mean_abs_diff_mps"] > SPEED_DISAGREEMENT_WARN:
        warnings.warn(
            f"{src}: speed derived from positions differs from v_Vel by {speed_check['mean_abs_diff_mps']:.2f} m/s on "
            f"average (> {SPEED_DISAGREEMENT_WARN} m/s): check units and frame order",
            stacklevel=2,
        )
    dropped = tracks.stats["short_tracks_dropped"]
    if dropped:
        warnings.warn(
            f"{src}: dropped {dropped} track(s) shorter than {min_track_frames} frames "
            f"({tracks.stats['short_track_rows_dropped']} rows)",
            stacklevel=2,
        )
    splits = tracks.stats["gap_splits"] + tracks.stats["id_reuse_splits"] + tracks.stats["jump_splits"]
    if splits:
        logger.info("%s: cut %d track(s) at frame gaps or jumps: %s", src, splits, tracks.stats)
    options = {
        "geometry": str(geometry) if geometry is not None and not isinstance(geometry, Roadway) else None,
        "smoothing_time": smoothing_time,
        "max_frames_per_scene": max_frames_per_scene,
        "gaps": gaps,
        "short_tracks": short_tracks,
        "implausible": implausible,
        "units": units,
        "min_track_frames": min_track_frames,
        "shift_to_center": shift_to_center,
        "lane_bin_length": lane_bin_length,
        "lane_width": lane_width,
    }
    file_meta = {
        "loader": "ngsim",
        "layout": layout,
        "options": options,
        "rows_read": len(rows.line),
        "rows_used": len(o),
        "global_time": gt_info,
        "coordinates": "global (Global_X, Global_Y)" if geometry is not None else "local (x = Local_Y, y = -Local_X)",
        "position_reference": "vehicle centre (front centre moved back by length/2)" if shift_to_center else "front centre",
        "geometry": geo_info,
        "speed_check": speed_check,
        "tracks": {"count": len(tracks.start), **tracks.stats},
        "renamed_tracks": tracks.renamed,
        "recordings_in_file": int(group.max()) + 1,
    }
    track_of_row = np.repeat(np.arange(len(tracks.start)), tracks.count)
    frame = c["Frame_ID"][o].astype(np.int64)
    stem = Path(src).stem
    scenes: list[Scene] = []
    for g in range(int(group.max()) + 1):  # once per recording in the file
        ts = np.flatnonzero(tracks.group == g)
        if len(ts) == 0:
            continue
        r0, r1 = tracks.start[ts[0]], tracks.start[ts[-1]] + tracks.count[ts[-1]]
        rsl = slice(r0, r1)
        if given is None:
            lane_of_row = c["Lane_ID"][o][rsl]
            roadway, est = estimate_roadway(
                sx[rsl], sy[rsl], lane_of_row, name=f"{stem} (estimated)", bin_length=lane_bin_length, lane_width=lane_width
            )
            rec_geo = {"estimated": est}
        else:
            roadway, rec_geo = given, {}
        road_check = _check_on_roadway(roadway, sx[rsl], sy[rsl], heading[rsl], speed[rsl], src, strict=given is not None)
        first_row = o[tracks.start[ts[0]]]
        location, p = rows.locations[int(rows.location[first_row])], int(period[first_row])
        base = stem if group.max() == 0 else f"{stem}_{location}_p{p}" if location else f"{stem}_p{p}"
        rec_meta = {
            **file_meta,
            "location": location,
            "recording": g,
            "period": p,
            "roadway_check": road_check,
            "geometry": {**geo_info, **rec_geo},
        }
        scenes += _window_scenes(
            base, src, roadway, rec_meta, max_frames_per_scene, frame[rsl], track_of_row[rsl] - ts[0],
            tracks.track_id[ts], length[tracks.start[ts]], width[tracks.start[ts]],
            (sx[rsl], sy[rsl], heading[rsl], speed[rsl], px[o][rsl], py[o][rsl]), implausible,
        )  # fmt: skip
    return scenes


def _window_scenes(
    base: str,
    src: str,
    roadway: Roadway,
    meta: dict[str, Any],
    max_frames: int | None,
    frame: np.ndarray,
    track: np.ndarray,
    ids: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    values: tuple[np.ndarray, ...],
    implausible: OnImplausible = "error",
    units: Literal["ft", "m"] = "ft",
) -> list[Scene]:
    """Cut one recording's rows into scenes of at most ``max_frames`` frames.

    :param frame: (num_rows,) source frame of each row
    :param track: (num_rows,) index into ``ids`` of each row (0-based within the recording)
    :param ids: (num_tracks,) vehicle ids; ``length``/``width`` (num_tracks,) in m
    :param values: per-row ``(x, y, heading, speed, raw x, raw y)`` (raw: before smoothing and the shift to the
        centre, for the plausibility check)
    :param implausible: what :func:`~sb3_psgail.data.plausibility.check_plausibility` does with implausible vehicles
    """
    f0, f1 = int(frame.min()), int(frame.max()) + 1
    span = max_frames or (f1 - f0)
    n_windows = -(-(f1 - f0) // span)
    digits = len(str(n_windows - 1))
    occupied = np.unique((frame - f0) // span)
    empty = n_windows - len(occupied)
    scenes = []
    for w in occupied.tolist():  # once per window that holds a vehicle
        w0, w1 = f0 + w * span, min(f0 + (w + 1) * span, f1)
        m = (frame >= w0) & (frame < w1)
        veh, v_idx = np.unique(track[m], return_inverse=True)
        col = frame[m] - w0
        shape = (len(veh), w1 - w0)
        present = np.zeros(shape, dtype=bool)
        present[v_idx, col] = True
        arrays = []
        for a in values:
            grid = np.full(shape, np.nan)
            grid[v_idx, col] = a[m]
            arrays.append(grid)
        window_meta = {
            **meta,
            "window": {"index": w, "count": n_windows, "frames": [w0, w1 - 1], "empty_windows_skipped": empty},
        }
        scene = Scene(
            scene_id=base if n_windows == 1 else f"{base}_w{w:0{digits}d}",
            dt=DEFAULT_DT,
            roadway=roadway,
            vehicle_ids=ids[veh].astype(np.int64),
            length=length[veh].astype(np.float64),
            width=width[veh].astype(np.float64),
            x=arrays[0],
            y=arrays[1],
            heading=arrays[2],
            speed=arrays[3],
            present=present,
            first_frame=w0,
            source=src,
            meta=json.loads(json.dumps(window_meta)),  # JSON-canonical, so a cache round trip is exact
        )
        scenes.append(check_plausibility(scene.validate(), implausible, raw_xy=(arrays[4], arrays[5])))
    if empty:
        warnings.warn(f"{src}: {empty} window(s) of {span} frames hold no vehicle and were skipped", stacklevel=3)
    return scenes
