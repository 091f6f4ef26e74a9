"""The 66 PS-GAIL observation features of the paper, for many vehicles of many scenes in one vectorised call.

Vehicles are given as flat arrays with a ``group`` id: vehicles only see others of their own group (one group is one
simulated scene instance, or one frame of a recording during expert extraction). Lidar and collisions are computed on a
dense (egos, members of their group) table and leaders by one sort over (group, lane, s), so no Python loop runs over
vehicles or groups.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sb3_psgail.sim import kernels
from sb3_psgail.sim.config import ObservationConfig
from sb3_psgail.datatypes.operations import group_table, wrap_angle
from sb3_psgail.datatypes.roadway import Frenet

FEATURE_NAMES: tuple[str, ...] = (
    "relative_offset",
    "relative_heading",
    "velocity",
    "length",
    "width",
    "lane_curvature",
    "markerdist_left",
    "markerdist_right",
    "accel",
    "jerk",
    "turn_rate_global",
    "angular_rate_global",
    "turn_rate_frenet",
    "angular_rate_frenet",
    "timegap",
    "timegap_is_avail",
    "time_to_collision",
    "time_to_collision_is_avail",
    "is_colliding",
    "out_of_lane",
    "negative_velocity",
    "distance_road_edge_left",
    "distance_road_edge_right",
    *(f"lidar_{k}" for k in range(1, 21)),
    *(f"rangerate_lidar_{k}" for k in range(1, 21)),
    "fore_fore_dist",
    "fore_fore_relative_vel",
    "fore_fore_accel",
)
assert len(FEATURE_NAMES) == 66
#: Column of each feature in the observation.
FEATURE_INDEX: dict[str, int] = {name: i for i, name in enumerate(FEATURE_NAMES)}
NUM_FEATURES = len(FEATURE_NAMES)


class VehicleSnapshot(NamedTuple):
    """Every vehicle of every group at one instant; all fields (num_vehicles,) unless noted."""

    x: np.ndarray
    """Centre x. Units: m"""
    y: np.ndarray
    """Centre y. Units: m"""
    heading: np.ndarray
    """Units: rad"""
    speed: np.ndarray
    """Units: m/s"""
    length: np.ndarray
    """Units: m"""
    width: np.ndarray
    """Units: m"""
    present: np.ndarray
    """bool; absent vehicles are invisible to all others (their other fields are ignored)"""
    group: np.ndarray
    """int64 >= 0; vehicles interact only within their group"""
    prev_speed: np.ndarray
    """(num_vehicles, 2) speed one and two frames before. Units: m/s"""
    prev_heading: np.ndarray
    """(num_vehicles, 2) heading one and two frames before. Units: rad"""
    prev_phi: np.ndarray
    """(num_vehicles, 2) heading relative to the lane one and two frames before. Units: rad"""
    prev_valid: np.ndarray
    """(num_vehicles, 2) bool; False where the vehicle was absent then (the differences read 0)"""


def _ray_box(ox: np.ndarray, oy: np.ndarray, dx: np.ndarray, dy: np.ndarray, hl: np.ndarray, hw: np.ndarray) -> np.ndarray:
    """Distance along rays (in each box's own frame) to axis-aligned boxes centred at the origin (slab method).

    A direction component of exactly 0 is nudged to 1e-300 so that the slab bounds become ±inf with the right sign,
    which keeps a parallel ray inside or outside its slab without special cases.

    :return: distance >= 0 where the ray hits, inf elsewhere; 0 when the origin is inside the box
    """
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        inv_x = 1.0 / np.where(dx == 0, 1e-300, dx)
        inv_y = 1.0 / np.where(dy == 0, 1e-300, dy)
        # min/max of (±hl - ox) / dx without a branch: centre term ∓ half-extent term
        cx, ex = -ox * inv_x, hl * np.abs(inv_x)
        cy, ey = -oy * inv_y, hw * np.abs(inv_y)
        tmin = np.maximum(cx - ex, cy - ey)
        tmax = np.minimum(cx + ex, cy + ey)
    hit = (tmin <= tmax) & (tmax >= 0)
    return np.where(hit, np.maximum(tmin, 0.0), np.inf)


def boxes_overlap(
    ax: np.ndarray,
    ay: np.ndarray,
    ah: np.ndarray,
    al: np.ndarray,
    aw: np.ndarray,
    bx: np.ndarray,
    by: np.ndarray,
    bh: np.ndarray,
    bl: np.ndarray,
    bw: np.ndarray,
) -> np.ndarray:
    """Oriented-box overlap by the separating-axis test, broadcast over all arguments.

    :param ax: centre x of boxes a (and so on: centre y, heading, length, width; then the same for boxes b)
    :return: bool, True where the boxes overlap (touching counts as overlap)
    """
    dx, dy = bx - ax, by - ay
    ca, sa, cb, sb = np.cos(ah), np.sin(ah), np.cos(bh), np.sin(bh)
    # half extents along each box's own axes
    hal, haw, hbl, hbw = al / 2, aw / 2, bl / 2, bw / 2
    separated = np.zeros(np.broadcast(dx, ah, bh).shape, dtype=bool)
    for axx, axy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        dist = np.abs(dx * axx + dy * axy)
        ra = hal * np.abs(ca * axx + sa * axy) + haw * np.abs(-sa * axx + ca * axy)
        rb = hbl * np.abs(cb * axx + sb * axy) + hbw * np.abs(-sb * axx + cb * axy)
        separated |= dist > ra + rb
    return ~separated


def compute_features(
    snap: VehicleSnapshot,
    frenet: Frenet,
    ego: np.ndarray,
    dt: float,
    config: ObservationConfig | None = None,
) -> np.ndarray:
    """The NUM_FEATURES (66) observation features for the ego vehicles, against all present vehicles of their groups.

    :param snap: every vehicle at this instant (num_vehicles,)
    :param frenet: projection of every vehicle onto its roadway (entries of absent vehicles are ignored)
    :param ego: (num_egos,) indices of the vehicles to observe; they must be present
    :param dt: frame period used for the backward differences. Units: s
    :param config: observation settings
    :return: (num_egos, NUM_FEATURES) float64 features in :data:`FEATURE_NAMES` order
    """
    config = config or ObservationConfig()
    # the compiled twin of the code below (sim/kernels.py), for the 66-column layout of 20 beams
    if config.lidar_beams == 20 and kernels.active_backend() == "numba":
        return kernels.compute_features(snap, frenet, ego, dt, config)
    ego = np.asarray(ego, dtype=np.int64)
    num_egos = len(ego)
    out = np.empty((num_egos, NUM_FEATURES))
    if num_egos == 0:
        return out
    f = FEATURE_INDEX
    phi = wrap_angle(snap.heading - frenet.lane_heading)
    # ---- ego and lane geometry (1-8)
    t = frenet.t[ego]
    half_w = frenet.width[ego] / 2
    v = snap.speed[ego]
    out[:, f["relative_offset"]] = t
    out[:, f["relative_heading"]] = phi[ego]
    out[:, f["velocity"]] = v
    out[:, f["length"]] = snap.length[ego]
    out[:, f["width"]] = snap.width[ego]
    out[:, f["lane_curvature"]] = frenet.curvature[ego]
    out[:, f["markerdist_left"]] = half_w - t
    out[:, f["markerdist_right"]] = half_w + t
    # ---- temporal differences (9-14); 0 where the history is missing
    v1 = snap.prev_valid[ego, 0]
    v2 = v1 & snap.prev_valid[ego, 1]
    for cur, prev, first, second, wrap in (
        (snap.speed, snap.prev_speed, "accel", "jerk", False),
        (snap.heading, snap.prev_heading, "turn_rate_global", "angular_rate_global", True),
        (phi, snap.prev_phi, "turn_rate_frenet", "angular_rate_frenet", True),
    ):
        d1 = cur[ego] - prev[ego, 0]
        d2 = prev[ego, 0] - prev[ego, 1]
        if wrap:
            d1, d2 = wrap_angle(d1), wrap_angle(d2)
        out[:, f[first]] = np.where(v1, d1 / dt, 0.0)
        out[:, f[second]] = np.where(v2, (d1 - d2) / dt**2, 0.0)
    # ---- neighbours: dense (egos, members of their group) table
    table, _ = group_table(snap.group, snap.present)
    members = table[snap.group[ego]]  # (E, M)
    _leader_features(out, snap, frenet, ego, dt, config)
    _lidar_and_collision(out, snap, ego, members, config)
    # ---- flags and road edges (20-23)
    out[:, f["out_of_lane"]] = (
        (out[:, f["markerdist_left"]] < -config.out_of_lane_margin)
        | (out[:, f["markerdist_right"]] < -config.out_of_lane_margin)
    ).astype(np.float64)
    out[:, f["negative_velocity"]] = (v < 0).astype(np.float64)
    out[:, f["distance_road_edge_left"]] = frenet.to_left_edge[ego] - t
    out[:, f["distance_road_edge_right"]] = frenet.to_right_edge[ego] + t
    return out


def find_leaders(
    group: np.ndarray, lane: np.ndarray, s: np.ndarray, present: np.ndarray, max_distance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest vehicle ahead in the same lane and group, for every present vehicle at once.

    Vehicles are sorted by (group, lane, s); a vehicle's leader is the first one after the run of vehicles that share
    its group, lane and s (ties in s are not leaders of each other; among tied leaders the lowest index wins).

    :param group: (num_vehicles,) int group id
    :param lane: (num_vehicles,) global lane index
    :param s: (num_vehicles,) arc length along the lane. Units: m
    :param present: (num_vehicles,) bool; absent vehicles neither have nor are leaders
    :param max_distance: search reach along the lane. Units: m
    :return: ``leader`` (num_vehicles,) index or -1 and ``ds`` (num_vehicles,) centre-to-centre distance along the
        lane (inf where none)
    """
    n = len(group)
    leader = np.full(n, -1, dtype=np.int64)
    ds = np.full(n, np.inf)
    idx = np.flatnonzero(present)
    if len(idx) == 0:
        return leader, ds
    order = idx[np.lexsort((idx, s[idx], lane[idx], group[idx]))]
    g, ln, ss = group[order], lane[order], s[order]
    new_run = np.ones(len(order), dtype=bool)
    new_run[1:] = (g[1:] != g[:-1]) | (ln[1:] != ln[:-1]) | (ss[1:] != ss[:-1])
    run_start = np.flatnonzero(new_run)
    # first sorted position after each vehicle's run of equal (group, lane, s)
    nxt = np.append(run_start[1:], len(order))[np.cumsum(new_run) - 1]
    nxt_c = np.minimum(nxt, len(order) - 1)
    d = ss[nxt_c] - ss
    ok = (nxt < len(order)) & (g[nxt_c] == g) & (ln[nxt_c] == ln) & (d <= max_distance)
    leader[order] = np.where(ok, order[nxt_c], -1)
    ds[order] = np.where(ok, d, np.inf)
    return leader, ds


def _leader_features(
    out: np.ndarray,
    snap: VehicleSnapshot,
    frenet: Frenet,
    ego: np.ndarray,
    dt: float,
    config: ObservationConfig,
) -> None:
    """Timegap, time-to-collision (15-18) and the fore-fore features (64-66), written into ``out``."""
    f = FEATURE_INDEX
    censor = config.censor_time
    leaders, dist = find_leaders(snap.group, frenet.lane, frenet.s, snap.present, config.leader_max_distance)
    leader, ds = leaders[ego], dist[ego]
    has = leader >= 0
    lead = np.where(has, leader, 0)
    v = snap.speed[ego]
    gap = np.maximum(ds - (snap.length[ego] + snap.length[lead]) / 2, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        timegap = np.where(v > 0, gap / v, censor)
        closing = v - snap.speed[lead]
        ttc = np.where(closing > 0, gap / closing, censor)
    out[:, f["timegap"]] = np.where(has, np.clip(timegap, 0.0, censor), censor)
    out[:, f["timegap_is_avail"]] = (~has).astype(np.float64) if config.timegap_flag_missing else 0.0
    ttc_ok = has & (closing > 0)
    out[:, f["time_to_collision"]] = np.where(ttc_ok, np.clip(ttc, 0.0, censor), censor)
    out[:, f["time_to_collision_is_avail"]] = (~ttc_ok).astype(np.float64)
    # the leader's leader: the leader of the leader, in the same lane and group
    ff, ds2 = leaders[lead], dist[lead]
    has_ff = has & (ff >= 0)
    ffi = np.where(has_ff, ff, 0)
    gap2 = np.maximum(ds2 - (snap.length[lead] + snap.length[ffi]) / 2, 0.0)
    ff_accel = np.where(snap.prev_valid[ffi, 0], (snap.speed[ffi] - snap.prev_speed[ffi, 0]) / dt, 0.0)
    miss_d, miss_v, miss_a = config.fore_fore_missing
    out[:, f["fore_fore_dist"]] = np.where(has_ff, gap + gap2, miss_d)
    out[:, f["fore_fore_relative_vel"]] = np.where(has_ff, snap.speed[ffi] - v, miss_v)
    out[:, f["fore_fore_accel"]] = np.where(has_ff, ff_accel, miss_a)


def _lidar_and_collision(
    out: np.ndarray, snap: VehicleSnapshot, ego: np.ndarray, members: np.ndarray, config: ObservationConfig
) -> None:
    """Lidar ranges and range rates (24-63) against oriented boxes, and is_colliding (19), written into ``out``."""
    f = FEATURE_INDEX
    n_beams = config.lidar_beams
    rng = config.lidar_range
    m = np.where(members >= 0, members, 0)
    valid = (members >= 0) & (members != ego[:, None])
    dx = snap.x[m] - snap.x[ego, None]
    dy = snap.y[m] - snap.y[ego, None]
    half_diag = np.hypot(snap.length, snap.width) / 2
    # only vehicles whose box reaches within lidar range can be hit or touched: a sparse list of (ego, other) pairs
    reach = valid & (dx * dx + dy * dy <= (rng + half_diag[m]) ** 2)
    pe, pc = np.nonzero(reach)  # ego row, column in members
    other = m[pe, pc]
    pdx, pdy = dx[pe, pc], dy[pe, pc]
    # collision: separating-axis test on the pairs whose circumscribed circles touch
    near = pdx * pdx + pdy * pdy <= (half_diag[ego[pe]] + half_diag[other]) ** 2
    colliding = np.zeros(len(ego))
    if near.any():
        a, b = ego[pe[near]], other[near]
        overlap = boxes_overlap(
            snap.x[a], snap.y[a], snap.heading[a], snap.length[a], snap.width[a],
            snap.x[b], snap.y[b], snap.heading[b], snap.length[b], snap.width[b],
        )  # fmt: skip
        colliding[pe[near][overlap]] = 1.0
    out[:, f["is_colliding"]] = colliding
    # lidar: beam k at -π + k·2π/n relative to the ego heading (beam n/2 straight ahead)
    ranges, hit_vehicle = _cast_beams(snap, ego, pe, other, pdx, pdy, n_beams)
    hit = ranges <= rng
    out[:, f["lidar_1"] : f["lidar_1"] + n_beams] = np.where(hit, ranges, rng)
    # range rate: relative velocity of the hit vehicle projected on the beam direction (negative = closing)
    hv = np.where(hit, hit_vehicle, ego[:, None])  # (E, B)
    beam = -np.pi + np.arange(1, n_beams + 1) * (2 * np.pi / n_beams)
    world = snap.heading[ego, None] + beam[None, :]
    rvx = snap.speed[hv] * np.cos(snap.heading[hv]) - (snap.speed[ego] * np.cos(snap.heading[ego]))[:, None]
    rvy = snap.speed[hv] * np.sin(snap.heading[hv]) - (snap.speed[ego] * np.sin(snap.heading[ego]))[:, None]
    out[:, f["rangerate_lidar_1"] : f["rangerate_lidar_1"] + n_beams] = np.where(
        hit, rvx * np.cos(world) + rvy * np.sin(world), 0.0
    )


def _cast_beams(
    snap: VehicleSnapshot,
    ego: np.ndarray,
    pe: np.ndarray,
    other: np.ndarray,
    pdx: np.ndarray,
    pdy: np.ndarray,
    n_beams: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Range of every beam to the nearest box, testing only the beams inside each box's angular span.

    A ray from outside a convex box can only hit it when its direction lies within the angle the box subtends, so
    each (ego, other) pair is tested against the few beams of that span (usually 0-2 of 20; the span is bounded by the
    box's circumscribed circle) instead of all of them; the result is exact. A box containing the ego centre is hit
    by every beam at range 0.

    :param ego: (E,) ego vehicle indices
    :param pe: (P,) row in ``ego`` of each pair
    :param other: (P,) vehicle index of the other vehicle of each pair
    :param pdx: (P,) other centre minus ego centre, x (``pdy``: y). Units: m
    :param n_beams: number of beams
    :return: ``ranges`` (E, B), inf where nothing is hit, and ``hit_vehicle`` (E, B) index of the vehicle hit (-1 if none)
    """
    num_egos = len(ego)
    step = 2 * np.pi / n_beams
    ranges = np.full((num_egos, n_beams), np.inf)
    hit_vehicle = np.full((num_egos, n_beams), -1, dtype=np.int64)
    if len(pe) == 0:
        return ranges, hit_vehicle
    psi = snap.heading[other]
    cpsi, spsi = np.cos(psi), np.sin(psi)
    hl, hw = snap.length[other] / 2, snap.width[other] / 2
    # angular span bounded by the box's circumscribed circle (a superset of the box's own span, so still exact)
    dist = np.hypot(pdx, pdy)
    radius = np.hypot(hl, hw)
    with np.errstate(divide="ignore", invalid="ignore"):
        half_span = np.where(dist > radius, np.arcsin(np.minimum(radius / dist, 1.0)), np.pi)
    ego_heading = snap.heading[ego[pe]]
    centre = wrap_angle(np.arctan2(pdy, pdx) - ego_heading)  # relative to the ego heading
    # the ego centre in the box frame; inside means every beam reads 0
    ox = -(pdx * cpsi + pdy * spsi)
    oy = -(-pdx * spsi + pdy * cpsi)
    inside = (np.abs(ox) <= hl) & (np.abs(oy) <= hw)
    k_lo = np.ceil((centre - half_span - 1e-9 + np.pi) / step).astype(np.int64)
    k_hi = np.floor((centre + half_span + 1e-9 + np.pi) / step).astype(np.int64)
    count = np.where(inside, 0, np.clip(k_hi - k_lo + 1, 0, n_beams))
    pair = np.flatnonzero(count)
    if len(pair):
        reps = count[pair]
        tri = np.repeat(pair, reps)  # one entry per (pair, beam) triple
        offset = np.arange(len(tri)) - np.repeat(np.cumsum(reps) - reps, reps)
        kb = k_lo[tri] + offset  # beam number, possibly outside 1..n (it wraps)
        rel = ego_heading[tri] + (-np.pi + kb * step) - psi[tri]  # beam direction in the box frame
        d = _ray_box(ox[tri], oy[tri], np.cos(rel), np.sin(rel), hl[tri], hw[tri])
        flat = pe[tri] * n_beams + (kb - 1) % n_beams  # column 0 is beam 1
        # nearest hit per (ego, beam): sort by cell then distance and keep the first of each cell
        order = np.lexsort((d, flat))
        flat_s = flat[order]
        first = np.r_[True, flat_s[1:] != flat_s[:-1]]
        ranges.ravel()[flat_s[first]] = d[order][first]
        hit_vehicle.ravel()[flat_s[first]] = other[tri[order][first]]
    if inside.any():
        ranges[pe[inside]] = 0.0
        hit_vehicle[pe[inside]] = other[inside][:, None]
    return ranges, hit_vehicle
