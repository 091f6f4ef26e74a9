"""An NGSIM file's rows into recordings and tracks, and the per-track smoothing.

Part of :func:`sb3_psgail.data.ngsim.load_ngsim` (the decisions are listed in :mod:`sb3_psgail.data.ngsim.reader`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_psgail.data.ngsim.rows import _Rows
from sb3_psgail.data.smoothing import smooth_trajectories
from sb3_psgail.datatypes.errors import ColumnError, FrameError
from sb3_psgail.datatypes.scene import DEFAULT_DT

#: Offset added per extra track of a Vehicle_ID (NGSIM ids are below 10 000).
TRACK_ID_STRIDE = 1_000_000
#: A step between consecutive frames longer than this is not one vehicle's motion (150 m/s). Units: m
MAX_STEP = 15.0
#: Gaps longer than this are counted as Vehicle_ID reuse rather than tracking dropouts (meta only). Units: frames
REUSE_GAP_FRAMES = 100
#: Cells per smoothing chunk (bounds memory on 1.5 GB files).
CHUNK_CELLS = 4_000_000
#: Global_Time ticks per frame accepted, by the unit they imply: 100 (ms), 1 (ds), 0.1 (s). Relative tolerance 1 %.
_TICKS = {100.0: 1e-3, 1.0: 0.1, 0.1: 1.0}
#: Epoch seconds between 2000-01-01 and 2030-01-01: a Global_Time in this range (after scaling) is a date.
_PLAUSIBLE_EPOCH_S = (946_684_800.0, 1_893_456_000.0)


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
