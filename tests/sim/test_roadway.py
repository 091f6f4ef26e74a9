"""Frenet projection and road edges of :mod:`sb3_psgail.datatypes.roadway`, against known answers and brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_psgail.testing.scenes import make_straight_roadway
from sb3_psgail.datatypes.roadway import EDGE_STEP, GRID_MARGIN, Lane, Roadway, RoadwayBatch


def arc_lane(radius: float, a0: float, a1: float, width: float = 3.7, spacing: float = 2.0, lane_id: str = "") -> Lane:
    """A circular-arc lane around the origin, driven from angle ``a0`` to ``a1`` (counter-clockwise when a1 > a0)."""
    n = int(abs(a1 - a0) * radius / spacing) + 1
    a = np.linspace(a0, a1, n)
    return Lane(np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1), np.full(n, width), lane_id=lane_id)


def brute_force_projection(road: Roadway, x: float, y: float) -> tuple[int, float, float]:
    """(lane, s, t) of the nearest centreline segment, by looping over every segment of every lane."""
    best = (np.inf, -1, 0.0, 0.0)
    for i, lane in enumerate(road.lanes):
        c = lane.centerline
        s0 = 0.0
        for p, q in itertools.pairwise(c):
            d = q - p
            seg = float(np.hypot(*d))
            v = np.array([x, y]) - p
            u = min(max(float(v @ d) / seg**2, 0.0), 1.0)
            dist = float(np.hypot(*(v - u * d)))
            if dist < best[0]:
                best = (dist, i, s0 + u * seg, float(d[0] * v[1] - d[1] * v[0]) / seg)
            s0 += seg
    return best[1], best[2], best[3]


class TestStraightRoad:
    def test_known_frenet(self):
        road = make_straight_roadway(num_lanes=3, lane_width=3.7, road_length=500.0)
        x = np.array([0.0, 123.4, 250.0, 250.0, 499.0])
        y = np.array([0.0, 0.6, 3.7 - 0.4, 7.4 + 1.0, 7.4])
        fr = road.project(x, y)
        np.testing.assert_array_equal(fr.lane, [0, 0, 1, 2, 2])
        np.testing.assert_allclose(fr.s, x, atol=1e-9)
        np.testing.assert_allclose(fr.t, [0.0, 0.6, -0.4, 1.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(fr.lane_heading, 0.0, atol=1e-12)
        np.testing.assert_allclose(fr.curvature, 0.0, atol=1e-12)
        np.testing.assert_allclose(fr.width, 3.7)

    @pytest.mark.parametrize("lane_width", [3.7, 3.65])
    def test_road_edges_three_lanes(self, lane_width: float):
        road = make_straight_roadway(num_lanes=3, lane_width=lane_width, road_length=300.0)
        fr = road.project(np.full(3, 150.0), np.arange(3) * lane_width)
        # the road spans y in [-w/2, 2.5 w]; from lane i's centre the left edge is (2.5 - i) w away, the right (i + 0.5) w
        true_left = (2.5 - np.arange(3)) * lane_width
        true_right = (np.arange(3) + 0.5) * lane_width
        # the edge walk samples every EDGE_STEP from the lane's own half-width, so it can fall short by up to one step
        for found, true in ((fr.to_left_edge, true_left), (fr.to_right_edge, true_right)):
            assert np.all(found <= true + 1e-9)
            assert np.all(true - found < EDGE_STEP + 1e-9)
        if lane_width == 3.7:  # 3.7 = 37 steps of 0.1 m: the walk lands on the edge exactly
            np.testing.assert_allclose(fr.to_left_edge, true_left, atol=1e-9)
            np.testing.assert_allclose(fr.to_right_edge, true_right, atol=1e-9)

    def test_point_beyond_the_road_end_and_far_off(self):
        road = make_straight_roadway(num_lanes=1, road_length=100.0)
        # far off to the side (off the projection grid), and past the end of the lane
        fr = road.project(np.array([50.0, 150.0, -30.0, 50.0]), np.array([80.0, 2.0, -1.0, -3 * GRID_MARGIN]))
        np.testing.assert_allclose(fr.s, [50.0, 100.0, 0.0, 50.0], atol=1e-9)
        np.testing.assert_allclose(fr.t, [80.0, 2.0, -1.0, -3 * GRID_MARGIN], atol=1e-9)


class TestArcLane:
    @pytest.mark.parametrize("direction", [1.0, -1.0], ids=["ccw", "cw"])
    def test_known_frenet(self, direction: float):
        radius = 100.0
        a0, a1 = (-np.pi / 4, np.pi / 4) if direction > 0 else (np.pi / 4, -np.pi / 4)
        road = Roadway((arc_lane(radius, a0, a1),))
        # points away from the lane's ends (curvature is 0 at the end vertices), at radius R - delta (towards the centre)
        ang = np.linspace(-0.5, 0.5, 9)
        delta = np.linspace(-1.5, 1.5, 9)
        r = radius - delta
        fr = road.project(r * np.cos(ang), r * np.sin(ang))
        # the centre is on the left when driving counter-clockwise, on the right when driving clockwise
        np.testing.assert_allclose(fr.t, direction * delta, atol=1e-2)  # chord sagitta of 2 m vertex spacing: 5 mm
        # along a chord, the foot of the perpendicular drifts from the radial one by up to |delta| * (half the chord angle)
        np.testing.assert_allclose(fr.s, radius * np.abs(ang - a0), atol=2e-2)
        np.testing.assert_allclose(fr.curvature, direction / radius, rtol=1e-3)
        tangent = ang + direction * np.pi / 2
        np.testing.assert_allclose(np.angle(np.exp(1j * (fr.lane_heading - tangent))), 0.0, atol=1e-4)

    def test_curvature_sign_on_s_curve(self):
        left = arc_lane(50.0, -np.pi / 2, -np.pi / 4)  # counter-clockwise: turning left
        c = left.centerline
        # mirror the rest of the lane through its end point so that it turns right afterwards
        mirrored = 2 * c[-1] - c[::-1]
        pts = np.concatenate([c, mirrored[1:]])
        road = Roadway((Lane(pts, np.full(len(pts), 3.7)),))
        fr = road.project(pts[[5, -6], 0], pts[[5, -6], 1])
        assert fr.curvature[0] == pytest.approx(1 / 50.0, rel=1e-3)
        assert fr.curvature[1] == pytest.approx(-1 / 50.0, rel=1e-3)


class TestAgainstBruteForce:
    @pytest.fixture(scope="class")
    def curved_road(self) -> Roadway:
        # three concentric lanes driven counter-clockwise: the inner one (smaller radius) is on the left
        arcs = [arc_lane(200.0 + 3.7 * i, -0.3, 0.3, spacing=3.0) for i in range(3)]
        lanes = tuple(Lane(a.centerline, a.width, left=i - 1, right=i + 1 if i < 2 else -1) for i, a in enumerate(arcs))
        return Roadway(lanes)

    def test_random_points_including_far_ones(self, curved_road: Roadway):
        rng = np.random.default_rng(0)
        # a band around the lanes, plus points up to 120 m away (off the grid: the brute-force fallback)
        ang = rng.uniform(-0.4, 0.4, 300)
        r = np.concatenate([rng.uniform(195.0, 215.0, 200), rng.uniform(80.0, 320.0, 100)])
        x, y = r * np.cos(ang), r * np.sin(ang)
        fr = curved_road.project(x, y)
        for i in range(len(x)):
            lane, s, t = brute_force_projection(curved_road, x[i], y[i])
            assert fr.lane[i] == lane
            assert fr.s[i] == pytest.approx(s, abs=1e-9)
            assert fr.t[i] == pytest.approx(t, abs=1e-9)

    def test_many_points_at_once_equal_one_by_one(self, curved_road: Roadway):
        rng = np.random.default_rng(1)
        ang = rng.uniform(-0.35, 0.35, (4, 5))
        r = rng.uniform(190.0, 220.0, (4, 5))
        x, y = r * np.cos(ang), r * np.sin(ang)
        fr = curved_road.project(x, y)
        assert fr.s.shape == (4, 5) and fr.lane.dtype == np.int64
        for idx in np.ndindex(4, 5):
            one = curved_road.project(np.array([x[idx]]), np.array([y[idx]]))
            for field, a in zip(fr._fields, fr, strict=True):
                assert a[idx] == getattr(one, field)[0], field

    def test_empty_input(self, curved_road: Roadway):
        fr = curved_road.project(np.zeros(0), np.zeros(0))
        assert fr.s.shape == (0,) and fr.lane.shape == (0,)


class TestRoadwayBatch:
    def test_points_only_project_onto_their_own_roadway(self):
        a = make_straight_roadway(num_lanes=2, road_length=200.0)  # lanes at y = 0 and 3.7
        b = Roadway((Lane(np.array([[0.0, 2.0], [200.0, 2.0]]), np.full(2, 3.0)),))  # overlaps a in space
        far = Roadway((Lane(np.array([[1000.0, 1000.0], [1100.0, 1000.0]]), np.full(2, 3.0)),))
        batch = RoadwayBatch((a, b, far))
        assert batch.num_lanes == 4
        x = np.array([50.0, 50.0, 50.0, 1050.0])
        y = np.array([1.5, 1.5, 1.5, 1000.0])
        fr = batch.project(np.array([0, 1, 2, 0]), x, y)
        # road 0: nearest of its lanes is lane 0 (t = 1.5); road 1: its only lane, global index 2 (t = -0.5);
        # road 2: its lane (global 3), far from the point; a point of road 0 far from it still lands on road 0
        np.testing.assert_array_equal(fr.lane, [0, 2, 3, 1])
        np.testing.assert_allclose(fr.t[:2], [1.5, -0.5], atol=1e-9)
        np.testing.assert_allclose(fr.t[2], 1.5 - 1000.0, atol=1e-9)
        assert batch.lane_road.tolist() == [0, 0, 1, 2]

    def test_batch_equals_each_roadway_alone(self):
        rng = np.random.default_rng(2)
        roads = [make_straight_roadway(3, road_length=300.0), Roadway((arc_lane(80.0, 0.0, 1.0),))]
        batch = RoadwayBatch(roads)
        pts = [
            (rng.uniform(0, 300, 50), rng.uniform(-3, 10, 50)),
            (80.0 * np.cos(rng.uniform(0, 1, 50)), 80.0 * np.sin(rng.uniform(0, 1, 50))),
        ]
        for r, (x, y) in enumerate(pts):
            together = batch.project(np.full(len(x), r), x, y)
            alone = roads[r].project(x, y)
            np.testing.assert_array_equal(together.lane - batch.lane_offset[r], alone.lane)
            for field in ("s", "t", "lane_heading", "curvature", "width", "to_left_edge", "to_right_edge"):
                np.testing.assert_allclose(getattr(together, field), getattr(alone, field), atol=1e-12, err_msg=field)


class TestValidation:
    def test_bad_lanes(self):
        with pytest.raises(ValueError, match="centerline must have shape"):
            Lane(np.zeros((1, 2)), np.ones(1))
        with pytest.raises(ValueError, match="width must be > 0"):
            Lane(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([3.0, 0.0]))
        with pytest.raises(ValueError, match="zero length"):
            Lane(np.zeros((3, 2)), np.ones(3))
        with pytest.raises(ValueError, match="finite"):
            Lane(np.array([[0.0, 0.0], [np.nan, 0.0]]), np.ones(2))

    def test_bad_roadways(self):
        lane = Lane(np.array([[0.0, 0.0], [10.0, 0.0]]), 3.0, left=3)
        with pytest.raises(ValueError, match="left neighbour 3"):
            Roadway((lane,))
        with pytest.raises(ValueError, match="at least one lane"):
            Roadway(())


# ----------------------------------------------------------------------------------------------------------------------
# properties (hypothesis)


@settings(max_examples=60, deadline=None)
@given(
    angle=st.floats(-np.pi, np.pi),
    origin=st.tuples(st.floats(-500.0, 500.0), st.floats(-500.0, 500.0)),
    length=st.floats(20.0, 400.0),
    width=st.floats(2.5, 5.0),
    n_lanes=st.integers(1, 4),
    lane=st.integers(0, 3),
    s_frac=st.floats(0.01, 0.99),
    t_frac=st.floats(-0.49, 0.49),
)
def test_property_projection_inverts_the_frenet_to_xy_map(angle, origin, length, width, n_lanes, lane, s_frac, t_frac):
    """Parallel straight lanes at any angle and position: the point at (s, t) of lane j projects back to lane j, s, t
    and the lane's heading."""
    lane = lane % n_lanes
    u = np.array([np.cos(angle), np.sin(angle)])  # driving direction
    n = np.array([-u[1], u[0]])  # left normal
    lanes = tuple(
        Lane(np.stack([np.asarray(origin) + j * width * n, np.asarray(origin) + j * width * n + length * u]), width,
             left=j + 1 if j + 1 < n_lanes else -1, right=j - 1)
        for j in range(n_lanes)
    )  # fmt: skip
    s, t = s_frac * length, t_frac * width
    p = np.asarray(origin) + lane * width * n + s * u + t * n
    fr = Roadway(lanes).project(np.array([p[0]]), np.array([p[1]]))
    assert int(fr.lane[0]) == lane
    np.testing.assert_allclose([fr.s[0], fr.t[0]], [s, t], atol=1e-6)
    assert abs(np.angle(np.exp(1j * (fr.lane_heading[0] - angle)))) < 1e-9
