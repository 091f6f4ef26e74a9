"""The 66 features of :mod:`sb3_psgail.sim.features` on hand-built cases, and the sparse lidar against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_psgail.testing.scenes import make_straight_roadway
from sb3_psgail.sim.config import ObservationConfig
from sb3_psgail.sim.features import (
    FEATURE_INDEX,
    FEATURE_NAMES,
    VehicleSnapshot,
    boxes_overlap,
    compute_features,
    find_leaders,
)
from sb3_psgail.datatypes.roadway import Frenet, Roadway

F = FEATURE_INDEX
DT = 0.1
LIDAR = slice(F["lidar_1"], F["lidar_1"] + 20)
RANGE_RATE = slice(F["rangerate_lidar_1"], F["rangerate_lidar_1"] + 20)
ROAD3 = make_straight_roadway(num_lanes=3, lane_width=3.7, road_length=400.0)


def snapshot(
    x,
    y,
    heading=0.0,
    speed=20.0,
    length=4.5,
    width=1.9,
    present=True,
    group=0,
    prev_speed=None,
    prev_heading=None,
    prev_phi=None,
    prev_valid=True,
) -> VehicleSnapshot:
    """A snapshot of n vehicles; scalars broadcast. Without a history, the vehicles were in the same state before."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)

    def full(v, dtype=np.float64):
        return np.broadcast_to(np.asarray(v, dtype=dtype), (n,)).copy()

    def hist(v, cur):
        return np.stack([cur, cur], axis=1) if v is None else np.broadcast_to(np.asarray(v, np.float64), (n, 2)).copy()

    heading, speed = full(heading), full(speed)
    return VehicleSnapshot(
        x=x,
        y=full(y),
        heading=heading,
        speed=speed,
        length=full(length),
        width=full(width),
        present=full(present, bool),
        group=full(group, np.int64),
        prev_speed=hist(prev_speed, speed),
        prev_heading=hist(prev_heading, heading),
        prev_phi=hist(prev_phi, heading),  # straight roads along +x: phi equals the heading
        prev_valid=np.broadcast_to(np.asarray(prev_valid, bool), (n, 2)).copy(),
    )


def features(snap: VehicleSnapshot, ego=(0,), road: Roadway = ROAD3, config: ObservationConfig | None = None) -> np.ndarray:
    return compute_features(snap, road.project(snap.x, snap.y), np.asarray(ego), DT, config)


def test_feature_names():
    assert len(FEATURE_NAMES) == 66
    assert FEATURE_NAMES[23] == "lidar_1" and FEATURE_NAMES[43] == "rangerate_lidar_1"
    assert FEATURE_NAMES[-3:] == ("fore_fore_dist", "fore_fore_relative_vel", "fore_fore_accel")


class TestLidarKnownAnswers:
    def test_car_straight_ahead(self):
        # ego at 25 m/s, a 4.5 m car 20 m ahead (centre to centre) at 20 m/s
        obs = features(snapshot([100.0, 120.0], 0.0, speed=[25.0, 20.0]))[0]
        lidar = obs[LIDAR]
        assert lidar[9] == pytest.approx(20.0 - 4.5 / 2)  # beam 10: straight ahead, to the rear bumper
        assert lidar[19] == 50.0  # beam 20: straight back, nothing there
        others = np.delete(np.arange(20), 9)
        np.testing.assert_array_equal(lidar[others], 50.0)
        # closing at 5 m/s along beam 10: negative range rate; 0 where nothing is hit
        assert obs[RANGE_RATE][9] == pytest.approx(-5.0)
        np.testing.assert_array_equal(obs[RANGE_RATE][others], 0.0)

    def test_car_behind_opening(self):
        obs = features(snapshot([100.0, 90.0], 0.0, speed=[25.0, 20.0]))[0]
        assert obs[LIDAR][19] == pytest.approx(10.0 - 2.25)
        # relative velocity -5 m/s along +x, projected on the backward beam: +5 (the gap opens)
        assert obs[RANGE_RATE][19] == pytest.approx(5.0)

    def test_beyond_range_reads_max(self):
        obs = features(snapshot([100.0, 153.0], 0.0))[0]
        np.testing.assert_array_equal(obs[LIDAR], 50.0)
        np.testing.assert_array_equal(obs[RANGE_RATE], 0.0)

    def test_beam_follows_ego_heading(self):
        # ego turned by +90 degrees: the car at +x is now on its right, beam 5 (at -pi/2)
        obs = features(snapshot([100.0, 120.0], [0.0, 0.0], heading=[np.pi / 2, 0.0]))[0]
        assert obs[LIDAR][4] == pytest.approx(20.0 - 2.25)

    def test_absent_and_other_group_are_invisible(self):
        snap = snapshot([100.0, 120.0, 110.0], 0.0, present=[True, False, True], group=[0, 0, 1])
        obs = features(snap)[0]
        np.testing.assert_array_equal(obs[LIDAR], 50.0)
        assert obs[F["is_colliding"]] == 0.0
        assert obs[F["timegap"]] == 30.0


class TestLeader:
    def test_timegap_and_ttc_with_slower_leader(self):
        obs = features(snapshot([100.0, 120.0], 0.0, speed=[25.0, 20.0]))[0]
        gap = 20.0 - 4.5
        assert obs[F["timegap"]] == pytest.approx(gap / 25.0)
        assert obs[F["timegap_is_avail"]] == 0.0
        assert obs[F["time_to_collision"]] == pytest.approx(gap / 5.0)
        assert obs[F["time_to_collision_is_avail"]] == 0.0

    def test_faster_leader_has_no_ttc(self):
        obs = features(snapshot([100.0, 120.0], 0.0, speed=[20.0, 25.0]))[0]
        assert obs[F["timegap"]] == pytest.approx(15.5 / 20.0)
        assert obs[F["time_to_collision"]] == 30.0
        assert obs[F["time_to_collision_is_avail"]] == 1.0

    @pytest.mark.parametrize("flag_missing", [False, True])
    def test_car_beside_is_no_leader(self, flag_missing: bool):
        # the other car is level with the ego in the next lane: no leader in the ego's lane
        snap = snapshot([100.0, 100.0], [0.0, 3.7])
        obs = features(snap, config=ObservationConfig(timegap_flag_missing=flag_missing))[0]
        assert obs[F["timegap"]] == 30.0  # censored
        assert obs[F["timegap_is_avail"]] == (1.0 if flag_missing else 0.0)
        assert obs[F["time_to_collision"]] == 30.0
        assert obs[F["time_to_collision_is_avail"]] == 1.0
        np.testing.assert_array_equal(obs[-3:], [100.0, 0.0, 0.0])
        assert obs[LIDAR][14] == pytest.approx(3.7 - 0.95)  # beam 15 at +pi/2 (left) hits its right side

    def test_timegap_is_censored(self):
        obs = features(snapshot([100.0, 340.0], 0.0, speed=[5.0, 5.0]))[0]  # gap 235.5 m at 5 m/s
        assert obs[F["timegap"]] == 30.0

    def test_fore_fore_without_and_with_leaders_leader(self):
        two = features(snapshot([100.0, 120.0], 0.0, speed=[25.0, 20.0]))[0]
        np.testing.assert_array_equal(two[-3:], [100.0, 0.0, 0.0])
        # leader's leader 30 m ahead of the leader, at 22 m/s, having gone from 21 to 22 m/s in the last step
        snap = snapshot([100.0, 120.0, 150.0], 0.0, speed=[25.0, 20.0, 22.0], prev_speed=[[25, 25], [20, 20], [21, 20]])
        three = features(snap)[0]
        assert three[F["fore_fore_dist"]] == pytest.approx((20.0 - 4.5) + (30.0 - 4.5))
        assert three[F["fore_fore_relative_vel"]] == pytest.approx(22.0 - 25.0)
        assert three[F["fore_fore_accel"]] == pytest.approx((22.0 - 21.0) / DT)
        # the leader is still the nearer car
        assert three[F["timegap"]] == pytest.approx(15.5 / 25.0)

    def test_leader_in_own_group_only(self):
        snap = snapshot([100.0, 110.0, 130.0], 0.0, group=[0, 1, 0], speed=[25.0, 20.0, 20.0])
        obs = features(snap)[0]
        assert obs[F["time_to_collision"]] == pytest.approx((30.0 - 4.5) / 5.0)


class TestCollision:
    def test_overlapping_boxes(self):
        obs = features(snapshot([100.0, 103.0], 0.0), ego=(0, 1))
        np.testing.assert_array_equal(obs[:, F["is_colliding"]], 1.0)

    def test_touching_counts_as_overlap(self):
        obs = features(snapshot([100.0, 104.5], 0.0))[0]
        assert obs[F["is_colliding"]] == 1.0

    @pytest.mark.parametrize("gap, expected", [(0.05, 0.0), (-0.05, 1.0)])
    def test_rotated_boxes_near_a_corner(self, gap: float, expected: float):
        # box B turned by -45 degrees, its long side facing A's front-left corner across a gap along B's width axis;
        # their bounding circles and A-frame bounding boxes overlap, so only the separating-axis test can tell
        w = np.array([1.0, 1.0]) / np.sqrt(2)
        corner = np.array([2.25, 0.95])
        b = corner + (0.95 + gap) * w
        obs = features(snapshot([0.0, b[0]], [0.0, b[1]], heading=[0.0, -np.pi / 4]), road=ROAD3)[0]
        assert obs[F["is_colliding"]] == expected

    def test_boxes_overlap_broadcasts(self):
        ov = boxes_overlap(
            np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, 4.0), np.full(3, 2.0),
            np.array([3.9, 4.1, 0.0]), np.array([0.0, 0.0, 1.9]), np.array([0.0, 0.0, np.pi / 2]),
            np.full(3, 4.0), np.full(3, 2.0),
        )  # fmt: skip
        np.testing.assert_array_equal(ov, [True, False, True])


class TestEgoAndLane:
    def test_out_of_lane(self):
        one_lane = make_straight_roadway(num_lanes=1, lane_width=3.7, road_length=300.0)
        # 1.5 m past the left marker, 0.5 m past it, and 1.5 m past the right marker
        y = np.array([1.85 + 1.5, 1.85 + 0.5, -1.85 - 1.5])
        obs = features(snapshot([50.0, 150.0, 250.0], y), ego=(0, 1, 2), road=one_lane)
        np.testing.assert_allclose(obs[:, F["markerdist_left"]], [-1.5, -0.5, 3.7 + 1.5])
        np.testing.assert_allclose(obs[:, F["markerdist_right"]], [3.7 + 1.5, 3.7 + 0.5, -1.5])
        np.testing.assert_array_equal(obs[:, F["out_of_lane"]], [1.0, 0.0, 1.0])
        np.testing.assert_allclose(obs[:, F["distance_road_edge_left"]], [-1.5, -0.5, 3.7 + 1.5])

    def test_lane_geometry_and_road_edges_three_lanes(self):
        obs = features(snapshot([100.0, 200.0, 300.0], [0.3, 3.7 + 0.5, 7.4 - 0.2], heading=0.05, speed=-1.0), (0, 1, 2))
        np.testing.assert_allclose(obs[:, F["relative_offset"]], [0.3, 0.5, -0.2], atol=1e-12)
        np.testing.assert_allclose(obs[:, F["relative_heading"]], 0.05)
        np.testing.assert_allclose(obs[:, F["markerdist_left"]], 1.85 - np.array([0.3, 0.5, -0.2]))
        np.testing.assert_allclose(obs[:, F["markerdist_right"]], 1.85 + np.array([0.3, 0.5, -0.2]))
        # the road spans y in [-1.85, 9.25]
        y = np.array([0.3, 4.2, 7.2])
        np.testing.assert_allclose(obs[:, F["distance_road_edge_left"]], 9.25 - y, atol=1e-9)
        np.testing.assert_allclose(obs[:, F["distance_road_edge_right"]], y + 1.85, atol=1e-9)
        np.testing.assert_array_equal(obs[:, F["negative_velocity"]], 1.0)
        np.testing.assert_array_equal(obs[:, F["velocity"]], -1.0)
        np.testing.assert_array_equal(obs[:, F["length"]], 4.5)
        np.testing.assert_array_equal(obs[:, F["width"]], 1.9)
        np.testing.assert_array_equal(obs[:, F["lane_curvature"]], 0.0)

    def test_backward_differences(self):
        snap = snapshot(
            [100.0, 200.0, 300.0],
            0.0,
            heading=[0.03, -np.pi + 0.01, 0.0],
            speed=[25.0, 20.0, 20.0],
            prev_speed=[[24.0, 22.0], [20.0, 20.0], [10.0, 0.0]],
            prev_heading=[[0.02, 0.0], [np.pi - 0.01, np.pi - 0.03], [1.0, 2.0]],
            prev_phi=[[0.02, 0.0], [np.pi - 0.01, np.pi - 0.03], [1.0, 2.0]],
            prev_valid=[[True, True], [True, True], [False, False]],
        )
        obs = features(snap, ego=(0, 1, 2))
        np.testing.assert_allclose(obs[0, F["accel"]], (25 - 24) / DT)
        np.testing.assert_allclose(obs[0, F["jerk"]], ((25 - 24) - (24 - 22)) / DT**2)
        np.testing.assert_allclose(obs[0, F["turn_rate_global"]], 0.01 / DT)
        np.testing.assert_allclose(obs[0, F["angular_rate_global"]], (0.01 - 0.02) / DT**2)
        np.testing.assert_allclose(obs[0, F["turn_rate_frenet"]], 0.01 / DT)
        np.testing.assert_allclose(obs[0, F["angular_rate_frenet"]], (0.01 - 0.02) / DT**2)
        # across the ±pi seam the differences are wrapped: +0.02 rad then +0.02 rad
        np.testing.assert_allclose(obs[1, F["turn_rate_global"]], 0.02 / DT)
        np.testing.assert_allclose(obs[1, F["angular_rate_global"]], 0.0, atol=1e-9)
        np.testing.assert_allclose(obs[1, F["turn_rate_frenet"]], 0.02 / DT)
        # no history: the differences read 0
        cols = [F[k] for k in ("accel", "jerk", "turn_rate_global", "angular_rate_global", "turn_rate_frenet")]
        np.testing.assert_array_equal(obs[2, cols], 0.0)

    def test_jerk_needs_two_frames_of_history(self):
        snap = snapshot([100.0], 0.0, speed=[25.0], prev_speed=[[24.0, 0.0]], prev_valid=[[True, False]])
        obs = features(snap)[0]
        assert obs[F["accel"]] == pytest.approx(10.0)
        assert obs[F["jerk"]] == 0.0


# ------------------------------------------------------------------------------------------------------------------
# brute-force references, written independently of the implementation (plain Python loops)
def ray_box_distance(ox, oy, ang, bx, by, bh, hl, hw) -> float:
    """Distance from (ox, oy) along direction ``ang`` to the box (centre, heading, half extents); inf on a miss."""
    c, s = math.cos(bh), math.sin(bh)
    # ray origin and direction in the box frame
    px, py = (ox - bx) * c + (oy - by) * s, -(ox - bx) * s + (oy - by) * c
    dx, dy = math.cos(ang - bh), math.sin(ang - bh)
    t_near, t_far = -math.inf, math.inf
    for p, d, h in ((px, dx, hl), (py, dy, hw)):
        if abs(d) < 1e-15:
            if abs(p) > h:
                return math.inf
            continue
        t1, t2 = (-h - p) / d, (h - p) / d
        t_near, t_far = max(t_near, min(t1, t2)), min(t_far, max(t1, t2))
    if t_near > t_far or t_far < 0:
        return math.inf
    return max(t_near, 0.0)


def corners(x, y, h, length, width) -> np.ndarray:
    c, s = math.cos(h), math.sin(h)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.array([x, y]) + local @ np.array([[c, s], [-s, c]])


def cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def polygons_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Convex quadrilaterals intersect when an edge of one crosses an edge of the other or one holds the other."""

    def inside(p, poly):
        signs = [cross2(poly[(i + 1) % 4] - poly[i], p - poly[i]) for i in range(4)]
        return all(v >= 0 for v in signs) or all(v <= 0 for v in signs)

    def cross(p1, p2, q1, q2):
        d1, d2 = cross2(p2 - p1, q1 - p1), cross2(p2 - p1, q2 - p1)
        d3, d4 = cross2(q2 - q1, p1 - q1), cross2(q2 - q1, p2 - q1)
        return d1 * d2 <= 0 and d3 * d4 <= 0

    if inside(a[0], b) or inside(b[0], a):
        return True
    return any(cross(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4]) for i in range(4) for j in range(4))


def random_scene(rng: np.random.Generator, num_groups: int, per_group: int) -> VehicleSnapshot:
    n = num_groups * per_group
    x = rng.uniform(0.0, 90.0, n)
    y = rng.uniform(-10.0, 20.0, n)
    heading = rng.uniform(-np.pi, np.pi, n)
    length = rng.uniform(3.0, 12.0, n)
    width = rng.uniform(1.5, 2.6, n)
    group = np.repeat(np.arange(num_groups), per_group)
    # the ego of every group's first vehicle sits inside the box of the group's second vehicle
    first = np.arange(num_groups) * per_group
    x[first], y[first] = x[first + 1] + 0.3, y[first + 1] - 0.2
    length[first + 1], width[first + 1] = 6.0, 2.5
    present = rng.random(n) > 0.1
    present[first] = present[first + 1] = True
    return snapshot(x, y, heading=heading, speed=rng.uniform(-2.0, 30.0, n), length=length, width=width,
                    present=present, group=group)  # fmt: skip


@pytest.mark.parametrize("seed", [0, 42, 123])
def test_lidar_and_collision_equal_brute_force(seed: int):
    rng = np.random.default_rng(seed)
    snap = random_scene(rng, num_groups=6, per_group=12)
    cfg = ObservationConfig()
    ego = np.flatnonzero(snap.present)
    obs = features(snap, ego=ego)
    n_beams, max_range = cfg.lidar_beams, cfg.lidar_range
    checked_inside = checked_hits = checked_rates = 0
    for row, e in enumerate(ego):
        others = [o for o in range(len(snap.x)) if o != e and snap.present[o] and snap.group[o] == snap.group[e]]
        for k in range(1, n_beams + 1):
            ang = snap.heading[e] - np.pi + k * 2 * np.pi / n_beams
            dists = [
                ray_box_distance(snap.x[e], snap.y[e], ang, snap.x[o], snap.y[o], snap.heading[o],
                                 snap.length[o] / 2, snap.width[o] / 2)
                for o in others
            ]  # fmt: skip
            order = np.argsort(dists)
            best = dists[order[0]] if others else math.inf
            if best <= max_range:
                assert obs[row, LIDAR][k - 1] == pytest.approx(best, abs=1e-9), (e, k)
                checked_hits += 1
                second = dists[order[1]] if len(others) > 1 else math.inf
                if second - best > 1e-6:  # the hit vehicle is unambiguous: check its range rate
                    o = others[order[0]]
                    rvx = snap.speed[o] * math.cos(snap.heading[o]) - snap.speed[e] * math.cos(snap.heading[e])
                    rvy = snap.speed[o] * math.sin(snap.heading[o]) - snap.speed[e] * math.sin(snap.heading[e])
                    rate = rvx * math.cos(ang) + rvy * math.sin(ang)
                    assert obs[row, RANGE_RATE][k - 1] == pytest.approx(rate, abs=1e-9), (e, k)
                    checked_rates += 1
                checked_inside += best == 0.0
            else:
                assert obs[row, LIDAR][k - 1] == max_range, (e, k)
                assert obs[row, RANGE_RATE][k - 1] == 0.0, (e, k)
        box = corners(snap.x[e], snap.y[e], snap.heading[e], snap.length[e], snap.width[e])
        colliding = any(
            polygons_intersect(box, corners(snap.x[o], snap.y[o], snap.heading[o], snap.length[o], snap.width[o]))
            for o in others
        )
        assert obs[row, F["is_colliding"]] == float(colliding), e
    assert checked_inside >= 6 * n_beams  # every group's first ego is inside a box: all its beams read 0
    assert obs[:, F["is_colliding"]].sum() >= 6
    # the random scene must exercise real hits at positive range, not only misses
    assert checked_hits - checked_inside > 200 and checked_rates > 200


def test_groups_are_independent():
    rng = np.random.default_rng(7)
    snap = random_scene(rng, num_groups=4, per_group=10)
    ego = np.flatnonzero(snap.present)
    together = features(snap, ego=ego)
    for g in range(4):
        sel = np.flatnonzero(snap.group == g)
        sub = VehicleSnapshot(*(a[sel] for a in snap))
        sub = sub._replace(group=np.zeros(len(sel), dtype=np.int64))
        alone = features(sub, ego=np.flatnonzero(sub.present))
        np.testing.assert_allclose(together[snap.group[ego] == g], alone, atol=1e-12)


@pytest.mark.parametrize("max_distance", [250.0, 12.0])
def test_find_leaders_equals_brute_force(max_distance: float):
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        group = rng.integers(0, 3, n)
        lane = rng.integers(0, 3, n)
        s = rng.choice(np.arange(0.0, 100.0, 5.0), n)  # many exact ties in s
        present = rng.random(n) > 0.2
        leader, ds = find_leaders(group, lane, s, present, max_distance)
        for i in range(n):
            ahead = [
                (s[j] - s[i], j)
                for j in range(n)
                if present[i]
                and present[j]
                and group[j] == group[i]
                and lane[j] == lane[i]
                and 0 < s[j] - s[i] <= max_distance
            ]
            want = min(ahead) if ahead else (np.inf, -1)  # nearest; on a tie, the lowest index
            assert (ds[i], leader[i]) == want


def test_no_egos():
    snap = snapshot([0.0, 10.0], 0.0)
    assert compute_features(snap, ROAD3.project(snap.x, snap.y), np.zeros(0, dtype=np.int64), DT).shape == (0, 66)


def test_frenet_fields_are_read_for_egos_only():
    snap = snapshot([100.0], 0.0)
    fr = ROAD3.project(snap.x, snap.y)
    bent = Frenet(*(a.copy() for a in fr))
    bent.curvature[:] = 0.01
    obs = compute_features(snap, bent, np.array([0]), DT)
    assert obs[0, F["lane_curvature"]] == 0.01


# ----------------------------------------------------------------------------------------------------------------------
# properties (hypothesis)
def _inside_any(px: np.ndarray, py: np.ndarray, snap: VehicleSnapshot, others: np.ndarray, shrink: float) -> np.ndarray:
    """Whether each point lies inside some box of ``others``, each box shrunk by ``shrink`` m on every side."""
    inside = np.zeros(px.shape, dtype=bool)
    for o in others:
        c, s = math.cos(snap.heading[o]), math.sin(snap.heading[o])
        lx = (px - snap.x[o]) * c + (py - snap.y[o]) * s
        ly = -(px - snap.x[o]) * s + (py - snap.y[o]) * c
        inside |= (np.abs(lx) < snap.length[o] / 2 - shrink) & (np.abs(ly) < snap.width[o] / 2 - shrink)
    return inside


_box = st.tuples(
    st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(-math.pi, math.pi), st.floats(3.0, 15.0), st.floats(1.5, 3.0)
)


@settings(max_examples=60, deadline=None)
@given(boxes=st.lists(_box, min_size=1, max_size=6), ego_heading=st.floats(-math.pi, math.pi))
def test_property_lidar_reads_the_nearest_box_along_each_beam(boxes, ego_heading):
    """For any boxes around the ego: no box is crossed before a beam's range, and a beam that reads less than the
    maximum ends on a box (reference-free: points sampled along the beam, boxes tested in their own frame)."""
    xs, ys, hs, ls, ws = (np.array(v) for v in zip(*boxes, strict=True))
    snap = snapshot(np.r_[0.0, xs], np.r_[0.0, ys], heading=np.r_[ego_heading, hs], length=np.r_[4.5, ls],
                    width=np.r_[1.9, ws])  # fmt: skip
    cfg = ObservationConfig()
    ranges = features(snap)[0, LIDAR]
    others = np.arange(1, len(snap.x))
    for k in range(1, cfg.lidar_beams + 1):
        ang = ego_heading - math.pi + k * 2 * math.pi / cfg.lidar_beams
        r = ranges[k - 1]
        assert 0.0 <= r <= cfg.lidar_range
        before = np.linspace(0.0, r - 1e-6, 400) if r > 1e-6 else np.zeros(0)  # r = 0: the ego is inside a box
        assert not _inside_any(before * math.cos(ang), before * math.sin(ang), snap, others, shrink=1e-7).any(), k
        if r < cfg.lidar_range:  # the end of the beam is on a box: inside it once grown by a hair
            end = np.array([r])
            assert _inside_any(end * math.cos(ang), end * math.sin(ang), snap, others, shrink=-1e-6).any(), k


@pytest.mark.parametrize("beams", [0, 19, 21])
def test_a_lidar_other_than_the_layouts_20_beams_is_refused(beams):
    # compute_features writes 20 range and 20 range-rate columns; other counts left columns unwritten or overran
    with pytest.raises(ValueError, match=f"lidar_beams must be 20 .* got {beams}"):
        ObservationConfig(lidar_beams=beams)
