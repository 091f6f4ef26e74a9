"""Loader for raw NGSIM trajectory files, as published by US DOT / FHWA.

Two layouts are accepted, told apart from the first line (:func:`sniff_ngsim_layout`):

``"txt"``
    the original ``trajectories-*.txt``: 18 whitespace-separated numeric columns, no header
    (:data:`TXT_COLUMNS`). All 18 are read, so a row with too few or too many fields is an error.
``"csv"``
    the data.transportation.gov export: a header row with 25 named columns (:data:`CSV_REQUIRED` are used, matched
    case-insensitively; ``Location`` when present). Rows may come in any order; they are sorted.

Conversions and decisions, in the order they are applied:

* **Units.** Feet → metres and ft/s → m/s (× 0.3048) for positions, sizes and ``v_Vel`` (NGSIM's unit). Every
  row's v_Length and v_Width must be the size of its ``v_Class`` (motorcycle, auto, truck; any road vehicle without
  one) in the file's unit (:data:`~sb3_psgail.data.ngsim.rows.PLAUSIBLE_SIZE_M`); with ``units="auto"`` (the default)
  the file's unit is the one in which every row is plausible (a file in metres loads as metres), reported in
  ``meta["units"]``. A vehicle that is plausible only in the other unit is an error naming it and its line.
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
  :func:`sb3_psgail.data.ngsim.geometry.estimate_roadway`.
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
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sb3_psgail.data.ngsim.constants import TXT_COLUMNS
from sb3_psgail.data.ngsim.geometry import DEFAULT_LANE_WIDTH, estimate_roadway, lateral_offsets, read_ngsim_geometry
from sb3_psgail.data.ngsim.rows import Units, _check_units, _check_values, _first_line, _read_rows, sniff_ngsim_layout
from sb3_psgail.data.ngsim.tracks import _global_time, _make_tracks, _smooth_tracks
from sb3_psgail.data.plausibility import OnImplausible, check_plausibility
from sb3_psgail.data.smoothing import DEFAULT_SMOOTHING_TIME
from sb3_psgail.datatypes.errors import DataError, FrameError, GeometryError
from sb3_psgail.datatypes.roadway import Roadway
from sb3_psgail.datatypes.scene import DEFAULT_DT, Scene

logger = logging.getLogger(__name__)

#: Mean |derived speed - v_Vel| above which a warning is issued. Units: m/s
SPEED_DISAGREEMENT_WARN = 2.0
#: With geometry, median distance from the nearest centreline above which the geometry does not fit. Units: m
MAX_MEDIAN_OFFSET = 5.0
#: States with at least this speed are used for the direction check. Units: m/s
DIRECTION_CHECK_SPEED = 2.0
#: At most this many states are projected onto the roadway for the off-road and direction checks.
CHECK_SAMPLE = 200_000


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
    units: Units = "auto",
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
    :param units: ``"ft"`` (NGSIM's unit), ``"m"`` for a file already in metres, or ``"auto"``: the one of the two in
        which every vehicle's length and width are plausible for its ``v_Class``. In any case every vehicle must be
        plausible in the unit used, so a metric file is not loaded as feet by mistake (or the reverse), nor a single
        metric vehicle inside a file in feet
    :return: the scenes, in recording then time order
    :raises DataError: (ColumnError, FrameError, GeometryError) naming the file, line or vehicle
    """
    src = str(path)
    _check_options(gaps, short_tracks, min_track_frames, max_frames_per_scene, smoothing_time)
    if implausible not in ("error", "drop"):
        raise ValueError(f"implausible must be 'error' or 'drop', got {implausible!r}")
    if units not in ("auto", "ft", "m"):
        raise ValueError(f"units must be 'auto', 'ft' or 'm', got {units!r}")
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
    used_units, scale = _check_units(rows, units, src)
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
        "units": used_units,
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
    units: Units = "auto",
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
