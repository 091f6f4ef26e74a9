"""NGSIM raw loader and NGSIM geometry: units, layouts, frame checks, smoothing, lanes, error messages."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.ngsim.geometry import estimate_roadway, read_ngsim_centerlines, read_ngsim_geometry
from sb3_psgail.data.ngsim import TRACK_ID_STRIDE, TXT_COLUMNS, load_ngsim, sniff_ngsim_layout
from sb3_psgail.datatypes.roadway import Lane, Roadway

FT = 0.3048
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
PEACHTREE = DATA / "ngsim_raw_format" / "NGSIM_peachtree_5000rows.csv"
GEOMETRY = DATA / "ngsim_geometry"
T0_MS = 1_118_846_980_000  # a 13-digit epoch-ms start (June 2005)


def needs(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"shared data {path} not present (tests read ../shared/data next to the repository)")


def rows_of(vid, frame, local_x, local_y, *, lane=1, vel=50.0, length=15.0, width=6.0, gx=None, gy=None, gtime=None):
    """An NGSIM 18-column table (feet) for one or more vehicles; scalars broadcast."""
    frame = np.asarray(frame, dtype=np.int64)
    n = len(frame)
    b = lambda v: np.broadcast_to(np.asarray(v), (n,))  # noqa: E731
    df = pd.DataFrame({c: np.zeros(n) for c in TXT_COLUMNS})
    df["Vehicle_ID"] = b(vid).astype(np.int64)
    df["Frame_ID"] = frame
    df["Total_Frames"] = n
    df["Global_Time"] = b(T0_MS + 100 * frame if gtime is None else gtime).astype(np.int64)
    df["Local_X"], df["Local_Y"] = b(local_x), b(local_y)
    df["Global_X"] = b(local_y if gx is None else gx)
    df["Global_Y"] = b(local_x if gy is None else gy)
    df["v_Length"], df["v_Width"], df["v_Class"] = b(length), b(width), 2
    df["v_Vel"] = b(vel)
    df["Lane_ID"] = b(lane).astype(np.int64)
    return df


def write_txt(df: pd.DataFrame, path: Path) -> Path:
    df.to_csv(path, sep=" ", header=False, index=False, float_format="%.3f")
    return path


def traffic(n_vehicles: int, frames: int, rng: np.random.Generator, n_lanes: int = 5, noise_ft: float = 0.0) -> pd.DataFrame:
    """Vehicles entering at random frames, each in one lane at a constant speed of 30-60 ft/s."""
    veh = np.repeat(np.arange(n_vehicles), frames)
    k = np.tile(np.arange(frames), n_vehicles)
    start = rng.integers(1, 3 * frames, n_vehicles)
    speed = rng.uniform(30, 60, n_vehicles)
    lane = rng.integers(1, n_lanes + 1, n_vehicles)
    local_y = speed[veh] * k * 0.1 + rng.normal(0, noise_ft, len(k))
    local_x = 6 + 12 * (lane[veh] - 1) + rng.normal(0, noise_ft, len(k))
    return rows_of(veh + 1, start[veh] + k, local_x, local_y, lane=lane[veh], vel=speed[veh])


# ----------------------------------------------------------------------------------------------------------------
# units and layout
def test_units_known_answer(tmp_path):
    k = np.arange(20)
    path = write_txt(rows_of(7, 100 + k, 6.0, 100 + 5 * k, vel=50.0), tmp_path / "trajectories-test.txt")
    assert sniff_ngsim_layout(path) == "txt"
    (scene,) = load_ngsim(path, smoothing_time=0.0)
    assert scene.scene_id == "trajectories-test" and scene.first_frame == 100 and scene.dt == pytest.approx(0.1)
    assert scene.vehicle_ids.tolist() == [7]
    np.testing.assert_allclose(scene.length, [15 * FT])
    np.testing.assert_allclose(scene.width, [6 * FT])
    # 5 ft per 0.1 s = 50 ft/s = 15.24 m/s along +x (Local_Y); y = -Local_X; centre 7.5 ft behind the front
    np.testing.assert_allclose(scene.speed[0], 15.24, rtol=1e-9)
    np.testing.assert_allclose(scene.heading[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(scene.x[0], (100 + 5 * k) * FT - 7.5 * FT, rtol=1e-12)
    np.testing.assert_allclose(scene.y[0], -6 * FT)
    assert scene.meta["speed_check"]["mean_abs_diff_mps"] == pytest.approx(0.0, abs=1e-9)
    assert scene.meta["global_time"]["digits"] == 13
    assert scene.meta["global_time"]["epoch_start_s"] == pytest.approx(T0_MS / 1000 + 10.0)
    (front,) = load_ngsim(path, smoothing_time=0.0, shift_to_center=False)
    np.testing.assert_allclose(front.x[0], (100 + 5 * k) * FT, rtol=1e-12)


def test_smoothing_keeps_linear_motion_and_reduces_accel_noise(tmp_path):
    rng = np.random.default_rng(0)
    k = np.arange(300)
    df = rows_of(3, 1 + k, 6 + rng.normal(0, 0.3, 300), 50 * 0.1 * k + rng.normal(0, 0.3, 300), vel=50.0)
    path = write_txt(df, tmp_path / "noisy.txt")
    (raw,) = load_ngsim(path, smoothing_time=0.0)
    (smooth,) = load_ngsim(path, smoothing_time=0.5)
    inner = slice(20, -20)  # away from the track ends, where the EMA window is cut
    acc_raw = np.diff(raw.speed[0, inner]) / 0.1
    acc_smooth = np.diff(smooth.speed[0, inner]) / 0.1
    assert acc_smooth.std() < 0.1 * acc_raw.std()
    assert np.abs(smooth.speed[0, 20:-20] - 15.24).mean() < 0.1
    assert smooth.meta["speed_check"]["mean_abs_diff_mps"] < 0.2


def test_csv_layout_matches_txt(tmp_path):
    df = traffic(12, 40, np.random.default_rng(1))
    txt = write_txt(df, tmp_path / "a.txt")
    portal = df.rename(columns={"v_Length": "v_length"}).assign(O_Zone=np.nan, Location="us-101")
    portal.sample(frac=1.0, random_state=0).to_csv(
        tmp_path / "a.csv", index=False, float_format="%.3f"
    )  # the portal's rows are unordered
    assert sniff_ngsim_layout(tmp_path / "a.csv") == "csv"
    (a,) = load_ngsim(txt)
    (b,) = load_ngsim(tmp_path / "a.csv")
    assert b.meta["layout"] == "csv" and b.meta["location"] == "us-101"
    np.testing.assert_array_equal(a.vehicle_ids, b.vehicle_ids)
    for name in ("x", "y", "heading", "speed", "present"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9, err_msg=name)


def test_windows_split_a_recording(tmp_path):
    path = write_txt(traffic(30, 60, np.random.default_rng(2)), tmp_path / "rec.txt")
    (whole,) = load_ngsim(path)
    parts = load_ngsim(path, max_frames_per_scene=50)
    assert len(parts) == -(-whole.num_frames // 50)
    assert [p.scene_id for p in parts[:2]] == ["rec_w0", "rec_w1"]
    assert sum(p.num_frames for p in parts) == whole.num_frames
    for p in parts:  # each window holds exactly the whole recording's values at its frames
        assert p.num_frames <= 50
        cols = slice(p.first_frame - whole.first_frame, p.first_frame - whole.first_frame + p.num_frames)
        rows = np.searchsorted(whole.vehicle_ids, p.vehicle_ids)
        np.testing.assert_array_equal(whole.present[rows, cols], p.present)
        np.testing.assert_array_equal(whole.x[rows, cols], p.x)
    # a vehicle present across the first boundary is in both windows: last column of one, first of the next
    a, b = parts[0], parts[1]
    across = set(a.vehicle_ids[a.present[:, -1]]) & set(b.vehicle_ids[b.present[:, 0]])
    assert len(across) > 0


# ----------------------------------------------------------------------------------------------------------------
# frames
def test_duplicate_frame_names_vehicle_frame_and_lines(tmp_path):
    df = rows_of(7, [10, 11, 11, 12], 6.0, [0, 5, 5, 10])
    with pytest.raises(FrameError, match=r"dup\.txt.*vehicle 7: frame 11 appears twice on lines 2 and 3"):
        load_ngsim(write_txt(df, tmp_path / "dup.txt"))


def test_out_of_order_frames_in_txt(tmp_path):
    df = rows_of(7, [10, 12, 11, 13], 6.0, [0, 10, 5, 15])
    with pytest.raises(FrameError, match=r"order\.txt.*vehicle 7.*out of order.*line 2"):
        load_ngsim(write_txt(df, tmp_path / "order.txt"))
    (scene,) = load_ngsim(tmp_path / "order.txt", sort_rows=True)  # explicitly allowed
    assert scene.num_frames == 4


def test_single_frame_vehicle(tmp_path):
    df = pd.concat([rows_of(1, [5, 6, 7], 6.0, [0, 5, 10]), rows_of(2, [6], 18.0, 3.0)])
    path = write_txt(df, tmp_path / "one.txt")
    with pytest.raises(FrameError, match=r"one\.txt.*vehicle 2: only 1 frame\(s\) from frame 6 \(line 4\)"):
        load_ngsim(path)
    with pytest.warns(UserWarning, match="dropped 1 track"):
        (scene,) = load_ngsim(path, short_tracks="drop")
    assert scene.vehicle_ids.tolist() == [1]
    assert scene.meta["tracks"]["short_tracks_dropped"] == 1


def test_gaps_split_and_reused_ids(tmp_path):
    frames = np.r_[10:20, 25:35, 400:410]  # a dropout of 5 frames, then the id reused much later
    df = pd.concat([rows_of(4, frames, 6.0, np.r_[0:50:5, 75:125:5, 0:50:5]), rows_of(5, np.r_[10:20], 18, np.r_[0:50:5])])
    path = write_txt(df, tmp_path / "gaps.txt")
    (scene,) = load_ngsim(path)
    assert sorted(scene.vehicle_ids.tolist()) == [4, 5, 4 + TRACK_ID_STRIDE, 4 + 2 * TRACK_ID_STRIDE]
    assert scene.meta["tracks"]["gap_splits"] == 1 and scene.meta["tracks"]["id_reuse_splits"] == 1
    assert scene.meta["renamed_tracks"] == {str(4 + TRACK_ID_STRIDE): 4, str(4 + 2 * TRACK_ID_STRIDE): 4}
    first, last = scene.present_span()
    i = int(np.flatnonzero(scene.vehicle_ids == 4 + 2 * TRACK_ID_STRIDE)[0])
    assert scene.first_frame + first[i] == 400 and scene.first_frame + last[i] == 409
    with pytest.raises(FrameError, match=r"vehicle 4: frames jump from 19 \(line 10\) to 25 \(line 11\)"):
        load_ngsim(path, gaps="error")


def test_position_jump_splits_track(tmp_path):
    y = np.r_[0:50:5, 500:550:5]  # 450 ft in one frame: another vehicle under the same id
    (scene,) = load_ngsim(write_txt(rows_of(9, np.r_[1:21], 6.0, y), tmp_path / "jump.txt"))
    assert scene.num_vehicles == 2 and scene.meta["tracks"]["jump_splits"] == 1


# ----------------------------------------------------------------------------------------------------------------
# bad values
@pytest.mark.parametrize(
    ("edit", "error", "pattern"),
    [
        (lambda ln: [*ln[:2], " ".join(ln[2].split()[:-1]), *ln[3:]], ColumnError, r"line 3: Time_Headway is missing"),
        (lambda ln: [*ln[:2], ln[2] + " 1.0", *ln[3:]], ColumnError, r"Expected 18 fields in line 3"),
        (lambda ln: [*ln[:1], ln[1].replace("6.000", "abc", 1), *ln[2:]], ColumnError, r"line 2: column Local_X.*'abc'"),
        (lambda ln: [], DataError, r"not an NGSIM file"),
        (lambda ln: ["Vehicle_ID Frame_ID", *ln], DataError, r"not an NGSIM file"),
    ],
    ids=["missing-field", "extra-field", "not-a-number", "empty", "header-in-txt"],
)
def test_malformed_rows(tmp_path, edit, error, pattern):
    lines = write_txt(rows_of(1, [1, 2, 3, 4], 6.0, [0, 5, 10, 15]), tmp_path / "bad.txt").read_text().splitlines()
    (tmp_path / "bad.txt").write_text("\n".join(edit(lines)) + "\n")
    with pytest.raises(error, match=r"bad\.txt.*" + pattern):
        load_ngsim(tmp_path / "bad.txt")


@pytest.mark.parametrize(
    ("column", "values", "pattern"),
    [
        ("v_Length", [15, 15, 0, 15], r"line 3: v_Length must be > 0 ft"),
        ("Vehicle_ID", [1, 1, 1.5, 1], r"line 3: Vehicle_ID must be an integer"),
        ("Global_Time", T0_MS + 40 * np.arange(4), r"Global_Time advances 40 per frame"),
        ("Global_Time", T0_MS + np.arange(4), r"13 digits \(epoch ms\) but advances 1 per frame"),
    ],
    ids=["zero-length", "fractional-id", "odd-clock", "13-digit-not-ms"],
)
def test_bad_values(tmp_path, column, values, pattern):
    df = rows_of(1, [1, 2, 3, 4], 6.0, [0, 5, 10, 15])
    df[column] = values
    path = tmp_path / "val.txt"
    df.to_csv(path, sep=" ", header=False, index=False)
    with pytest.raises(ColumnError, match=r"val\.txt.*" + pattern):
        load_ngsim(path)


def test_csv_missing_column_and_value(tmp_path):
    df = rows_of(1, [1, 2, 3], 6.0, [0, 5, 10])
    df.drop(columns=["Lane_ID"]).to_csv(tmp_path / "nolane.csv", index=False)
    with pytest.raises(ColumnError, match=r"nolane\.csv.*missing column\(s\) Lane_ID"):
        load_ngsim(tmp_path / "nolane.csv")
    df.loc[1, "Local_Y"] = np.nan
    df.to_csv(tmp_path / "nan.csv", index=False)
    with pytest.raises(ColumnError, match=r"nan\.csv.*line 3: Local_Y is missing"):
        load_ngsim(tmp_path / "nan.csv")


# ----------------------------------------------------------------------------------------------------------------
# the portal excerpt: 10-digit Global_Time
def test_peachtree_portal_csv():
    needs(PEACHTREE)
    # the excerpt samples rows sparsely: some vehicles keep one row per recording period
    with pytest.raises(FrameError, match=r"NGSIM_peachtree_5000rows\.csv.*only 1 frame"):
        load_ngsim(PEACHTREE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_ngsim(PEACHTREE, short_tracks="drop")
    # two recording periods (12:45 and 16:00) whose Vehicle_ID/Frame_ID restart: clock offsets 11 700 s apart
    assert [s.scene_id for s in scenes] == [
        "NGSIM_peachtree_5000rows_peachtree_p0",
        "NGSIM_peachtree_5000rows_peachtree_p1",
    ]
    gt = scenes[0].meta["global_time"]
    assert gt["digits"] == 10 and gt["ticks_per_frame"] == 100.0
    assert gt["epoch_start_s"] is None and "not an epoch" in gt["note"]  # never read as a date
    meta = scenes[0].meta
    assert meta["rows_read"] == 5000 and meta["layout"] == "csv"
    assert meta["rows_used"] + meta["tracks"]["short_track_rows_dropped"] == 5000
    assert sum(s.present.sum() for s in scenes) == meta["rows_used"]
    for s in scenes:
        assert s.dt == pytest.approx(0.1)
        assert np.all((s.length > 3.5) & (s.length < 14)) and np.all((s.width > 1.5) & (s.width < 2.5))
        assert np.nanmax(s.speed) < 25  # an arterial: below 90 km/h
        assert {ln.lane_id for ln in s.roadway.lanes} <= {"1", "2", "11"}


# ----------------------------------------------------------------------------------------------------------------
# roadway estimated from Lane_ID
def test_estimated_lanes_follow_lane_ids(tmp_path):
    df = traffic(200, 30, np.random.default_rng(3), n_lanes=6, noise_ft=0.5)
    ramp = rows_of(999, np.r_[1:31], 6 + 12 * 6, np.r_[0:300:10], lane=7)  # a ramp lane right of lane 6
    (scene,) = load_ngsim(write_txt(pd.concat([df, ramp]), tmp_path / "lanes.txt"))
    lanes = scene.roadway.lanes
    assert [ln.lane_id for ln in lanes] == ["1", "2", "3", "4", "5", "6", "7"]  # left to right
    assert [ln.left for ln in lanes] == [-1, 0, 1, 2, 3, 4, 5]
    assert [ln.right for ln in lanes] == [1, 2, 3, 4, 5, 6, -1]
    for i, ln in enumerate(lanes):
        np.testing.assert_allclose(ln.centerline[:, 1], -(6 + 12 * i) * FT, atol=0.1)
        np.testing.assert_allclose(ln.width, 12 * FT, atol=0.1)
    assert (np.diff(lanes[0].centerline[:, 0]) > 0).all()  # along +x, the driving direction
    assert scene.meta["roadway_check"]["fraction_against_lane_direction"] == 0.0
    assert scene.meta["roadway_check"]["fraction_outside_lanes"] < 0.01


def test_estimate_roadway_single_lane_falls_back():
    road, info = estimate_roadway(np.linspace(0, 100, 50), np.zeros(50), np.ones(50, dtype=int), lane_width=3.5)
    assert road.num_lanes == 1 and info["lanes"]["1"]["width_source"] == "fallback"
    np.testing.assert_allclose(road.lanes[0].width, 3.5)


# ----------------------------------------------------------------------------------------------------------------
# NGSIM.jl geometry files
@pytest.mark.parametrize(("site", "n_lanes", "heading_deg"), [("101", 6, (-90, 0)), ("80", 8, (60, 120))])
def test_geometry_files(site, n_lanes, heading_deg):
    needs(GEOMETRY)
    road = read_ngsim_geometry(GEOMETRY / f"centerlines{site}.txt", GEOMETRY / f"boundaries{site}.txt")
    assert road.num_lanes == n_lanes and road.name == f"centerlines{site}"
    through = [ln for ln in road.lanes if ln.lane_id.startswith("centerline")]
    assert [ln.lane_id for ln in through] == [f"centerline{k}" for k in range(1, len(through) + 1)]  # lane 1 leftmost
    for i, ln in enumerate(road.lanes):
        assert 3.0 <= np.median(ln.width) <= 4.5, ln.lane_id
        assert 2.4 <= ln.width.min() and ln.width.max() <= 5.5, ln.lane_id
        if ln.right >= 0 and ln.lane_id.startswith("centerline") and road.lanes[ln.right].lane_id.startswith("centerline"):
            assert road.lanes[ln.right].left == i
        d = ln.centerline[-1] - ln.centerline[0]
        # US-101 is recorded southbound (runs south-east here), I-80 eastbound (runs north here)
        assert heading_deg[0] < np.degrees(np.arctan2(d[1], d[0])) < heading_deg[1], ln.lane_id
    assert road.lanes[0].left == -1 and road.lanes[-1].right == -1
    assert {ln.lane_id for ln in road.lanes} - {ln.lane_id for ln in through} == (
        {"auxilliary"} if site == "101" else {"onramp", "offramp"}
    )


def test_geometry_reversed_centerline_is_rejected(tmp_path):
    needs(GEOMETRY)
    text = (GEOMETRY / "centerlines101.txt").read_text().splitlines()
    start = text.index("centerline3") + 2
    n = int(text[start - 1])
    text[start : start + n] = text[start : start + n][::-1]
    (tmp_path / "centerlines_rev.txt").write_text("\n".join(text))
    with pytest.raises(GeometryError, match=r"centerlines_rev\.txt.*'centerline3' runs against"):
        read_ngsim_geometry(tmp_path / "centerlines_rev.txt")


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        ("CENTRELINES\n1\n", r"line 1: expected the header word 'CENTERLINES'"),
        ("CENTERLINES\n1\nCENTERLINE\na\n3\n0 0\n1 x\n2 0\n", r"line 7: expected 'x y'"),
        ("CENTERLINES\n1\nCENTERLINE\na\n3\n0 0\n1 0\n", r"file ends early"),
        ("CENTERLINES\n1\nCENTERLINE\na\n2\n0 0\n1 0\nCENTERLINE\n", r"line 8: unexpected 'CENTERLINE'"),
    ],
    ids=["header", "point", "truncated", "extra"],
)
def test_geometry_format_errors(tmp_path, content, pattern):
    (tmp_path / "g.txt").write_text(content)
    with pytest.raises(GeometryError, match=r"g\.txt.*" + pattern):
        read_ngsim_centerlines(tmp_path / "g.txt")


def _along_us101(tmp_path: Path, reverse: bool = False) -> Path:
    """Two vehicles driving centerline3 of US-101 in NGSIM global feet (or against it)."""
    line = read_ngsim_centerlines(GEOMETRY / "centerlines101.txt")["centerline3"] / FT
    s = np.r_[0:400] * 0.1 * 45  # 45 ft/s
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    arc = np.r_[0, np.cumsum(seg)]
    s = arc[-1] - 100 - s if reverse else s + 100
    gx, gy = np.interp(s, arc, line[:, 0]), np.interp(s, arc, line[:, 1])
    df = pd.concat([rows_of(v, np.r_[1:401], 30.0, s, gx=gx, gy=gy, vel=45.0, lane=3) for v in (1, 2)])
    df.loc[df.Vehicle_ID == 2, "Vehicle_ID"] = 2  # same path, distinct ids
    return write_txt(df, tmp_path / "trajectories-us101.txt")


def test_global_coordinates_with_geometry(tmp_path):
    needs(GEOMETRY)
    path = _along_us101(tmp_path)
    (scene,) = load_ngsim(path, geometry=GEOMETRY / "centerlines101.txt")
    assert scene.roadway.name == "centerlines101" and scene.meta["geometry"]["boundaries"].endswith("boundaries101.txt")
    assert scene.meta["roadway_check"]["median_offset_from_centerline_m"] < 0.5
    assert scene.meta["roadway_check"]["fraction_against_lane_direction"] == 0.0
    np.testing.assert_allclose(np.nanmedian(scene.speed), 45 * FT, rtol=1e-3)
    assert 1.9e6 < np.nanmin(scene.x) and np.nanmax(scene.x) < 2.0e6  # Global_X in metres
    with pytest.raises(GeometryError, match=r"drive against the centrelines of 'centerlines101'"):
        load_ngsim(_along_us101(tmp_path, reverse=True), geometry=GEOMETRY / "centerlines101.txt")
    with pytest.raises(GeometryError, match=r"from the nearest centreline of .centerlines80.*geometry of this recording"):
        load_ngsim(path, geometry=GEOMETRY / "centerlines80.txt")


def test_roadway_object_as_geometry(tmp_path):
    k = np.arange(30)
    road = Roadway((Lane(np.array([[0.0, 0.0], [100.0, 0.0]]), 3.7, lane_id="only"),), name="test road")
    path = write_txt(rows_of(1, 1 + k, 0.0, 0.0, gx=10 + 4 * k, gy=0.5, vel=40.0), tmp_path / "g.txt")
    (scene,) = load_ngsim(path, geometry=road, smoothing_time=0.0)
    assert scene.roadway is road
    np.testing.assert_allclose(scene.y[0], 0.5 * FT)
    np.testing.assert_allclose(scene.speed[0], 40 * FT)


def test_empty_windows_are_skipped_and_counted(tmp_path):
    df = pd.concat([rows_of(1, np.r_[1:31], 6.0, np.r_[0:150:5]), rows_of(2, np.r_[201:231], 6.0, np.r_[0:150:5])])
    with pytest.warns(UserWarning, match="3 window"):
        scenes = load_ngsim(write_txt(df, tmp_path / "sparse.txt"), max_frames_per_scene=50)
    assert [s.scene_id for s in scenes] == ["sparse_w0", "sparse_w4"]
    assert [(s.first_frame, s.num_frames) for s in scenes] == [(1, 50), (201, 30)]
    assert scenes[0].meta["window"] == {"index": 0, "count": 5, "frames": [1, 50], "empty_windows_skipped": 3}


# ----------------------------------------------------------------------------------------------------------------
# properties (hypothesis)
_track = st.tuples(
    st.integers(1, 40),  # first frame
    st.integers(2, 25),  # frames
    st.integers(1, 5),  # lane
    st.floats(0.0, 1000.0),  # first Local_Y. Units: ft
    st.floats(5.0, 80.0),  # speed. Units: ft/s
    st.floats(-2.0, 2.0),  # lateral offset in the lane. Units: ft
    st.floats(10.0, 39.0),  # length. Units: ft (the loader rejects a median vehicle over 12 m as a units mistake)
    st.floats(5.0, 8.5),  # width. Units: ft
)


@settings(max_examples=30, deadline=None)
@given(tracks=st.lists(_track, min_size=1, max_size=6))
def test_property_ngsim_writer_and_loader_round_trip(tmp_path_factory, tracks):
    """Any set of tracks written by the NGSIM writer of the synthetic generator loads back, unsmoothed and unshifted,
    as the same vehicles at the same frames and positions (to the writer's 0.001 ft), lengths and widths (0.01 ft)."""
    from sb3_psgail.data.synthetic import NGSIM_COLUMNS, write_ngsim_txt

    parts = []
    for vid, (first, n, lane, y0, speed, offset, length, width) in enumerate(tracks, start=1):
        k = np.arange(n)
        df = rows_of(vid, first + k, 6.0 + 12.0 * (lane - 1) + offset, y0 + speed * 0.1 * k, lane=lane, vel=speed,
                     length=length, width=width)  # fmt: skip
        parts.append(df)
    table = pd.concat(parts, ignore_index=True)
    assert set(NGSIM_COLUMNS) <= set(table.columns)
    path = write_ngsim_txt(table, tmp_path_factory.mktemp("ngsim") / "trajectories-property.txt")
    (scene,) = load_ngsim(path, smoothing_time=0.0, shift_to_center=False)
    assert scene.vehicle_ids.tolist() == list(range(1, len(tracks) + 1))
    for v, (first, n, lane, y0, speed, offset, length, width) in enumerate(tracks):
        frames = first + np.arange(n) - scene.first_frame
        assert scene.present[v].sum() == n and scene.present[v, frames].all()
        np.testing.assert_allclose(scene.x[v, frames], (y0 + speed * 0.1 * np.arange(n)) * FT, atol=0.0006 * FT)
        np.testing.assert_allclose(scene.y[v, frames], -(6.0 + 12.0 * (lane - 1) + offset) * FT, atol=0.0006 * FT)
        assert scene.length[v] == pytest.approx(length * FT, abs=0.006 * FT)
        assert scene.width[v] == pytest.approx(width * FT, abs=0.006 * FT)
