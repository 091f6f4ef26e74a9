"""Numba kernels of the simulator's hot path: the 66 features and the Frenet projection (imported only by ``kernels``).

Each kernel computes, element by element, the formulas of the numpy reference (``features.compute_features``,
``RoadwayBatch.project``, ``dynamics.forward``) in the same order of floating-point operations, with two exceptions
that cost at most a few ulps (tests hold them within 1e-9): a lidar beam's direction is the rotation of a precomputed
unit vector rather than a fresh sin/cos of the summed angle, and the distance that bounds which beams to test uses
sqrt instead of hypot. Collision, offroad and the other flags are the same arithmetic, so they are identical. Loops replace the
dense (egos, group members) tables of the numpy path: a vehicle's neighbours are the present vehicles of its group,
found by one counting sort per call. ``cache=True`` keeps the compiled code on disk, so only the first run after an
install or an edit pays the compilation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np


def _jit(**options: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``numba.njit(cache=True, **options)``; without numba, the identity, so that this module still imports (every
    module of the package must import on the core install; ``kernels`` only calls these functions when numba loaded)."""
    try:
        import numba
    except ImportError:
        return lambda func: func
    return numba.njit(cache=True, **options)


_PI = np.pi
_TWO_PI = 2 * np.pi


@_jit()
def _wrap(a: float) -> float:
    """``operations.wrap_angle`` for one angle, ``(a + pi) % 2pi - pi``, bit for bit but without the slow fmod.

    numpy's float modulo (Python's) is ``fmod`` (exact) plus ``2pi`` where the signs differ. For ``x = a + pi`` in
    ``[-2pi, 4pi)`` that is: ``x`` itself in ``[0, 2pi)``; ``x - 2pi`` in ``[2pi, 4pi)`` (exact, as fmod, by Sterbenz's
    lemma); ``x + 2pi`` (rounded, as numpy's correction) in ``(-2pi, 0)``. Anything else takes the modulo.
    """
    x = a + _PI
    if 0.0 <= x < _TWO_PI:
        r = x
    elif _TWO_PI <= x < 2 * _TWO_PI:
        r = x - _TWO_PI
    elif -_TWO_PI < x < 0.0:
        r = x + _TWO_PI
    else:
        r = x % _TWO_PI
    return r - _PI


@_jit()
def _ray_box(ox: float, oy: float, dx: float, dy: float, hl: float, hw: float) -> float:
    """``features._ray_box`` for one ray."""
    inv_x = 1.0 / (1e-300 if dx == 0 else dx)
    inv_y = 1.0 / (1e-300 if dy == 0 else dy)
    cx, ex = -ox * inv_x, hl * abs(inv_x)
    cy, ey = -oy * inv_y, hw * abs(inv_y)
    a, b = cx - ex, cy - ey
    tmin = a if a >= b else b
    a, b = cx + ex, cy + ey
    tmax = a if a <= b else b
    if tmin <= tmax and tmax >= 0:
        return tmin if tmin > 0.0 else 0.0
    return np.inf


@_jit()
def _overlap(dx, dy, ca, sa, al, aw, cb, sb, bl, bw) -> bool:  # type: ignore[no-untyped-def]
    """``features.boxes_overlap`` for one pair: b's centre minus a's, the cos and sin of both headings, their sizes."""
    hal, haw, hbl, hbw = al / 2, aw / 2, bl / 2, bw / 2
    for k in range(4):
        if k == 0:
            axx, axy = ca, sa
        elif k == 1:
            axx, axy = -sa, ca
        elif k == 2:
            axx, axy = cb, sb
        else:
            axx, axy = -sb, cb
        dist = abs(dx * axx + dy * axy)
        ra = hal * abs(ca * axx + sa * axy) + haw * abs(-sa * axx + ca * axy)
        rb = hbl * abs(cb * axx + sb * axy) + hbw * abs(-sb * axx + cb * axy)
        if dist > ra + rb:
            return False
    return True


@_jit()
def _leader(i, members, start, stop, lane, s, max_distance):  # type: ignore[no-untyped-def]
    """``features.find_leaders`` for one vehicle: the nearest strictly ahead in its lane and group (lowest index on a tie).

    :return: (leader index or -1, distance along the lane or inf)
    """
    best, best_s = -1, np.inf
    li, si = lane[i], s[i]
    for m in range(start, stop):  # members are in index order, so a strict < keeps the lowest index of a tie
        j = members[m]
        if lane[j] == li and s[j] > si and s[j] < best_s:
            best, best_s = j, s[j]
    if best >= 0:
        d = best_s - si
        if d <= max_distance:
            return best, d
    return -1, np.inf


@_jit()
def features(  # type: ignore[no-untyped-def]  # noqa: C901  (one pass over each ego's neighbours, kept in one place)
    x, y, heading, speed, length, width, present, group, prev_speed, prev_heading, prev_phi, prev_valid,
    lane, s, t, lane_heading, curvature, lane_width, to_left_edge, to_right_edge, ego, dt, dt2,
    n_beams, lidar_range, censor, leader_max_distance, out_of_lane_margin, timegap_flag_missing,
    miss_d, miss_v, miss_a, out,
):  # fmt: skip
    """All 66 features of the egos into ``out`` (num_egos, 66); the arguments are ``compute_features``' inputs, flat."""
    n = len(x)
    # present vehicles by group (counting sort, index order within a group)
    num_groups = 0
    for i in range(n):
        if group[i] + 1 > num_groups:
            num_groups = group[i] + 1
    first = np.zeros(num_groups + 1, dtype=np.int64)
    for i in range(n):
        if present[i]:
            first[group[i] + 1] += 1
    for g in range(num_groups):
        first[g + 1] += first[g]
    fill = first[:-1].copy()
    members = np.empty(first[num_groups], dtype=np.int64)
    for i in range(n):
        if present[i]:
            members[fill[group[i]]] = i
            fill[group[i]] += 1
    # per-vehicle terms that the pair loop would otherwise recompute (the same expressions, so the same values)
    half_diag = np.empty(n)
    radius = np.empty(n)
    cos_h = np.empty(n)
    sin_h = np.empty(n)
    for i in range(n):
        half_diag[i] = math.hypot(length[i], width[i]) / 2
        radius[i] = math.hypot(length[i] / 2, width[i] / 2)
        cos_h[i] = math.cos(heading[i])
        sin_h[i] = math.sin(heading[i])
    step = _TWO_PI / n_beams
    lidar0, rate0 = 23, 43  # the 66-column layout (20 beams)
    # beam directions relative to the heading, by column (beam k + 1 at -pi + (k + 1) * step): every beam direction
    # below is a rotation of these, so the beam loops need no trigonometric call
    beam_cos = np.empty(n_beams)
    beam_sin = np.empty(n_beams)
    for k in range(n_beams):
        beam_cos[k] = math.cos(-_PI + (k + 1) * step)
        beam_sin[k] = math.sin(-_PI + (k + 1) * step)
    ranges = np.empty(n_beams)
    hit_vehicle = np.empty(n_beams, dtype=np.int64)
    for e in range(len(ego)):
        i = ego[e]
        row = out[e]
        # ---- ego and lane geometry (1-8)
        ti = t[i]
        half_w = lane_width[i] / 2
        v = speed[i]
        phi_i = _wrap(heading[i] - lane_heading[i])
        row[0] = ti
        row[1] = phi_i
        row[2] = v
        row[3] = length[i]
        row[4] = width[i]
        row[5] = curvature[i]
        row[6] = half_w - ti
        row[7] = half_w + ti
        # ---- temporal differences (9-14)
        v1 = prev_valid[i, 0]
        v2 = v1 and prev_valid[i, 1]
        d1 = v - prev_speed[i, 0]
        d2 = prev_speed[i, 0] - prev_speed[i, 1]
        row[8] = d1 / dt if v1 else 0.0
        row[9] = (d1 - d2) / dt2 if v2 else 0.0
        d1 = _wrap(heading[i] - prev_heading[i, 0])
        d2 = _wrap(prev_heading[i, 0] - prev_heading[i, 1])
        row[10] = d1 / dt if v1 else 0.0
        row[11] = (d1 - d2) / dt2 if v2 else 0.0
        d1 = _wrap(phi_i - prev_phi[i, 0])
        d2 = _wrap(prev_phi[i, 0] - prev_phi[i, 1])
        row[12] = d1 / dt if v1 else 0.0
        row[13] = (d1 - d2) / dt2 if v2 else 0.0
        # ---- leader features (15-18, 64-66)
        g0, g1 = first[group[i]], first[group[i] + 1]
        lead, ds = _leader(i, members, g0, g1, lane, s, leader_max_distance)
        has = lead >= 0
        li = lead if has else 0
        gap = ds - (length[i] + length[li]) / 2
        gap = gap if gap > 0.0 else 0.0
        if has:
            tg = gap / v if v > 0 else censor
            row[14] = min(max(tg, 0.0), censor)
        else:
            row[14] = censor
        row[15] = (0.0 if has else 1.0) if timegap_flag_missing else 0.0
        closing = v - speed[li]
        if has and closing > 0:
            row[16] = min(max(gap / closing, 0.0), censor)
            row[17] = 0.0
        else:
            row[16] = censor
            row[17] = 1.0
        ff, ds2 = (-1, np.inf)
        if has:
            ff, ds2 = _leader(li, members, g0, g1, lane, s, leader_max_distance)
        if ff >= 0:
            gap2 = ds2 - (length[li] + length[ff]) / 2
            gap2 = gap2 if gap2 > 0.0 else 0.0
            row[63] = gap + gap2
            row[64] = speed[ff] - v
            row[65] = (speed[ff] - prev_speed[ff, 0]) / dt if prev_valid[ff, 0] else 0.0
        else:
            row[63] = miss_d
            row[64] = miss_v
            row[65] = miss_a
        # ---- neighbours: collision (19) and lidar (24-63)
        for k in range(n_beams):
            ranges[k] = np.inf
            hit_vehicle[k] = -1
        colliding = 0.0
        inside_other = -1
        xi, yi, hi = x[i], y[i], heading[i]
        for m in range(g0, g1):
            j = members[m]
            if j == i:
                continue
            dx = x[j] - xi
            dy = y[j] - yi
            d2 = dx * dx + dy * dy
            if not d2 <= (lidar_range + half_diag[j]) ** 2:
                continue
            if colliding == 0.0 and d2 <= (half_diag[i] + half_diag[j]) ** 2:
                if _overlap(dx, dy, cos_h[i], sin_h[i], length[i], width[i], cos_h[j], sin_h[j], length[j], width[j]):
                    colliding = 1.0
            cpsi, spsi = cos_h[j], sin_h[j]
            hl, hw = length[j] / 2, width[j] / 2
            dist = math.sqrt(d2)  # only bounds the beams to test (numpy: hypot; either is within the 1e-9 margin)
            rj = radius[j]
            half_span = math.asin(min(rj / dist, 1.0)) if dist > rj else _PI
            centre = _wrap(math.atan2(dy, dx) - hi)
            ox = -(dx * cpsi + dy * spsi)
            oy = -(-dx * spsi + dy * cpsi)
            if abs(ox) <= hl and abs(oy) <= hw:
                inside_other = j  # the last one wins, as the numpy fancy assignment
                continue
            k_lo = np.int64(math.ceil((centre - half_span - 1e-9 + _PI) / step))
            k_hi = np.int64(math.floor((centre + half_span + 1e-9 + _PI) / step))
            count = min(max(k_hi - k_lo + 1, 0), n_beams)
            # the ego heading in the box frame: cos and sin of (heading_i - psi) by the angle-difference identities
            c_rel = cos_h[i] * cpsi + sin_h[i] * spsi
            s_rel = sin_h[i] * cpsi - cos_h[i] * spsi
            # no point of the box is nearer than dist - radius: a beam whose best so far (or the range) is nearer cannot
            # change (the numpy path tests it and discards it)
            near_bound = dist - rj
            for off in range(count):
                kb = k_lo + off
                col = (kb - 1) % n_beams
                if near_bound > ranges[col] or near_bound > lidar_range:
                    continue
                # beam direction in the box frame, heading_i + beam - psi (the numpy path calls cos/sin on that sum)
                dir_x = c_rel * beam_cos[col] - s_rel * beam_sin[col]
                dir_y = s_rel * beam_cos[col] + c_rel * beam_sin[col]
                d = _ray_box(ox, oy, dir_x, dir_y, hl, hw)
                if d < ranges[col]:  # strict: the first pair of a tie wins, as the numpy sort
                    ranges[col] = d
                    hit_vehicle[col] = j
        if inside_other >= 0:
            for k in range(n_beams):
                ranges[k] = 0.0
                hit_vehicle[k] = inside_other
        row[18] = colliding
        evx = speed[i] * cos_h[i]
        evy = speed[i] * sin_h[i]
        for k in range(n_beams):
            if ranges[k] <= lidar_range:
                row[lidar0 + k] = ranges[k]
                h = hit_vehicle[k]
                world_x = cos_h[i] * beam_cos[k] - sin_h[i] * beam_sin[k]  # cos and sin of heading_i + beam
                world_y = sin_h[i] * beam_cos[k] + cos_h[i] * beam_sin[k]
                rvx = speed[h] * cos_h[h] - evx
                rvy = speed[h] * sin_h[h] - evy
                row[rate0 + k] = rvx * world_x + rvy * world_y
            else:
                row[lidar0 + k] = lidar_range
                row[rate0 + k] = 0.0
        # ---- flags and road edges (20-23)
        row[19] = 1.0 if (row[6] < -out_of_lane_margin or row[7] < -out_of_lane_margin) else 0.0
        row[20] = 1.0 if v < 0 else 0.0
        row[21] = to_left_edge[i] - ti
        row[22] = to_right_edge[i] + ti


@_jit()
def _nearest_in(px, py, cands, lo, hi, seg_p0, seg_d, seg_len2):  # type: ignore[no-untyped-def]
    """Nearest segment among ``cands[lo:hi]`` (the first of a tie): (segment, fraction, squared distance)."""
    best, best_u, best_d2 = -1, 0.0, np.inf
    for m in range(lo, hi):
        c = cands[m]
        if c < 0:
            continue
        vx = px - seg_p0[c, 0]
        vy = py - seg_p0[c, 1]
        dx, dy = seg_d[c, 0], seg_d[c, 1]
        u = (vx * dx + vy * dy) / seg_len2[c]
        u = min(max(u, 0.0), 1.0)
        qx, qy = vx - u * dx, vy - u * dy
        d2 = qx * qx + qy * qy
        if d2 < best_d2:
            best, best_u, best_d2 = c, u, d2
    return best, best_u, best_d2


@_jit()
def project(  # type: ignore[no-untyped-def]
    road, px, py, grid_origin, grid_shape, grid_offset, grid_table, road_segs, seg_p0, seg_d, seg_len2, seg_len,
    seg_s0, seg_h, seg_k, seg_w, seg_edge, seg_lane, cell_size, margin,
    out_lane, out_s, out_t, out_heading, out_curvature, out_width, out_left, out_right,
):  # fmt: skip
    """``RoadwayBatch.project`` of flat points into the eight ``out_*`` arrays (grid candidates, brute force when far).

    :param road_segs: (num_roads, 2) first and one-past-last segment of each roadway (segments are packed by roadway)
    """
    width = grid_table.shape[1]
    for p in range(len(px)):
        r = road[p]
        x, y = px[p], py[p]
        ci = np.int64(math.floor((x - grid_origin[r, 0]) / cell_size))
        cj = np.int64(math.floor((y - grid_origin[r, 1]) / cell_size))
        seg, u, d2 = -1, 0.0, np.inf
        if 0 <= ci < grid_shape[r, 0] and 0 <= cj < grid_shape[r, 1]:
            cell = grid_offset[r] + ci * grid_shape[r, 1] + cj
            seg, u, d2 = _nearest_in(x, y, grid_table[cell], 0, width, seg_p0, seg_d, seg_len2)
        if seg < 0 or math.sqrt(d2) > margin:  # off the grid, or far from every candidate: all segments of the road
            seg, u, d2 = _nearest_in(x, y, np.arange(road_segs[r, 0], road_segs[r, 1]), 0,
                                     road_segs[r, 1] - road_segs[r, 0], seg_p0, seg_d, seg_len2)  # fmt: skip
        vx = x - seg_p0[seg, 0]
        vy = y - seg_p0[seg, 1]
        out_t[p] = (seg_d[seg, 0] * vy - seg_d[seg, 1] * vx) / seg_len[seg]
        out_s[p] = seg_s0[seg] + u * seg_len[seg]
        out_lane[p] = seg_lane[seg]
        out_heading[p] = _wrap(seg_h[seg, 0] * (1 - u) + seg_h[seg, 1] * u)
        out_curvature[p] = seg_k[seg, 0] * (1 - u) + seg_k[seg, 1] * u
        out_width[p] = seg_w[seg, 0] * (1 - u) + seg_w[seg, 1] * u
        out_left[p] = seg_edge[seg, 0, 0] * (1 - u) + seg_edge[seg, 1, 0] * u
        out_right[p] = seg_edge[seg, 0, 1] * (1 - u) + seg_edge[seg, 1, 1] * u


@_jit()
def forward(x, y, heading, speed, accel, turn_rate, delta, n_substeps, out_x, out_y, out_heading, out_speed):  # type: ignore[no-untyped-def]
    """``dynamics.forward`` into the ``out_*`` arrays: the same Euler sub-steps, element by element."""
    for i in range(len(x)):
        xi, yi, hi, vi = x[i], y[i], heading[i], speed[i]
        for _ in range(n_substeps):
            xi = xi + vi * math.cos(hi) * delta
            yi = yi + vi * math.sin(hi) * delta
            hi = hi + turn_rate[i] * delta
            vi = vi + accel[i] * delta
        out_x[i], out_y[i], out_heading[i], out_speed[i] = xi, yi, _wrap(hi), vi
