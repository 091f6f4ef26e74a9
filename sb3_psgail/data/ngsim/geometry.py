"""Lane geometry for NGSIM recordings: the NGSIM.jl centreline/boundary files, or an estimate from the vehicles.

**Reading geometry files** (:func:`read_ngsim_geometry`). The NGSIM.jl text format holds polylines in NGSIM's
Global_X/Global_Y feet (CA State Plane). A centrelines file is ``CENTERLINES``, the number of centrelines, then per
centreline ``CENTERLINE``, its name, its number of points and one ``x y`` line per point. A boundaries file is
``BOUNDARIES``, a count, then blocks ``BOUNDARY k``, a point count and the points. Boundaries are road edges and
painted lane lines, mixed and unnamed.

Every centreline becomes one :class:`Lane` (feet → metres), lanes ordered left to right. At each centreline vertex the
lane width is taken, per side, as

1. half the lateral distance to the nearest other centreline on that side, where the two run *side by side*: the
   foot of the perpendicular lies inside the other centreline, the two directions agree within 30°, and the distance
   is a plausible lane spacing (:data:`SIDE_BY_SIDE_SPACING`, 2.4–5.5 m);
2. else the distance to the nearest boundary on that side, if that is a plausible half width (1.2–2.75 m);
3. else the other side's half width (a lane is assumed symmetric about its centreline);
4. else (nothing beside the lane at that vertex) the median of the lane's other vertices, or ``lane_width``.

A running median over five vertices then removes single-vertex spikes where a neighbour begins or ends. Where lanes
merge or diverge (spacing below 2.4 m) the merging neighbour is not used, so widths never shrink to the taper.
The left/right neighbour of a lane is the centreline found side by side on that side at the most vertices.

Direction: the centrelines of one road must run the same way; a centreline that runs against the ones beside it
raises :class:`GeometryError`. Whether the direction matches the traffic is checked against the vehicles by
:func:`sb3_psgail.data.ngsim.load_ngsim`.

**Estimating geometry** (:func:`estimate_roadway`) when no geometry file is given: one lane per NGSIM ``Lane_ID``
(ramps and auxiliary lanes included), running along +x (NGSIM's Local_Y, the driving direction), its centre the
median lateral position of the vehicles in that lane in consecutive bins along x; widths from the lateral spacing of
neighbouring lane centres, as above.

About 500 lines, kept whole: the file parsers, the width rules and the estimate share the projection helpers.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.ndimage import median_filter
from scipy.spatial import cKDTree

from sb3_psgail.data.ngsim.constants import FEET
from sb3_psgail.datatypes.errors import GeometryError, describe_not_utf8
from sb3_psgail.datatypes.roadway import Lane, Roadway

logger = logging.getLogger(__name__)

#: US standard lane width (12 ft), used where nothing beside a lane tells its width. Units: m
DEFAULT_LANE_WIDTH = 3.66
#: Lateral spacing of two centrelines that counts as neighbouring lanes side by side. Units: m
SIDE_BY_SIDE_SPACING = (2.4, 5.5)
#: Half-width range in which a boundary polyline is taken as the lane's edge. Units: m
BOUNDARY_HALF_WIDTH = (1.2, 2.75)
#: Two polylines whose directions differ by less than this run the same way. Units: rad
MAX_DIRECTION_DIFFERENCE = np.deg2rad(30.0)
#: A centreline within this lateral distance of another is "beside" it for the direction check. Units: m
DIRECTION_CHECK_REACH = 8.0
#: Vertices of the running median that smooths per-vertex widths.
WIDTH_MEDIAN_WINDOW = 5
#: Minimum number of side-by-side vertices for a neighbour relation (about 7 m of centreline).
MIN_NEIGHBOUR_VERTICES = 5


# ----------------------------------------------------------------------------------------------------------------
# file parsing
class _Lines:
    """Non-blank, stripped lines of a text file with their 1-based line numbers, consumed in order."""

    def __init__(self, path: str) -> None:
        self.path = path
        try:
            with open(path, encoding="utf-8") as f:
                raw = f.read().splitlines()
        except OSError as e:
            raise GeometryError(f"cannot read geometry file: {e}", path) from e
        except UnicodeDecodeError:
            raise GeometryError(f"geometry file is {describe_not_utf8(path)}", path) from None
        self.items = [(i + 1, s.strip()) for i, s in enumerate(raw) if s.strip()]
        self.pos = 0

    def next(self, expected: str) -> tuple[int, str]:
        if self.pos >= len(self.items):
            raise GeometryError(f"file ends early: expected {expected}", self.path)
        item = self.items[self.pos]
        self.pos += 1
        return item

    def count(self, expected: str) -> int:
        line, s = self.next(expected)
        try:
            n = int(s)
        except ValueError:
            raise GeometryError(f"line {line}: expected {expected} (an integer), got {s!r}", self.path) from None
        if n < 0:
            raise GeometryError(f"line {line}: {expected} must be >= 0, got {n}", self.path)
        return n

    def points(self, n: int, what: str) -> np.ndarray:
        """``n`` lines of ``x y`` in feet, returned in metres, (n, 2)."""
        if self.pos + n > len(self.items):
            raise GeometryError(f"file ends early: {what} announces {n} points", self.path)
        block = self.items[self.pos : self.pos + n]
        self.pos += n
        out = np.empty((n, 2))
        for k, (line, s) in enumerate(block):  # small files (a few thousand lines): parse time only
            parts = s.split()
            try:
                if len(parts) != 2:
                    raise ValueError
                out[k] = float(parts[0]), float(parts[1])
            except ValueError:
                raise GeometryError(
                    f"line {line}: expected 'x y' (two numbers, feet) in {what}, got {s!r}", self.path
                ) from None
        if not np.isfinite(out).all():
            raise GeometryError(f"{what}: coordinates must be finite", self.path)
        return out * FEET

    def finish(self, what: str) -> None:
        if self.pos < len(self.items):
            line, s = self.items[self.pos]
            raise GeometryError(f"line {line}: unexpected {s!r} after the {what} announced by the header", self.path)


def _dedupe(points: np.ndarray) -> np.ndarray:
    """Drop consecutive repeated vertices (zero-length segments carry no direction)."""
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9
    return points[keep]


def read_ngsim_centerlines(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read an NGSIM.jl centrelines file.

    :param path: the ``centerlines*.txt`` file
    :return: name -> (num_points, 2) vertices in file order, in metres, consecutive repeats removed
    :raises GeometryError: naming the file and line when the format is not as described in the module docstring
    """
    src = _Lines(str(path))
    line, header = src.next("the header word CENTERLINES")
    if header != "CENTERLINES":
        raise GeometryError(f"line {line}: expected the header word 'CENTERLINES', got {header!r}", src.path)
    n = src.count("the number of centrelines")
    out: dict[str, np.ndarray] = {}
    for _ in range(n):
        line, word = src.next("'CENTERLINE'")
        if word != "CENTERLINE":
            raise GeometryError(f"line {line}: expected 'CENTERLINE', got {word!r}", src.path)
        line, name = src.next("a centreline name")
        if name in out:
            raise GeometryError(f"line {line}: centreline name {name!r} appears twice", src.path)
        pts = _dedupe(src.points(src.count(f"the point count of centreline {name!r}"), f"centreline {name!r}"))
        if len(pts) < 2:
            raise GeometryError(f"centreline {name!r} needs at least 2 distinct points, got {len(pts)}", src.path)
        out[name] = pts
    src.finish(f"{n} centrelines")
    if not out:
        raise GeometryError("no centrelines in the file", src.path)
    return out


def read_ngsim_boundaries(path: str | os.PathLike) -> list[np.ndarray]:
    """Read an NGSIM.jl boundaries file.

    :param path: the ``boundaries*.txt`` file
    :return: one (num_points, 2) polyline per boundary, in metres
    :raises GeometryError: naming the file and line when the format is not as expected
    """
    src = _Lines(str(path))
    line, header = src.next("the header word BOUNDARIES")
    if header != "BOUNDARIES":
        raise GeometryError(f"line {line}: expected the header word 'BOUNDARIES', got {header!r}", src.path)
    n = src.count("the number of boundaries")
    out = []
    for k in range(1, n + 1):
        line, word = src.next(f"'BOUNDARY {k}'")
        if word.split() != ["BOUNDARY", str(k)]:
            raise GeometryError(f"line {line}: expected 'BOUNDARY {k}', got {word!r}", src.path)
        pts = _dedupe(src.points(src.count(f"the point count of boundary {k}"), f"boundary {k}"))
        if len(pts) >= 2:  # a single-point boundary has no side; it cannot bound a lane
            out.append(pts)
    src.finish(f"{n} boundaries")
    return out


# ----------------------------------------------------------------------------------------------------------------
# polyline helpers
def _directions(points: np.ndarray) -> np.ndarray:
    """(n, 2) unit direction at every vertex: central differences inside, one-sided at the ends."""
    d = np.gradient(points, axis=0)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _project(points: np.ndarray, line: np.ndarray, tree: cKDTree) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project points onto a polyline through its nearest vertex and the two segments at it.

    :param points: (n, 2) points
    :param line: (m, 2) polyline, m >= 2
    :param tree: KD-tree of ``line``
    :return: ``(t, inside, direction)``: (n,) signed lateral offset (positive to the left of the polyline), (n,) bool
        True where the foot of the perpendicular lies inside the polyline (not clamped at an end), (n, 2) unit
        direction of the polyline at the foot
    """
    m = len(line)
    _, k = tree.query(points)
    best_d = np.full(len(points), np.inf)
    t = np.zeros(len(points))
    inside = np.zeros(len(points), dtype=bool)
    direction = np.zeros((len(points), 2))
    for seg in (np.clip(k - 1, 0, m - 2), np.clip(k, 0, m - 2)):  # the two segments meeting at the nearest vertex
        p0 = line[seg]
        d = line[seg + 1] - p0
        length = np.linalg.norm(d, axis=1)
        u_raw = ((points - p0) * d).sum(axis=1) / length**2
        u = np.clip(u_raw, 0.0, 1.0)
        q = points - (p0 + u[:, None] * d)
        dist = np.linalg.norm(q, axis=1)
        better = dist < best_d
        best_d = np.where(better, dist, best_d)
        cross = (d[:, 0] * q[:, 1] - d[:, 1] * q[:, 0]) / length
        t = np.where(better, cross, t)
        clamped = ((seg == 0) & (u_raw < 0)) | ((seg == m - 2) & (u_raw > 1))
        inside = np.where(better, ~clamped, inside)
        direction = np.where(better[:, None], d / length[:, None], direction)
    return t, inside, direction


def _side_widths(
    t_centre: np.ndarray, t_boundary: np.ndarray | None, lane_width: float, name: str
) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex width from the nearest neighbour offsets on each side.

    :param t_centre: (2, n) nearest side-by-side centreline distance on [left, right], NaN where none
    :param t_boundary: (2, n) nearest plausible boundary distance on [left, right], NaN where none, or None
    :param lane_width: fallback width. Units: m
    :param name: lane name for messages
    :return: ``(width, from_neighbours)``: (n,) widths and (n,) bool True where a side-by-side centreline set it
    """
    half = t_centre / 2
    if t_boundary is not None:
        half = np.where(np.isfinite(half), half, t_boundary)
    half = np.where(np.isfinite(half), half, half[::-1])  # mirror the other side
    width = half.sum(axis=0)
    known = np.isfinite(width)
    fill = float(np.median(width[known])) if known.any() else lane_width
    if not known.any():
        logger.info("lane %s: nothing beside it; width %.2f m assumed", name, lane_width)
    width = np.where(known, width, fill)
    if len(width) >= WIDTH_MEDIAN_WINDOW:
        width = median_filter(width, size=WIDTH_MEDIAN_WINDOW, mode="nearest")
    return width, np.isfinite(t_centre).any(axis=0)


def _neighbour(votes: np.ndarray, count: int) -> int:
    """The most frequent lane index among ``votes`` (-1 = none), if it has enough votes."""
    v = votes[votes >= 0]
    if len(v) == 0:
        return -1
    idx, n = np.unique(v, return_counts=True)
    return int(idx[n.argmax()]) if n.max() >= count else -1


def _order_left_to_right(lines: list[np.ndarray]) -> np.ndarray:
    """Indices of ``lines`` sorted left to right: by the median offset from the longest one, largest (left) first."""
    ref = int(np.argmax([np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in lines]))
    tree = cKDTree(lines[ref])
    offset = np.zeros(len(lines))
    for i, p in enumerate(lines):  # once per lane, build time
        t, inside, _ = _project(p, lines[ref], tree)
        offset[i] = np.median(t[inside]) if inside.any() else np.median(t)
    return np.argsort(-offset, kind="stable")


def build_roadway_from_centerlines(
    centerlines: dict[str, np.ndarray],
    boundaries: list[np.ndarray] | None = None,
    lane_width: float = DEFAULT_LANE_WIDTH,
    name: str = "",
    source: str | None = None,
) -> Roadway:
    """Turn named centrelines (metres) into a :class:`Roadway` with widths and neighbours, as the module describes.

    :param centerlines: name -> (num_points, 2) vertices in driving order. Units: m
    :param boundaries: optional road-edge / lane-line polylines, (num_points, 2) each. Units: m
    :param lane_width: width where nothing beside a lane tells it. Units: m
    :param name: the roadway's name
    :param source: file named in error messages
    :return: lanes ordered left to right (``lane_id`` = centreline name)
    :raises GeometryError: if a centreline runs against the centrelines beside it
    """
    if not lane_width > 0:
        raise ValueError(f"lane_width must be > 0 m, got {lane_width}")
    names = list(centerlines)
    order = _order_left_to_right([centerlines[k] for k in names])
    names = [names[i] for i in order]
    lines = [np.asarray(centerlines[k], dtype=np.float64) for k in names]
    trees = [cKDTree(p) for p in lines]
    btrees = [cKDTree(b) for b in boundaries or []]
    cos_max = np.cos(MAX_DIRECTION_DIFFERENCE)
    lanes = []
    for i, p in enumerate(lines):  # once per lane, build time
        heading = _directions(p)
        n = len(p)
        # nearest side-by-side centreline on each side: (2 sides, n) distance and lane index
        near = np.full((2, n), np.inf)
        near_lane = np.full((2, n), -1)
        same = opposite = 0
        for j, q in enumerate(lines):
            if j == i:
                continue
            t, inside, d = _project(p, q, trees[j])
            t = -t  # offset of lane j seen from lane i (t was lane i's offset from j; directions agree where used)
            cos = (d * heading).sum(axis=1)
            beside = inside & (np.abs(t) <= DIRECTION_CHECK_REACH)
            same += int((beside & (cos > cos_max)).sum())
            opposite += int((beside & (cos < -cos_max)).sum())
            ok = inside & (cos > cos_max) & (np.abs(t) >= SIDE_BY_SIDE_SPACING[0]) & (np.abs(t) <= SIDE_BY_SIDE_SPACING[1])
            for side, sign in ((0, 1.0), (1, -1.0)):
                cand = ok & (sign * t > 0) & (np.abs(t) < near[side])
                near[side] = np.where(cand, np.abs(t), near[side])
                near_lane[side] = np.where(cand, j, near_lane[side])
        if opposite > same:
            raise GeometryError(
                f"centreline {names[i]!r} runs against the centrelines beside it ({opposite} vertices opposite, "
                f"{same} the same way); every centreline must follow the driving direction",
                source,
            )
        t_bound = None
        if btrees:
            t_bound = np.full((2, n), np.inf)
            for b, tree in zip(boundaries or [], btrees, strict=True):
                t, inside, d = _project(p, b, tree)
                cos = (d * heading).sum(axis=1)
                t = -t * np.sign(cos)  # boundaries have no direction: offset of the boundary seen from the lane
                ok = inside & (np.abs(cos) > cos_max)
                ok &= (np.abs(t) >= BOUNDARY_HALF_WIDTH[0]) & (np.abs(t) <= BOUNDARY_HALF_WIDTH[1])
                for side, sign in ((0, 1.0), (1, -1.0)):
                    t_bound[side] = np.where(ok & (sign * t > 0), np.minimum(t_bound[side], np.abs(t)), t_bound[side])
            t_bound[~np.isfinite(t_bound)] = np.nan
        near[~np.isfinite(near)] = np.nan
        width, _ = _side_widths(near, t_bound, lane_width, names[i])
        left = _neighbour(near_lane[0], MIN_NEIGHBOUR_VERTICES)
        right = _neighbour(near_lane[1], MIN_NEIGHBOUR_VERTICES)
        lanes.append(Lane(centerline=p, width=width, left=left, right=right, lane_id=names[i]))
    return Roadway(tuple(lanes), name=name)


def read_ngsim_geometry(
    centerlines_path: str | os.PathLike,
    boundaries_path: str | os.PathLike | None = None,
    lane_width: float = DEFAULT_LANE_WIDTH,
) -> Roadway:
    """Read NGSIM.jl centreline (and optionally boundary) files into a :class:`Roadway` in metres.

    Coordinates stay in NGSIM's global frame (Global_X/Global_Y, converted from feet), so the roadway fits positions
    loaded with ``load_ngsim(..., geometry=...)``. Widths and neighbours are derived as the module docstring says.

    :param centerlines_path: ``centerlines*.txt``
    :param boundaries_path: ``boundaries*.txt`` (optional; refines the widths of the outermost lanes)
    :param lane_width: width where neither a neighbour nor a boundary tells it. Units: m
    :return: the roadway, named after the centrelines file, lanes ordered left to right
    :raises GeometryError: naming the file and line on a malformed file, or a centreline running the wrong way
    """
    centerlines = read_ngsim_centerlines(centerlines_path)
    boundaries = read_ngsim_boundaries(boundaries_path) if boundaries_path is not None else None
    name = Path(centerlines_path).stem
    return build_roadway_from_centerlines(centerlines, boundaries, lane_width, name=name, source=str(centerlines_path))


# ----------------------------------------------------------------------------------------------------------------
# estimate from vehicles
def estimate_roadway(
    x: np.ndarray,
    y: np.ndarray,
    lane_ids: np.ndarray,
    *,
    name: str = "",
    bin_length: float | None = 25.0,
    min_bin_rows: int = 20,
    lane_width: float = DEFAULT_LANE_WIDTH,
) -> tuple[Roadway, dict]:
    """Estimate straight-ish lanes along +x from vehicle positions labelled with a lane id.

    Every distinct ``lane_ids`` value becomes a lane from the smallest to the largest x seen in it. Its centre is the
    median y of the positions in that lane, per bin of ``bin_length`` along x when the bin holds at least
    ``min_bin_rows`` positions (a polyline through the bin medians), or over the whole lane (a straight lane) when
    fewer than two bins do or ``bin_length`` is None. Widths and neighbours come from the lateral spacing of the lane
    centres beside each vertex (:data:`SIDE_BY_SIDE_SPACING`), as for geometry files; a lane with nothing beside it
    gets the median width of the others, or ``lane_width``.

    :param x: (num_rows,) longitudinal positions (driving direction +x). Units: m
    :param y: (num_rows,) lateral positions, positive to the left. Units: m
    :param lane_ids: (num_rows,) integer lane label of every position
    :param name: roadway name
    :param bin_length: bin size along x for a varying centre, or None for straight lanes. Units: m
    :param min_bin_rows: positions a bin needs for its median to be used
    :param lane_width: fallback width. Units: m
    :return: ``(roadway, info)``; lanes ordered left to right, ``lane_id`` the label as a string; ``info`` is a
        JSON-ready description of the estimate (per lane: rows, median lateral position, mean width, width source)
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    lane_ids = np.asarray(lane_ids)
    if len(x) == 0:
        raise GeometryError(f"roadway {name!r}: no positions to estimate lanes from")
    x0 = float(x.min())
    df = pd.DataFrame({"lane": lane_ids, "x": x, "y": y})
    per_lane = df.groupby("lane").agg(xmin=("x", "min"), xmax=("x", "max"), ymed=("y", "median"), rows=("y", "size"))
    binned = None
    if bin_length is not None:
        if not bin_length > 0:
            raise ValueError(f"bin_length must be > 0 m or None, got {bin_length}")
        df["bin"] = np.floor((x - x0) / bin_length).astype(np.int64)
        binned = df.groupby(["lane", "bin"])["y"].agg(["median", "size"])
    labels = per_lane.index.to_numpy()
    centres = []
    for lab in labels:  # once per lane
        row = per_lane.loc[lab]
        xmin, xmax = float(row.xmin), float(row.xmax)
        if xmax - xmin < 1.0:  # seen at one x only: give it 1 m so it is a polyline
            xmin, xmax = xmin - 0.5, xmax + 0.5
        pts = np.array([[xmin, row.ymed], [xmax, row.ymed]])
        if binned is not None:
            b = binned.loc[lab]
            b = b[b["size"] >= min_bin_rows]
            if len(b) >= 2:
                bx = np.clip(x0 + (b.index.to_numpy() + 0.5) * bin_length, xmin, xmax)
                by = b["median"].to_numpy()
                pts = np.concatenate([[[xmin, by[0]]], np.stack([bx, by], axis=1), [[xmax, by[-1]]]])
                pts = _dedupe(pts)
        centres.append(pts)
    order = np.argsort(-per_lane["ymed"].to_numpy(), kind="stable")  # left (largest y) first
    labels = labels[order]
    centres = [centres[i] for i in order]
    lanes, info_lanes, spacing_widths = [], {}, []
    raw = []
    for i, p in enumerate(centres):  # once per lane: lateral offsets of the other lane centres at each vertex
        near = np.full((2, len(p)), np.nan)
        near_lane = np.full((2, len(p)), -1)
        for j, q in enumerate(centres):
            if j == i:
                continue
            covers = (p[:, 0] >= q[0, 0]) & (p[:, 0] <= q[-1, 0])
            d = np.interp(p[:, 0], q[:, 0], q[:, 1]) - p[:, 1]
            ok = covers & (np.abs(d) >= SIDE_BY_SIDE_SPACING[0]) & (np.abs(d) <= SIDE_BY_SIDE_SPACING[1])
            for side, sign in ((0, 1.0), (1, -1.0)):
                cand = ok & (sign * d > 0) & ~(np.abs(d) >= near[side])
                near[side] = np.where(cand, np.abs(d), near[side])
                near_lane[side] = np.where(cand, j, near_lane[side])
        # lanes are spaced by about one width: with both neighbours take the mean spacing, else the one known
        known_sides = np.isfinite(near).sum(axis=0)
        width = np.where(
            known_sides > 0, np.where(np.isfinite(near), near, 0.0).sum(axis=0) / np.maximum(known_sides, 1), np.nan
        )
        spacing_widths.append(width[np.isfinite(width)])
        raw.append((width, near_lane))
    known = np.concatenate(spacing_widths) if spacing_widths else np.array([])
    fallback = float(np.median(known)) if len(known) else float(lane_width)
    for i, (p, (width, near_lane)) in enumerate(zip(centres, raw, strict=True)):
        source = (
            "neighbour spacing" if np.isfinite(width).all() else "partly fallback" if np.isfinite(width).any() else "fallback"
        )
        lane_fill = float(np.nanmedian(width)) if np.isfinite(width).any() else fallback
        width = np.where(np.isfinite(width), width, lane_fill)
        if len(width) >= WIDTH_MEDIAN_WINDOW:
            width = median_filter(width, size=WIDTH_MEDIAN_WINDOW, mode="nearest")
        lab = str(int(labels[i])) if float(labels[i]).is_integer() else str(labels[i])
        lanes.append(Lane(p, width, _neighbour(near_lane[0], 1), _neighbour(near_lane[1], 1), lane_id=lab))
        stats = per_lane.loc[labels[i]]
        info_lanes[lab] = {
            "rows": int(stats["rows"]),
            "median_lateral_m": float(stats["ymed"]),
            "x_range_m": [float(p[0, 0]), float(p[-1, 0])],
            "vertices": len(p),
            "mean_width_m": float(width.mean()),
            "width_source": source,
        }
    info = {
        "method": "median lateral position per lane id" + (f", in {bin_length:g} m bins along x" if bin_length else ""),
        "fallback_width_m": fallback,
        "lanes": info_lanes,
    }
    return Roadway(tuple(lanes), name=name), info


def lateral_offsets(roadway: Roadway, x: np.ndarray, y: np.ndarray, spacing: float = 1.0) -> tuple[np.ndarray, ...]:
    """Signed offset of points from their nearest lane centreline, for plausibility checks at load time.

    Centrelines are resampled every ``spacing`` metres and the nearest sample found with a KD-tree: within
    ``spacing / 2`` of the exact projection, and independent of the simulator's projection grid (so checking a
    recording does not build it).

    :param roadway: the lanes
    :param x: (n,) x. Units: m
    :param y: (n,) y. Units: m
    :param spacing: resampling step. Units: m
    :return: ``(t, lane_heading, width)``, each (n,): offset (positive left), lane heading (rad) and width (m)
    """
    pts, heads, widths = [], [], []
    for lane in roadway.lanes:  # once per lane
        c = lane.centerline
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
        ss = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
        p = np.stack([np.interp(ss, s, c[:, 0]), np.interp(ss, s, c[:, 1])], axis=1)
        pts.append(p)
        heads.append(np.arctan2(*_directions(p)[:, ::-1].T))
        widths.append(np.interp(ss, s, lane.width))
    allp = np.concatenate(pts)
    _, k = cKDTree(allp).query(np.stack([x, y], axis=1))
    h = np.concatenate(heads)[k]
    dx, dy = x - allp[k, 0], y - allp[k, 1]
    t = np.cos(h) * dy - np.sin(h) * dx
    return t, h, np.concatenate(widths)[k]
