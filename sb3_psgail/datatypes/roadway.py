"""Lane geometry and vectorised Frenet projection.

A :class:`Roadway` is a set of lanes, each a centreline polyline (in driving direction) with a width at every vertex
and, optionally, the indices of its left and right neighbours. Loaders (NGSIM, CommonRoad, synthetic) build it; the
simulator only projects points onto it. :class:`RoadwayBatch` packs several roadways so that vehicles of many scenes
are projected in one call. Everything here is numpy.

Sign conventions: the lateral offset ``t`` is positive to the left of the centreline (counter-clockwise of the
driving direction); headings are radians counter-clockwise from the x axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sb3_psgail.datatypes.operations import wrap_angle

#: Vertices closer than this to the previous kept vertex are dropped when a lane is packed. Units: m
MIN_VERTEX_SPACING = 0.5
#: Side of the square cells of the projection grid. Units: m
GRID_CELL = 5.0
#: Points farther than this from every centreline segment of a cell's candidates fall back to brute force. Units: m
GRID_MARGIN = 10.0
#: Rows per chunk of the nearest-segment search (bounds the (rows, candidates) temporaries).
_NEAREST_CHUNK = 8192
#: Road edges are found once per segment end by probing outwards every EDGE_COARSE_STEP up to EDGE_REACH, then
#: refining to EDGE_STEP. Units: m
EDGE_COARSE_STEP = 0.5
EDGE_STEP = 0.01
EDGE_REACH = 30.0


@dataclass(frozen=True)
class Lane:
    """One lane: a centreline polyline with a width at each vertex.

    :param centerline: (num_points, 2) float64 vertices in driving order. Units: m
    :param width: (num_points,) float64 lane width at each vertex, > 0. Units: m
    :param left: index of the lane to the left (same driving direction) in the roadway, -1 if none
    :param right: index of the lane to the right, -1 if none
    :param lane_id: the source's name for the lane (lanelet ids, NGSIM Lane_ID, ...)
    """

    centerline: np.ndarray
    width: np.ndarray
    left: int = -1
    right: int = -1
    lane_id: str = ""

    def __post_init__(self) -> None:
        c = np.asarray(self.centerline, dtype=np.float64)
        w = np.asarray(self.width, dtype=np.float64)
        if w.ndim == 0:
            w = np.full(len(c), float(w))
        if c.ndim != 2 or c.shape[1] != 2 or len(c) < 2:
            raise ValueError(f"lane {self.lane_id!r}: centerline must have shape (num_points >= 2, 2), got {c.shape}")
        if w.shape != (len(c),):
            raise ValueError(f"lane {self.lane_id!r}: width must have shape ({len(c)},), got {w.shape}")
        if not (np.isfinite(c).all() and np.isfinite(w).all()):
            raise ValueError(f"lane {self.lane_id!r}: centerline and width must be finite")
        if (w <= 0).any():
            raise ValueError(f"lane {self.lane_id!r}: width must be > 0 m, got min {w.min():.3f}")
        seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
        if seg.sum() <= 0:
            raise ValueError(f"lane {self.lane_id!r}: centerline has zero length")
        object.__setattr__(self, "centerline", c)
        object.__setattr__(self, "width", w)

    @property
    def length(self) -> float:
        """Arc length of the centreline. Units: m"""
        return float(np.linalg.norm(np.diff(self.centerline, axis=0), axis=1).sum())


class Frenet(NamedTuple):
    """Projection of points onto their nearest lane; every field has the shape of the projected points."""

    lane: np.ndarray
    """Global lane index (into :attr:`RoadwayBatch.lanes`), int64."""
    s: np.ndarray
    """Arc length along the lane. Units: m"""
    t: np.ndarray
    """Signed lateral offset from the centreline, positive to the left. Units: m"""
    lane_heading: np.ndarray
    """Heading of the lane at the projection. Units: rad"""
    curvature: np.ndarray
    """Curvature of the centreline at the projection (positive turning left). Units: 1/m"""
    width: np.ndarray
    """Lane width at the projection. Units: m"""
    to_left_edge: np.ndarray
    """Distance from the centreline to the left road edge, along the normal (>= width / 2). Units: m"""
    to_right_edge: np.ndarray
    """Distance from the centreline to the right road edge (>= width / 2). Units: m"""


def _simplify(points: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop vertices closer than :data:`MIN_VERTEX_SPACING` to the last kept one (always keeping both ends)."""
    keep = [0]
    last = points[0]
    for i in range(1, len(points) - 1):  # build time only, once per lane
        if np.hypot(*(points[i] - last)) >= MIN_VERTEX_SPACING:
            keep.append(i)
            last = points[i]
    if np.hypot(*(points[-1] - points[keep[-1]])) < 1e-9 and len(keep) > 1:
        keep.pop()
    keep.append(len(points) - 1)
    idx = np.asarray(keep)
    return points[idx], width[idx]


@dataclass(frozen=True)
class Roadway:
    """A set of lanes of one recording.

    :param lanes: the lanes; neighbour indices refer to positions in this tuple
    :param name: where the geometry came from (for messages)
    """

    lanes: tuple[Lane, ...]
    name: str = ""
    _batch: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.lanes) == 0:
            raise ValueError(f"roadway {self.name!r}: needs at least one lane")
        object.__setattr__(self, "lanes", tuple(self.lanes))
        n = len(self.lanes)
        for i, lane in enumerate(self.lanes):
            for side in ("left", "right"):
                j = getattr(lane, side)
                if not -1 <= j < n or j == i:
                    raise ValueError(f"roadway {self.name!r}: lane {i} has {side} neighbour {j}, expected -1 or 0..{n - 1}")

    @property
    def num_lanes(self) -> int:
        return len(self.lanes)

    @property
    def batch(self) -> RoadwayBatch:
        """This roadway alone, packed for projection (built once, on first use)."""
        if not self._batch:
            self._batch.append(RoadwayBatch((self,)))
        return self._batch[0]

    def project(self, x: np.ndarray, y: np.ndarray) -> Frenet:
        """Project points onto their nearest lane of this roadway.

        :param x: (...,) x coordinates. Units: m
        :param y: (...,) y coordinates, same shape. Units: m
        :return: the Frenet frame of every point, with lane indices local to this roadway
        """
        x = np.asarray(x, dtype=np.float64)
        return self.batch.project(np.zeros(x.shape, dtype=np.int64), x, np.asarray(y, dtype=np.float64))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all centrelines, widened by the widest lane. Units: m"""
        pts = np.concatenate([ln.centerline for ln in self.lanes])
        w = max(float(ln.width.max()) for ln in self.lanes)
        lo, hi = pts.min(axis=0) - w, pts.max(axis=0) + w
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class RoadwayBatch:
    """Several roadways packed into flat segment arrays and one projection grid.

    Lanes of roadway ``r`` get global indices ``lane_offset[r] ... lane_offset[r + 1] - 1``; a point is only ever
    projected onto lanes of the roadway it is tagged with.

    :param roadways: the roadways to pack
    """

    def __init__(self, roadways: tuple[Roadway, ...] | list[Roadway]) -> None:
        self.roadways = tuple(roadways)
        p0s, d_s, s0s, w0s, w1s, h0s, h1s, k0s, k1s, lanes_of_seg, roads_of_seg = ([] for _ in range(11))
        lane_offset = [0]
        self.lane_length: list[float] = []
        for r, road in enumerate(self.roadways):
            for i, lane in enumerate(road.lanes):
                pts, w = _simplify(lane.centerline, lane.width)
                d = np.diff(pts, axis=0)  # (m-1, 2)
                seg_len = np.linalg.norm(d, axis=1)
                ok = seg_len > 1e-9
                d, seg_w0, seg_w1, p0 = d[ok], w[:-1][ok], w[1:][ok], pts[:-1][ok]
                seg_len = seg_len[ok]
                seg_h = np.arctan2(d[:, 1], d[:, 0])
                # vertex headings: mean direction of the adjacent segments, unwrapped so interpolation is smooth
                seg_h = np.unwrap(seg_h)
                vh = np.concatenate([[seg_h[0]], (seg_h[:-1] + seg_h[1:]) / 2, [seg_h[-1]]])
                # vertex curvature: heading change over the mean adjacent segment length
                vk = np.zeros(len(seg_h) + 1)
                if len(seg_h) > 1:
                    vk[1:-1] = np.diff(seg_h) / ((seg_len[:-1] + seg_len[1:]) / 2)
                p0s.append(p0)
                d_s.append(d)
                s0s.append(np.concatenate([[0.0], np.cumsum(seg_len)[:-1]]))
                w0s.append(seg_w0)
                w1s.append(seg_w1)
                h0s.append(vh[:-1])
                h1s.append(vh[1:])
                k0s.append(vk[:-1])
                k1s.append(vk[1:])
                lanes_of_seg.append(np.full(len(d), lane_offset[-1] + i))
                roads_of_seg.append(np.full(len(d), r))
                self.lane_length.append(float(seg_len.sum()))
            lane_offset.append(lane_offset[-1] + road.num_lanes)
        self.lane_offset = np.asarray(lane_offset)
        self.lane_road = np.repeat(np.arange(len(self.roadways)), np.diff(self.lane_offset))
        self.seg_p0 = np.concatenate(p0s)  # (S, 2)
        self.seg_d = np.concatenate(d_s)  # (S, 2)
        self.seg_len2 = (self.seg_d**2).sum(axis=1)
        self.seg_len = np.sqrt(self.seg_len2)
        self.seg_s0 = np.concatenate(s0s)
        self.seg_w = np.stack([np.concatenate(w0s), np.concatenate(w1s)], axis=1)  # (S, 2) width at both ends
        self.seg_h = np.stack([np.concatenate(h0s), np.concatenate(h1s)], axis=1)
        self.seg_k = np.stack([np.concatenate(k0s), np.concatenate(k1s)], axis=1)
        self.seg_lane = np.concatenate(lanes_of_seg)
        self.seg_road = np.concatenate(roads_of_seg)
        self._build_grid()
        # road edges at both ends of every segment, found once by walking outwards over the lanes
        self.seg_edge = self._find_edges()  # (S, 2 ends, 2 sides [left, right])

    @property
    def num_lanes(self) -> int:
        return int(self.lane_offset[-1])

    # ----------------------------------------------------------------------------------------------------------
    # projection grid
    def _build_grid(self) -> None:
        """Per roadway, a grid of square cells each listing the segments within reach of the cell."""
        ends = np.concatenate([self.seg_p0, self.seg_p0 + self.seg_d])
        road2 = np.concatenate([self.seg_road, self.seg_road])
        self.grid_origin = np.zeros((len(self.roadways), 2))
        self.grid_shape = np.zeros((len(self.roadways), 2), dtype=np.int64)
        self.grid_offset = np.zeros(len(self.roadways) + 1, dtype=np.int64)
        tables = []
        reach = GRID_CELL * np.sqrt(0.5) + GRID_MARGIN
        for r in range(len(self.roadways)):  # build time, once per roadway
            pts = ends[road2 == r]
            lo = pts.min(axis=0) - GRID_MARGIN
            hi = pts.max(axis=0) + GRID_MARGIN
            shape = np.maximum(np.ceil((hi - lo) / GRID_CELL).astype(np.int64), 1)
            self.grid_origin[r] = lo
            self.grid_shape[r] = shape
            self.grid_offset[r + 1] = self.grid_offset[r] + shape[0] * shape[1]
            segs = np.flatnonzero(self.seg_road == r)
            ci, cj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
            centres = lo + (np.stack([ci.ravel(), cj.ravel()], axis=1) + 0.5) * GRID_CELL  # (cells, 2)
            for start in range(0, len(centres), 512):  # chunked to bound memory
                c = centres[start : start + 512]
                dist = self._point_segment_distance(c[:, None, :], segs[None, :])  # (chunk, segs)
                near = dist <= reach
                for row in near:
                    tables.append(segs[row])
        width = max(1, max((len(t) for t in tables), default=1))
        table = np.full((len(tables), width), -1, dtype=np.int64)
        for i, t in enumerate(tables):
            table[i, : len(t)] = t
        self.grid_table = table  # (total cells, max candidates), -1 padded

    def _point_segment_distance(self, p: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """Distance between points ``p`` (..., 2) and segments ``seg`` (...,) broadcast together."""
        v = p - self.seg_p0[seg]
        u = np.clip((v * self.seg_d[seg]).sum(-1) / self.seg_len2[seg], 0.0, 1.0)
        q = v - u[..., None] * self.seg_d[seg]
        return np.sqrt((q**2).sum(-1))

    def _candidates(self, road: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(n, max candidates) segment indices for flat points, -1 padded; rows of -1 only mean off-grid."""
        cell = np.floor((np.stack([x, y], axis=-1) - self.grid_origin[road]) / GRID_CELL).astype(np.int64)
        shape = self.grid_shape[road]
        inside = (cell >= 0).all(axis=1) & (cell < shape).all(axis=1)
        flat = self.grid_offset[road] + cell[:, 0] * shape[:, 1] + cell[:, 1]
        flat = np.where(inside, flat, 0)
        cand = self.grid_table[flat]
        cand[~inside] = -1
        return cand

    # ----------------------------------------------------------------------------------------------------------
    def project(self, road: np.ndarray, x: np.ndarray, y: np.ndarray) -> Frenet:
        """Project points onto the nearest lane centreline of their roadway.

        :param road: (...,) int roadway index of each point (into :attr:`roadways`)
        :param x: (...,) x coordinates. Units: m
        :param y: (...,) y coordinates. Units: m
        :return: the Frenet frame, every field of shape (...,); lane indices are global
        """
        shape = np.shape(x)
        road = np.broadcast_to(np.asarray(road, dtype=np.int64), shape).ravel()
        px = np.asarray(x, dtype=np.float64).ravel()
        py = np.asarray(y, dtype=np.float64).ravel()
        n = px.size
        if n == 0:
            empty = np.zeros(shape)
            return Frenet(np.zeros(shape, dtype=np.int64), *(empty.copy() for _ in range(7)))
        seg, u, dist = self._nearest(road, px, py, self._candidates(road, px, py))
        # points far from every candidate (off the grid or beyond its margin) are redone against all their segments
        far = dist > GRID_MARGIN
        if far.any():
            idx = np.flatnonzero(far)
            for r in np.unique(road[idx]):  # rare: once per roadway that has far points
                sub = idx[road[idx] == r]
                segs = np.flatnonzero(self.seg_road == r)
                cand = np.broadcast_to(segs, (len(sub), len(segs)))
                seg[sub], u[sub], dist[sub] = self._nearest(road[sub], px[sub], py[sub], cand)
        d = self.seg_d[seg]
        v = np.stack([px, py], axis=1) - self.seg_p0[seg]
        t = (d[:, 0] * v[:, 1] - d[:, 1] * v[:, 0]) / self.seg_len[seg]
        s = self.seg_s0[seg] + u * self.seg_len[seg]
        lin = u[:, None]
        heading = wrap_angle(self.seg_h[seg, 0] * (1 - u) + self.seg_h[seg, 1] * u)
        edge = self.seg_edge[seg, 0] * (1 - lin) + self.seg_edge[seg, 1] * lin
        out = Frenet(
            lane=self.seg_lane[seg],
            s=s,
            t=t,
            lane_heading=heading,
            curvature=self.seg_k[seg, 0] * (1 - u) + self.seg_k[seg, 1] * u,
            width=self.seg_w[seg, 0] * (1 - u) + self.seg_w[seg, 1] * u,
            to_left_edge=edge[:, 0],
            to_right_edge=edge[:, 1],
        )
        return Frenet(*(a.reshape(shape) for a in out))

    def _nearest(
        self, road: np.ndarray, px: np.ndarray, py: np.ndarray, cand: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest of the candidate segments (n, c) of each point: (segment, fraction along it, distance).

        Large inputs are processed in chunks of rows so that the (rows, candidates) temporaries stay small.
        """
        n = len(px)
        if n > _NEAREST_CHUNK:
            seg, u, dist = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
            for start in range(0, n, _NEAREST_CHUNK):
                sl = slice(start, start + _NEAREST_CHUNK)
                seg[sl], u[sl], dist[sl] = self._nearest(road[sl], px[sl], py[sl], cand[sl])
            return seg, u, dist
        valid = cand >= 0
        c = np.where(valid, cand, 0)
        vx = px[:, None] - self.seg_p0[c, 0]
        vy = py[:, None] - self.seg_p0[c, 1]
        dx, dy = self.seg_d[c, 0], self.seg_d[c, 1]
        u = np.clip((vx * dx + vy * dy) / self.seg_len2[c], 0.0, 1.0)
        qx, qy = vx - u * dx, vy - u * dy
        d2 = np.where(valid, qx * qx + qy * qy, np.inf)
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(px))
        return c[rows, best], u[rows, best], np.sqrt(d2[rows, best])

    def _find_edges(self) -> np.ndarray:
        """Distance from each segment end to the left and right road edges, walking outwards along the normal.

        The road surface is the union of all lanes (a point is on the road when its nearest lane holds it within
        half its width); the edge is where that surface first ends. Done once at build time: probes every
        :data:`EDGE_COARSE_STEP` outwards, then refines the first step that leaves the road by bisection to
        :data:`EDGE_STEP`. Both ends of a segment use the normal of that segment.

        :return: (num_segments, 2 ends, 2 sides) distances, left then right. Units: m
        """
        ends = np.stack([self.seg_p0, self.seg_p0 + self.seg_d], axis=1)  # (S, 2, 2)
        half = self.seg_w / 2  # (S, 2)
        tangent = self.seg_d / self.seg_len[:, None]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # left normal (S, 2)
        # one probe ray per (segment, end, side): origin, direction and the road it belongs to
        origin = np.repeat(ends.reshape(-1, 2), 2, axis=0)  # (S * 2 ends * 2 sides, 2)
        sign = np.tile([1.0, -1.0], 2 * len(self.seg_p0))
        direction = np.repeat(np.repeat(normal, 2, axis=0), 2, axis=0) * sign[:, None]
        start = np.repeat(half.reshape(-1), 2)
        road = np.repeat(self.seg_road, 4)
        coarse = np.arange(EDGE_COARSE_STEP, EDGE_REACH + EDGE_COARSE_STEP, EDGE_COARSE_STEP)  # (K,)
        # walk outwards; a ray stops being probed once it has left the road (most leave within a few lanes)
        lo = np.zeros(len(origin))
        hi = np.zeros(len(origin))
        active = np.arange(len(origin))
        for step in coarse:
            inside = self._on_road(road[active], origin[active] + direction[active] * (start[active] + step)[:, None])
            lo[active[inside]] = step
            hi[active[~inside]] = step
            active = active[inside]
            if len(active) == 0:
                break
        hi[active] = lo[active]  # never left the road within EDGE_REACH
        while (hi - lo).max(initial=0.0) > EDGE_STEP:  # bisection on the rays that left the road
            mid = (lo + hi) / 2
            inside = self._on_road(road, origin + direction * (start + mid)[:, None])
            lo = np.where(inside, mid, lo)
            hi = np.where(inside, hi, mid)
        # the edge lies in [lo, hi]; from the last point on the road, the rest of its lane's half-width finishes the
        # walk (exact for a ray across straight lanes), bounded by hi
        p = origin + direction * (start + lo)[:, None]
        seg, u, dist = self._nearest(road, p[:, 0], p[:, 1], self._candidates(road, p[:, 0], p[:, 1]))
        w = self.seg_w[seg, 0] * (1 - u) + self.seg_w[seg, 1] * u
        rest = np.clip(w / 2 - dist, 0.0, hi - lo)
        return (start + lo + rest).reshape(len(self.seg_p0), 2, 2)

    def on_road(self, road: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points lie on the road surface (within half the width of their nearest lane), from the grid alone.

        Cheap for points far from the road (no brute-force fallback: a point with no lane within reach is off the road).

        :param road: (n,) roadway index of each point
        :param x: (n,) x coordinates. Units: m
        :param y: (n,) y coordinates. Units: m
        :return: (n,) bool
        """
        return self._on_road(np.asarray(road, dtype=np.int64), np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1))

    def _on_road(self, road: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Whether each point lies within half the width of its nearest lane. ``points`` (n, 2), ``road`` (n,)."""
        cand = self._candidates(road, points[:, 0], points[:, 1])
        out = np.zeros(len(points), dtype=bool)
        near = np.flatnonzero((cand >= 0).any(axis=1))  # a point with no candidate segment is off the road
        seg, u, dist = self._nearest(road[near], points[near, 0], points[near, 1], cand[near])
        w = self.seg_w[seg, 0] * (1 - u) + self.seg_w[seg, 1] * u
        out[near] = dist <= w / 2 + 1e-6
        return out
