"""Tests of the CommonRoad 2020a loader, on every real US-101 scene and on small hand-written files."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import warnings

import numpy as np
import pytest

from sb3_psgail.data.commonroad import CommonRoadRecording, load_commonroad, read_commonroad, scene_from_recording
from sb3_psgail.data.commonroad_lanes import Lanelet, build_roadway, lanelet_chains
from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.data.smoothing import finite_difference
from sb3_psgail.datatypes.operations import wrap_angle

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
FILES = sorted(DATA.glob("*.xml")) if DATA.is_dir() else []
NO_DATA = pytest.param(None, id="no-data", marks=pytest.mark.skip(reason=f"real CommonRoad scenes not found at {DATA}"))
ALL = [pytest.param(p, id=p.stem) for p in FILES] or [NO_DATA]
# the projection check builds every file's Roadway.batch (0.1-0.6 s each since the edge search was sped up)
PROJECTION = ALL


@functools.cache
def _loaded(path: Path) -> tuple[Scene, CommonRoadRecording]:
    # load_commonroad(path) is scene_from_recording(read_commonroad(path)); reading once keeps the tests fast
    rec = read_commonroad(path)
    return scene_from_recording(rec), rec


@functools.cache
def _root(path: Path) -> ET.Element:
    """The file parsed independently of the loader."""
    return ET.parse(path).getroot()


def _inside(polygon: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Even-odd ray casting: (n,) bool, True where a point lies inside the closed polygon (m, 2)."""
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    px, py = px[:, None], py[:, None]  # (n,) -> (n, 1) against (m,) edges
    crosses = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return (crosses & (px < x_at)).sum(axis=1) % 2 == 1


# ----------------------------------------------------------------------------------------------------------------
# real scenes
@pytest.mark.parametrize("path", ALL)
def test_real_scene_loads_and_validates(path: Path) -> None:
    scene, _ = _loaded(path)
    scene.validate()
    root = _root(path)
    assert scene.scene_id == root.get("benchmarkID") == path.stem
    assert scene.dt == pytest.approx(0.1)
    assert scene.first_frame == 0
    assert scene.num_vehicles == len(root.findall("dynamicObstacle")) == scene.meta["num_obstacles"]
    assert scene.meta["num_skipped"] == 0
    assert 2 <= scene.num_vehicles <= 57 and 48 <= scene.num_frames <= 166
    # every logged state lands in the arrays: as many present cells as initial plus trajectory states
    assert scene.present.sum() == sum(1 + len(o.findall("trajectory/state")) for o in root.findall("dynamicObstacle"))
    assert np.isnan(scene.x[~scene.present]).all()


@pytest.mark.parametrize("path", ALL)
def test_real_roadway_geometry(path: Path) -> None:
    scene, _ = _loaded(path)
    roadway = scene.roadway
    ids_in_file = [int(el.get("id", "")) for el in _root(path).findall("lanelet")]
    ids_in_lanes = [int(lid) for lane in roadway.lanes for lid in lane.lane_id.split("-")]
    assert sorted(ids_in_lanes) == sorted(ids_in_file)  # each lanelet in exactly one lane
    assert scene.meta["num_lanelets"] == len(ids_in_file)
    assert 5 <= roadway.num_lanes <= 6
    for i, lane in enumerate(roadway.lanes):
        assert 2.5 <= lane.width.min() and lane.width.max() <= 8.5, lane.lane_id
        assert 100 < lane.length < 350, lane.lane_id  # one road section per scene: lanes measured 122-323 m long
        # neighbours agree both ways
        if lane.right != -1:
            assert roadway.lanes[lane.right].left == i
        if lane.left != -1:
            assert roadway.lanes[lane.left].right == i
    # the lanes form one left-to-right sequence
    assert sum(lane.left == -1 for lane in roadway.lanes) == 1
    assert sum(lane.right == -1 for lane in roadway.lanes) == 1
    assert scene.meta["neighbour_conflicts"] == []


@pytest.mark.parametrize("path", ALL)
def test_real_smoothed_speed_follows_source_velocity(path: Path) -> None:
    scene, rec = _loaded(path)
    err = np.nanmean(np.abs(scene.speed - rec.velocity), axis=1)  # (num_vehicles,) Units: m/s
    # measured: per-vehicle mean |speed - velocity| <= 0.69 m/s, per-file means 0.15-0.42 m/s
    assert err.max() <= 0.75
    assert err.mean() <= 0.5


@pytest.mark.parametrize("path", ALL)
def test_real_smoothing_reduces_acceleration_noise(path: Path) -> None:
    scene, rec = _loaded(path)
    raw = np.nanstd(finite_difference(rec.velocity, rec.present, scene.dt))  # Units: m/s^2
    smooth = np.nanstd(finite_difference(scene.speed, scene.present, scene.dt))
    # measured: raw dv/dt std 1.20-1.93 m/s^2 per file, smoothed 0.51-0.77 m/s^2 (ratio 0.31-0.48)
    assert 1.0 < raw < 2.5
    assert smooth <= 0.6 * raw


@pytest.mark.parametrize("path", PROJECTION)
def test_real_positions_project_onto_the_lanelet_that_holds_them(path: Path) -> None:
    scene, rec = _loaded(path)
    px, py = scene.x[scene.present], scene.y[scene.present]
    frenet = scene.roadway.project(px, py)
    polygons = {ll.lanelet_id: ll.polygon for ll in rec.lanelets}
    matched = np.zeros(len(px), dtype=bool)
    on_road = np.zeros(len(px), dtype=bool)
    for i, lane in enumerate(scene.roadway.lanes):
        for lid in lane.lane_id.split("-"):
            holds = _inside(polygons[int(lid)], px, py)
            on_road |= holds
            matched |= holds & (frenet.lane == i)
    # measured per file: 99.54-100 % matched, 99.89-100 % inside some lanelet, heading within 0.5 rad: 100 %
    assert matched.mean() >= 0.99
    assert on_road.mean() >= 0.99
    # lanes run in the driving direction: headings agree with the lane's, bar lane changes
    assert np.mean(np.abs(wrap_angle(scene.heading[scene.present] - frenet.lane_heading)) < 0.5) >= 0.99


@pytest.mark.parametrize("path", FILES[-1:] or [NO_DATA])
def test_real_scene_without_smoothing_keeps_raw_positions(path: Path) -> None:
    scene = load_commonroad(path, smoothing_time=0.0)
    _, rec = _loaded(path)
    np.testing.assert_array_equal(scene.x[scene.present], rec.x[rec.present])
    np.testing.assert_array_equal(scene.y[scene.present], rec.y[rec.present])


# ----------------------------------------------------------------------------------------------------------------
# small hand-written files
def _bound(points: list[tuple[float, float]]) -> str:
    return "".join(f"<point><x>{x}</x><y>{y}</y></point>" for x, y in points)


def _lanelet(lid: int, y: float, x0: float = 0.0, x1: float = 100.0, extra: str = "", width: float = 3.5) -> str:
    """A straight lanelet along +x between x0 and x1, centred on ``y``."""
    left = _bound([(x0, y + width / 2), (x1, y + width / 2)])
    right = _bound([(x0, y - width / 2), (x1, y - width / 2)])
    return f'<lanelet id="{lid}"><leftBound>{left}</leftBound><rightBound>{right}</rightBound>{extra}</lanelet>'


def _state(t: int | str, x: float, y: float = 0.0, v: float = 10.0, tag: str = "state") -> str:
    time = t if isinstance(t, str) else f"<exact>{t}</exact>"
    return (
        f"<{tag}><position><point><x>{x}</x><y>{y}</y></point></position>"
        f"<orientation><exact>0.0</exact></orientation><time>{time}</time>"
        f"<velocity><exact>{v}</exact></velocity></{tag}>"
    )


def _obstacle(oid: int, steps: list[int], shape: str | None = None, y: float = 0.0) -> str:
    """A car driving along +x at 10 m/s over the given time steps (x = time step)."""
    shape = "<rectangle><length>4.5</length><width>1.8</width></rectangle>" if shape is None else shape
    first, rest = steps[0], steps[1:]
    traj = "".join(_state(t, float(t), y) for t in rest)
    init = _state(first, float(first), y, tag="initialState")
    return (
        f'<dynamicObstacle id="{oid}"><type>car</type><shape>{shape}</shape>{init}'
        f"<trajectory>{traj}</trajectory></dynamicObstacle>"
    )


#: Enough time steps for the default 0.5 s smoothing (symmetric_ema fails on runs shorter than its 3 tau window)
STEPS = list(range(20))


def _scenario(body: str, attrs: str = 'benchmarkID="TINY-1" commonRoadVersion="2020a" timeStepSize="0.1"') -> str:
    return f'<?xml version="1.0" ?>\n<commonRoad {attrs}>{body}</commonRoad>'


def _two_lanes() -> str:
    return _lanelet(1, 0.0, extra='<adjacentLeft ref="2" drivingDir="same"/>') + _lanelet(
        2, 3.5, extra='<adjacentRight ref="1" drivingDir="same"/>'
    )


def _write(tmp_path: Path, text: str, name: str = "tiny.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_tiny_scene_known_answer(tmp_path: Path) -> None:
    body = _two_lanes() + _obstacle(7, [5, 6, 7, 8]) + _obstacle(9, [7, 8, 9], y=3.5)
    scene = load_commonroad(_write(tmp_path, _scenario(body)), smoothing_time=0.0)
    assert scene.scene_id == "TINY-1"
    assert scene.first_frame == 5 and scene.num_frames == 5
    np.testing.assert_array_equal(scene.vehicle_ids, [7, 9])
    np.testing.assert_array_equal(scene.present, [[1, 1, 1, 1, 0], [0, 0, 1, 1, 1]])
    np.testing.assert_allclose(scene.x[0, :4], [5, 6, 7, 8])
    np.testing.assert_allclose(scene.speed[scene.present], 10.0)  # 1 m per 0.1 s
    np.testing.assert_allclose(scene.heading[scene.present], 0.0)
    np.testing.assert_allclose(scene.length, 4.5)
    assert [lane.lane_id for lane in scene.roadway.lanes] == ["1", "2"]
    assert (scene.roadway.lanes[0].left, scene.roadway.lanes[1].right) == (1, 0)
    np.testing.assert_allclose(scene.roadway.lanes[1].centerline, [[0, 3.5], [100, 3.5]])
    np.testing.assert_allclose(scene.roadway.lanes[1].width, 3.5)
    frenet = scene.roadway.project(np.array([50.0, 50.0]), np.array([0.5, 3.0]))
    np.testing.assert_array_equal(frenet.lane, [0, 1])
    assert scene.meta["num_lanelets"] == 2 and scene.meta["num_skipped"] == 0


def test_scene_id_falls_back_to_file_stem(tmp_path: Path) -> None:
    text = _scenario(_two_lanes() + _obstacle(1, list(range(40))), attrs='commonRoadVersion="2020a" timeStepSize="0.04"')
    scene = load_commonroad(_write(tmp_path, text, "my_scene.xml"))
    assert scene.scene_id == "my_scene" and scene.dt == pytest.approx(0.04)


def test_chains_successors_into_one_lane_and_takes_adjacency_from_any_lanelet(tmp_path: Path) -> None:
    # 10 -> 11 is the main lane; 20 -> 21 an on-ramp whose upstream lanelet 20 names no neighbour
    body = (
        _lanelet(10, 3.5, 0, 100, '<successor ref="11"/>')
        + _lanelet(11, 3.5, 100, 150, '<predecessor ref="10"/><adjacentRight ref="21" drivingDir="same"/>')
        + _lanelet(20, 0.0, 0, 100, '<successor ref="21"/>', width=6.0)
        + _lanelet(21, 0.0, 100, 150, '<predecessor ref="20"/><adjacentLeft ref="11" drivingDir="same"/>')
        + _obstacle(1, STEPS)
    )
    scene = load_commonroad(_write(tmp_path, _scenario(body)))
    lanes = scene.roadway.lanes
    assert [lane.lane_id for lane in lanes] == ["10-11", "20-21"]
    assert (lanes[0].right, lanes[1].left) == (1, 0)
    np.testing.assert_allclose(lanes[0].centerline, [[0, 3.5], [100, 3.5], [150, 3.5]])  # joint point counted once
    np.testing.assert_allclose(lanes[1].width, [6.0, 6.0, 3.5])


def test_split_keeps_every_lanelet() -> None:
    def ll(lid: int, x0: float, x1: float, preds: tuple[int, ...] = (), succs: tuple[int, ...] = ()) -> Lanelet:
        return Lanelet(lid, np.array([[x0, 1.0], [x1, 1.0]]), np.array([[x0, -1.0], [x1, -1.0]]), preds, succs)

    # 1 splits into 2 (listed first: continues the lane) and 3, which goes on to 4; 4 is listed before 3
    lanelets = [ll(1, 0, 10, succs=(2, 3)), ll(4, 20, 30, preds=(3,)), ll(2, 10, 20, (1,)), ll(3, 10, 20, (1,), (4,))]
    assert lanelet_chains(lanelets) == [(1, 2), (3, 4)]
    # a loop with no start still becomes a lane
    loop = [ll(5, 0, 10, (6,), (6,)), ll(6, 10, 0, (5,), (5,))]
    assert lanelet_chains(loop) == [(5, 6)]


def test_neighbour_conflict_takes_the_longer_adjacency() -> None:
    def ll(lid: int, y: float, x0: float, x1: float, **kw: object) -> Lanelet:
        return Lanelet(lid, np.array([[x0, y + 1], [x1, y + 1]]), np.array([[x0, y - 1], [x1, y - 1]]), **kw)  # type: ignore[arg-type]

    lanelets = [
        ll(1, 0, 0, 80, successors=(2,), adjacent_left=10),
        ll(2, 0, 80, 100, predecessors=(1,), adjacent_left=20),
        ll(10, 2, 0, 100),
        ll(20, 4, 0, 100),
    ]
    roadway, notes = build_roadway(lanelets)
    assert roadway.lanes[0].left == 1  # lanelet 10's lane: adjacent along 80 m against 20 m
    assert len(notes) == 1 and "lane 1-2" in notes[0]


def test_bounds_with_different_point_counts_are_paired_by_arc_length(tmp_path: Path) -> None:
    left = _bound([(0, 2), (50, 2), (100, 2)])
    right = _bound([(0, -2), (100, -2)])
    body = f'<lanelet id="3"><leftBound>{left}</leftBound><rightBound>{right}</rightBound></lanelet>' + _obstacle(1, STEPS)
    lane = load_commonroad(_write(tmp_path, _scenario(body))).roadway.lanes[0]
    np.testing.assert_allclose(lane.centerline, [[0, 0], [50, 0], [100, 0]])
    np.testing.assert_allclose(lane.width, 4.0)


def test_unsupported_shape_is_skipped_and_reported(tmp_path: Path) -> None:
    body = _two_lanes() + _obstacle(1, STEPS) + _obstacle(2, STEPS, shape="<circle><radius>1.0</radius></circle>")
    with pytest.warns(UserWarning, match="skipped 1 dynamic obstacles"):
        scene = load_commonroad(_write(tmp_path, _scenario(body)))
    np.testing.assert_array_equal(scene.vehicle_ids, [1])
    assert scene.meta["num_obstacles"] == 2 and scene.meta["num_skipped"] == 1
    assert "circle" in scene.meta["skipped"][2]


def test_opposite_direction_lanelet_is_not_a_neighbour(tmp_path: Path) -> None:
    # lanelet 2 runs the other way (its bounds are given in its own driving direction, -x)
    oncoming = '<adjacentLeft ref="1" drivingDir="opposite"/>'
    body = (
        _lanelet(1, 0.0, extra='<adjacentLeft ref="2" drivingDir="opposite"/>')
        + f'<lanelet id="2"><leftBound>{_bound([(100, 1.75), (0, 1.75)])}</leftBound>'
        f"<rightBound>{_bound([(100, 5.25), (0, 5.25)])}</rightBound>{oncoming}</lanelet>" + _obstacle(1, STEPS)
    )
    lanes = load_commonroad(_write(tmp_path, _scenario(body))).roadway.lanes
    assert [(lane.lane_id, lane.left, lane.right) for lane in lanes] == [("1", -1, -1), ("2", -1, -1)]
    np.testing.assert_allclose(lanes[1].centerline, [[100, 3.5], [0, 3.5]])


def test_equal_interval_time_is_accepted(tmp_path: Path) -> None:
    interval = "<intervalStart>1</intervalStart><intervalEnd>1</intervalEnd>"
    obstacle = _obstacle(1, [0]).replace("<trajectory></trajectory>", f"<trajectory>{_state(interval, 1.0)}</trajectory>")
    scene = load_commonroad(_write(tmp_path, _scenario(_two_lanes() + obstacle)), smoothing_time=0.0)
    assert scene.present.all() and scene.num_frames == 2


# ----------------------------------------------------------------------------------------------------------------
# bad input
@pytest.mark.parametrize(
    ("obstacle", "error", "match"),
    [
        (_obstacle(7, [0, 1, 1, 2]), FrameError, "dynamicObstacle 7: time step 1 is duplicated"),
        (_obstacle(7, [0, 2, 1]), FrameError, "dynamicObstacle 7: time steps must increase, got 1 after 2"),
        (_obstacle(7, [0, 1, 4]), FrameError, "dynamicObstacle 7: time steps 2..3 are missing"),
        (_obstacle(7, [0, 1], shape=""), ColumnError, r"dynamicObstacle 7: missing <shape><rectangle>"),
        (
            _obstacle(7, [0, 1], shape="<rectangle><length>4</length></rectangle>"),
            ColumnError,
            "7 <rectangle>: missing <width>",
        ),
        (_obstacle(7, [0, 1], shape="<rectangle><length>4</length><width>0</width></rectangle>"), ColumnError, "> 0 m"),
        (
            _obstacle(8, [0]).replace(
                "<exact>0</exact></time>", "<intervalStart>0</intervalStart><intervalEnd>2</intervalEnd></time>"
            ),
            ColumnError,
            r"dynamicObstacle 8 initialState: <time> is the interval \[0.0, 2.0\], expected an exact value",
        ),
        (_obstacle(7, [0, 1]).replace("<velocity><exact>10.0</exact></velocity>", "", 1), ColumnError, "missing <velocity>"),
        (_obstacle(7, [0, 1]).replace("<x>1.0</x>", "<x>abc</x>"), ColumnError, "<x> must be a number, got 'abc'"),
        (_obstacle(7, [0, 1]).replace("<x>1.0</x>", "<x>nan</x>"), ColumnError, "state 0 <position>: <x> must be finite"),
        (_obstacle(7, [0, 1]).replace("<exact>1</exact>", "<exact>1.5</exact>"), FrameError, "must be an integer, got 1.5"),
        (_obstacle(7, [0, 1]).replace('id="7"', 'id="car7"'), ColumnError, "attribute id='car7' must be an integer"),
        (_obstacle(3, [0, 1]) + _obstacle(7, [0, 1]) * 2, DataError, "dynamicObstacle id 7 appears more than once"),
        (_obstacle(7, [0, 1]).replace("<type>car</type>", ""), ColumnError, "dynamicObstacle 7: missing <type>"),
        ("", DataError, "no dynamic obstacle to load"),
    ],
    ids=[
        "duplicate-step",
        "out-of-order",
        "gap",
        "no-rectangle",
        "no-width",
        "zero-width",
        "interval-time",
        "no-velocity",
        "bad-number",
        "nan",
        "fractional-step",
        "bad-id",
        "duplicate-id",
        "no-type",
        "no-obstacles",
    ],
)
def test_bad_obstacles_raise(tmp_path: Path, obstacle: str, error: type[DataError], match: str) -> None:
    path = _write(tmp_path, _scenario(_two_lanes() + obstacle))
    with pytest.raises(error, match=match) as info:
        load_commonroad(path)
    assert str(path) in str(info.value) and info.value.path == str(path)


@pytest.mark.parametrize(
    ("lanelets", "match"),
    [
        ("", "no <lanelet> elements"),
        (_lanelet(1, 0.0, extra='<adjacentLeft ref="99" drivingDir="same"/>'), "lanelet 1 refers to lanelet 99"),
        (_lanelet(1, 0.0, width=0.0), "lanelet 1: left and right bounds meet at point 0"),
        (_lanelet(1, 0.0, 0, 10, '<successor ref="2"/>') + _lanelet(2, 0.0, 30, 40), "starts 20.00 m from its end"),
        (
            _lanelet(1, 0.0, 0, 10, '<successor ref="2"/>')
            + _lanelet(2, 0.0, 10, 20, '<predecessor ref="1"/><adjacentLeft ref="1" drivingDir="same"/>'),
            "lanelet 2 has adjacentLeft 1, which is in its own lane",
        ),
        ('<lanelet id="1"><leftBound><point><x>0</x><y>1</y></point></leftBound></lanelet>', "needs at least 2 points"),
        (_lanelet(1, 0.0) + _lanelet(1, 5.0), "lanelet id 1 appears more than once"),
        (_lanelet(1, 0.0, extra='<adjacentLeft ref="1"/>'), "lanelet 1 <adjacentLeft>: drivingDir is None"),
    ],
    ids=["none", "dangling-ref", "zero-width", "gap", "self-adjacent", "one-point", "duplicate-id", "no-driving-dir"],
)
def test_bad_lanelets_raise_geometry_error(tmp_path: Path, lanelets: str, match: str) -> None:
    path = _write(tmp_path, _scenario(lanelets + _obstacle(7, [0, 1])))
    with pytest.raises(GeometryError, match=match) as info:
        load_commonroad(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("text", "error", "match"),
    [
        ("", DataError, "not a CommonRoad file: not valid XML"),
        ("Vehicle_ID,Frame_ID\n1,2\n", DataError, "not a CommonRoad file: not valid XML"),
        ("<html><body/></html>", DataError, "root element is <html>, expected <commonRoad>"),
        (_scenario("", attrs='commonRoadVersion="2018b" timeStepSize="0.1"'), DataError, "commonRoadVersion is '2018b'"),
        (_scenario("", attrs='timeStepSize="0.1"'), DataError, "commonRoadVersion is None"),
        (_scenario("", attrs='commonRoadVersion="2020a"'), ColumnError, "missing attribute 'timeStepSize'"),
        (_scenario("", attrs='commonRoadVersion="2020a" timeStepSize="0"'), ColumnError, "timeStepSize must be > 0 s"),
    ],
    ids=["empty", "csv", "wrong-root", "old-version", "no-version", "no-dt", "zero-dt"],
)
def test_not_a_commonroad_file_raises(tmp_path: Path, text: str, error: type[DataError], match: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(error, match=match) as info:
        load_commonroad(path)
    assert str(path) in str(info.value)


def test_missing_file_raises_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="cannot read file"):
        load_commonroad(tmp_path / "absent.xml")


#: action components outside the dynamics bounds per file (of 2 per pair), with the loader's smoothing of today; a
#: change in the loader or the smoothing that moves these moves the expert data, so it should be seen and re-pinned
KNOWN_CLIPPED = {"USA_US101-10_1_T-1": 23, "USA_US101-15_1_T-1": 1, "USA_US101-18_1_T-1": 21, "USA_US101-26_1_T-1": 2}
KNOWN_CLIPPED |= {"USA_US101-4_1_T-1": 3}


@pytest.mark.parametrize("path", ALL)
def test_features_of_every_logged_vehicle_are_finite(path: Path, expert_action_reference) -> None:
    """Expert extraction (the env's feature code) on each real file gives finite features, and the logged actions,
    with exactly the known number of components clipped to the bounds (counted again here from the log)."""
    from sb3_psgail.experts.demonstrations import extract_demonstrations, stack_demonstrations

    scene, _ = _loaded(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short vehicles are reported by a warning; counted below
        demos, report = extract_demonstrations([scene], return_report=True)
    obs, acts = stack_demonstrations(demos)
    assert np.isfinite(obs).all() and np.isfinite(acts).all()
    clipped, expected = expert_action_reference(scene, demos)
    assert report.num_clipped == clipped == KNOWN_CLIPPED.get(path.stem, 0)
    np.testing.assert_allclose(acts, np.concatenate(expected), atol=1e-5)
    assert report.num_kept + report.skipped_short[scene.scene_id] == scene.num_vehicles
