"""Bad recordings every loader must refuse (or drop and count) with the file, the line or vehicle, and the frame named:
implausible motion, infinite positions, a unit mix-up, bad options; and clipped expert actions reported."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.data.commonroad import load_commonroad
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.datatypes.errors import ColumnError, FrameError
from sb3_psgail.data.ngsim import load_ngsim
from sb3_psgail.data.plausibility import MAX_SPEED, ImplausibleMotionError, check_plausibility

from test_commonroad import STEPS, _lanelet, _scenario, _state, _write
from test_ngsim import rows_of, traffic, write_txt

US101 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad" / "USA_US101-1_1_T-1.xml"


def needs(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"shared data {path} not present (tests read ../shared/data next to the repository)")


# ----------------------------------------------------------------------------------------------------------------
# implausible motion
def test_commonroad_state_moved_100_km_names_file_vehicle_and_step(tmp_path):
    """The audit's case: one state of a real scene 100 km away loaded silently (speed 6.7e4 m/s)."""
    needs(US101)
    tree = ET.parse(US101)
    obstacle = tree.getroot().find("dynamicObstacle")
    state = obstacle.find("trajectory").findall("state")[10]
    x = state.find("position/point/x")
    x.text = str(float(x.text) + 100_000)
    path = tmp_path / "moved.xml"
    tree.write(path)
    vid, step = obstacle.get("id"), int(state.find("time/exact").text)
    with pytest.raises(ImplausibleMotionError, match=rf"moved\.xml: vehicle {vid} at frame {step}: moves 1e\+05 m"):
        load_commonroad(path)
    with pytest.warns(UserWarning, match="dropped 1 vehicle"):
        scene = load_commonroad(path, implausible="drop")
    assert scene.meta["implausible_dropped"] == 1 and scene.meta["implausible_vehicle_ids"] == [int(vid)]
    assert int(vid) not in scene.vehicle_ids and scene.num_vehicles == len(load_commonroad(US101).vehicle_ids) - 1


def test_commonroad_speed_beyond_the_limit(tmp_path):
    fast = "".join(_state(t, 8.0 * t) for t in STEPS[1:])  # 8 m per 0.1 s: 80 m/s
    obstacle = (
        '<dynamicObstacle id="5"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle>'
        f"</shape>{_state(0, 0.0, tag='initialState')}<trajectory>{fast}</trajectory></dynamicObstacle>"
    )
    path = _write(tmp_path, _scenario(_lanelet(1, 0.0, x1=200.0) + obstacle))
    with pytest.raises(ImplausibleMotionError, match=r"tiny\.xml: vehicle 5 at frame 1: moves 8 m in one step"):
        load_commonroad(path)


def test_ngsim_speed_beyond_the_limit_names_vehicle_and_frame(tmp_path):
    df = traffic(4, 60, np.random.default_rng(0))
    k = np.arange(60)
    fast = rows_of(9, 100 + k, 6.0, 30.0 * k, vel=300.0)  # 30 ft per frame: 91 m/s, under the 15 m split
    path = write_txt(__import__("pandas").concat([df, fast]), tmp_path / "fast.txt")
    with pytest.raises(ImplausibleMotionError, match=r"fast\.txt: vehicle 9 at frame 101: moves 9\.144 m in one step"):
        load_ngsim(path)
    with pytest.warns(UserWarning, match="dropped 1 vehicle"):
        (scene,) = load_ngsim(path, implausible="drop")
    assert 9 not in scene.vehicle_ids and scene.meta["implausible_dropped"] == 1


def test_acceleration_beyond_the_limit_and_bad_option():
    scene = make_straight_road_scene(3, 40)
    speed = scene.speed.copy()
    speed[1, 20:] += 30.0  # +30 m/s within a second (still below the speed limit)
    import dataclasses

    bad = dataclasses.replace(scene, speed=speed)
    pattern = rf"vehicle {scene.vehicle_ids[1]} at frame \d+: speed changes by 30 m/s in 1 s"
    with pytest.raises(ImplausibleMotionError, match=pattern):
        check_plausibility(bad)
    assert check_plausibility(scene) is scene  # plausible scenes pass unchanged
    with pytest.raises(ValueError, match="on_implausible must be"):
        check_plausibility(scene, "ignore")  # type: ignore[arg-type]
    assert MAX_SPEED == 60.0


# ----------------------------------------------------------------------------------------------------------------
# NGSIM values
@pytest.mark.parametrize("short_tracks", ["error", "drop"])
def test_ngsim_inf_position_is_named_as_inf(short_tracks, tmp_path):
    df = traffic(3, 30, np.random.default_rng(0))
    df.loc[40, "Local_Y"] = np.inf
    path = tmp_path / "inf.txt"
    df.to_csv(path, sep=" ", header=False, index=False)
    with pytest.raises(ColumnError, match=r"inf\.txt: line 41: Local_Y is inf \(expected a finite number\)"):
        load_ngsim(path, short_tracks=short_tracks)


def test_ngsim_values_times_1000_with_dropped_short_tracks_say_so(tmp_path):
    df = traffic(3, 30, np.random.default_rng(0))
    df["Local_Y"] *= 1000
    path = write_txt(df, tmp_path / "big.txt")
    with pytest.raises(FrameError, match=r"no track is left after dropping .* are the positions in feet\?"):
        load_ngsim(path, short_tracks="drop")


def test_commonroad_rejects_a_negative_smoothing_time(tmp_path):
    with pytest.raises(ValueError, match="smoothing_time must be a finite number >= 0 s, got -1"):
        load_commonroad(tmp_path / "whatever.xml", smoothing_time=-1)


# ----------------------------------------------------------------------------------------------------------------
# demonstrations
def test_clipped_expert_actions_are_reported_with_counts():
    import dataclasses

    scene = make_straight_road_scene(3, 40)
    speed = scene.speed.copy()
    speed[0, 20:] += 1.0  # +1 m/s in one frame: 10 m/s², beyond the 4 m/s² bound (but physically possible)
    with pytest.warns(UserWarning, match=r"clipped 1 expert action component\(s\) to \[-1, 1\] \(acceleration: 1, turn"):
        demos, report = extract_demonstrations([dataclasses.replace(scene, speed=speed)], return_report=True)
    assert (report.num_clipped, report.num_clipped_accel, report.num_clipped_turn, report.num_pairs_clipped) == (1, 1, 0, 1)
    assert report.clipped_per_scene == {scene.scene_id: 1} and report.as_dict()["num_clipped_accel"] == 1
    assert max(np.abs(d.actions).max() for d in demos) <= 1.0  # other code relies on |acts| <= 1


# ----------------------------------------------------------------------------------------------------------------
# ids, units, the cache, env options
def test_ngsim_vehicle_id_beyond_2_to_the_53_names_its_line_and_value(tmp_path):
    df = traffic(10, 60, np.random.default_rng(0))
    df["Vehicle_ID"] = df["Vehicle_ID"].astype(object)
    df.loc[500, "Vehicle_ID"] = 2**63 + 5  # wrapped to INT64_MIN with a numpy cast warning before
    path = write_txt(df, tmp_path / "ids.txt")
    with pytest.raises(ColumnError, match=r"ids\.txt: line 501: Vehicle_ID is 9223372036854775808, expected an integer"):
        load_ngsim(path)


def test_ngsim_file_in_metres_is_refused_as_feet_and_loads_as_metres(tmp_path):
    df = traffic(4, 60, np.random.default_rng(0))
    ft = 0.3048
    for col in ("Local_X", "Local_Y", "Global_X", "Global_Y", "v_Length", "v_Width", "v_Vel"):
        df[col] = df[col] * ft  # the same traffic, already in metres
    path = write_txt(df, tmp_path / "metric.txt")
    with pytest.raises(ColumnError, match=r"metric\.txt: median v_Length 4\.57 ft .* is the file in metres\? pass units='m'"):
        load_ngsim(path, units="ft")
    (scene,) = load_ngsim(path, units="m")
    (auto,) = load_ngsim(path)  # the default: every vehicle is a car in metres, none in feet
    assert auto.meta["units"] == "m"
    np.testing.assert_array_equal(auto.x, scene.x)
    (feet,) = load_ngsim(write_txt(traffic(4, 60, np.random.default_rng(0)), tmp_path / "feet.txt"))
    np.testing.assert_allclose(scene.length, feet.length, rtol=1e-3)
    np.testing.assert_allclose(scene.x[scene.present], feet.x[feet.present], atol=2e-3)
    with pytest.raises(ColumnError, match="is the file in feet"):
        load_ngsim(tmp_path / "feet.txt", units="m")


def test_an_edited_cache_json_is_not_served(tmp_path):
    from sb3_psgail.data.loading import load_scenes

    path = write_txt(traffic(4, 60, np.random.default_rng(0)), tmp_path / "rec.txt")
    cache = tmp_path / "cache"
    (first,) = load_scenes(path, cache_dir=cache)
    (jpath,) = cache.glob("*.json")
    jpath.write_text(jpath.read_text().replace('"dt": 0.1', '"dt": 0.7'))
    with pytest.warns(UserWarning, match="does not match the hash stored with its arrays"):
        (again,) = load_scenes(path, cache_dir=cache)
    assert again.dt == first.dt == 0.1
    (served,) = load_scenes(path, cache_dir=cache)  # rebuilt entry: served, and right
    assert served.dt == 0.1


def test_nan_reward_weights_are_rejected():
    from sb3_psgail.envs import DrivingVecEnv

    with pytest.raises(ValueError, match=r"reward_weights must be three finite .* got \(1\.0, nan, 1\.0\)"):
        DrivingVecEnv([make_straight_road_scene(5, 60)], n_slots=2, horizon=10, reward_weights=(1.0, float("nan"), 1.0))


def test_csv_missing_local_y_names_the_column(tmp_path):
    from sb3_psgail.data.loading import load_scenes

    df = traffic(3, 30, np.random.default_rng(0)).drop(columns=["Local_Y"])
    path = tmp_path / "portal.csv"
    df.to_csv(path, index=False)
    with pytest.raises(ColumnError, match=r"portal\.csv: missing column\(s\) Local_Y in the header"):
        load_scenes(path, cache_dir=None)
