"""Expert demonstrations: shapes and dtypes, the expert actions, and the skipping of vehicles seen too briefly."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations, stack_demonstrations
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.data.smoothing import smooth_trajectories
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.config import DynamicsConfig
from sb3_psgail.sim.features import FEATURE_INDEX
from sb3_psgail.sim.simulator import Simulator

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
F = FEATURE_INDEX
NUM_FRAMES = 40
SHORT = 6  # index of the vehicle seen for 3 frames
SHORT_FRAMES = (10, 11, 12)


def with_vehicle(base: Scene, x, y, speed, present, length=4.5, width=1.9) -> Scene:
    """``base`` plus one vehicle (heading 0), NaN where absent."""
    nan = np.where(present, 0.0, np.nan)
    return Scene(
        scene_id=base.scene_id,
        dt=base.dt,
        roadway=base.roadway,
        vehicle_ids=np.append(base.vehicle_ids, base.vehicle_ids.max() + 1),
        length=np.append(base.length, length),
        width=np.append(base.width, width),
        x=np.vstack([base.x, x + nan]),
        y=np.vstack([base.y, y + nan]),
        heading=np.vstack([base.heading, nan]),
        speed=np.vstack([base.speed, speed + nan]),
        present=np.vstack([base.present, present]),
    ).validate()


@pytest.fixture(scope="module")
def scene() -> Scene:
    """Six cruising vehicles, plus one seen for only 3 frames, 15 m ahead of vehicle 0 in its lane."""
    base = make_straight_road_scene(num_vehicles=6, num_frames=NUM_FRAMES, num_lanes=3)
    present = np.zeros(NUM_FRAMES, dtype=bool)
    present[list(SHORT_FRAMES)] = True
    return with_vehicle(base, base.x[0] + 15.0, 0.0, base.speed[0], present)


@pytest.fixture(scope="module")
def extracted(scene: Scene):
    with pytest.warns(UserWarning, match="skipped 1 of 7 vehicles"):
        return extract_demonstrations([scene], return_report=True)


def test_shapes_and_dtypes(scene: Scene, extracted, expert_action_reference):
    demos, report = extracted
    assert [d.vehicle_id for d in demos] == scene.vehicle_ids[:SHORT].tolist()
    for d in demos:
        # usable frames need two frames of history and one after: 2 .. num_frames - 2
        np.testing.assert_array_equal(d.frames, np.arange(2, NUM_FRAMES - 1))
        assert d.frames.dtype == np.int64
        assert d.observations.shape == (NUM_FRAMES - 3, 66) and d.observations.dtype == np.float32
        assert d.actions.shape == (NUM_FRAMES - 3, 2) and d.actions.dtype == np.float32
        assert np.isfinite(d.observations).all()
        assert len(d) == NUM_FRAMES - 3
    # cruising vehicles never leave the action bounds: nothing clipped, by the report and by a recount from the log
    assert report.num_clipped == expert_action_reference(scene, demos)[0] == 0
    obs, act = stack_demonstrations(demos)
    assert obs.shape == (6 * (NUM_FRAMES - 3), 66) and act.shape == (6 * (NUM_FRAMES - 3), 2)
    assert obs.dtype == act.dtype == np.float32


def test_actions_are_the_normalised_logged_actions(scene: Scene, extracted):
    demos, _ = extracted
    cfg = DynamicsConfig()
    for v, d in enumerate(demos):
        acc, turn = dynamics.inverse(scene.heading[v], scene.speed[v], scene.dt)
        expected = dynamics.normalize_action(acc[d.frames], turn[d.frames], cfg)
        np.testing.assert_allclose(d.actions, expected, atol=1e-6)
        # and the accel feature at frame f + 1 reads back the action taken at f
        np.testing.assert_allclose(d.observations[1:, F["accel"]], acc[d.frames[:-1]], atol=1e-4)


def test_short_vehicle_is_skipped_and_counted_but_seen(scene: Scene, extracted):
    demos, report = extracted
    assert report.skipped_short == {scene.scene_id: 1}
    assert report.num_vehicles == 7 and report.num_kept == 6
    assert report.num_pairs == sum(len(d) for d in demos) == 6 * (NUM_FRAMES - 3)
    assert report.as_dict()["skipped_short"] == {scene.scene_id: 1}
    # vehicle 0 sees it straight ahead (beam 10) while it is there: 15 m centre to centre, minus half its length
    lidar10 = demos[0].observations[:, F["lidar_10"]]
    frames = demos[0].frames
    for f in SHORT_FRAMES:
        assert lidar10[frames == f][0] == pytest.approx(15.0 - 2.25, abs=1e-4)
    for f in (SHORT_FRAMES[0] - 1, SHORT_FRAMES[-1] + 1):
        assert lidar10[frames == f][0] > 30.0  # only the next car of the lane, 40 m ahead
    # and it is vehicle 0's leader then
    gap = 15.0 - 4.5
    v0 = scene.speed[0, SHORT_FRAMES[0]]
    assert demos[0].observations[frames == SHORT_FRAMES[0], F["timegap"]][0] == pytest.approx(gap / v0, rel=1e-5)


@pytest.mark.parametrize("min_length, kept", [(9, 7), (10, 6)])
def test_min_length(scene: Scene, min_length: int, kept: int):
    # an eighth vehicle present for 12 frames has 12 - 3 = 9 usable ones (the 3-frame one is always skipped)
    present = np.zeros(NUM_FRAMES, dtype=bool)
    present[20:32] = True
    s = with_vehicle(scene, scene.x[1] + 20.0, 3.7, scene.speed[1], present)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos, report = extract_demonstrations([s], min_length=min_length, return_report=True)
    assert report.num_kept == kept and len(demos) == kept
    assert report.skipped_short[s.scene_id] == 8 - kept


def test_out_of_bounds_actions_are_clipped_and_counted(scene: Scene):
    base = make_straight_road_scene(num_vehicles=3, num_frames=30)
    speed = base.speed[0].copy()
    speed[15:] += 1.0  # +1 m/s in one frame: 10 m/s², beyond the 4 m/s² bound
    x = base.x[0] + 200.0  # well ahead of the others
    s = with_vehicle(base, x, 0.0, speed, np.ones(30, dtype=bool))
    demos, report = extract_demonstrations([s], return_report=True)
    assert report.num_clipped == 1
    d = demos[-1]
    assert d.actions[d.frames == 14, 0][0] == 1.0


def test_chunking_does_not_change_the_features(scene: Scene, extracted):
    demos, _ = extracted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        small = extract_demonstrations([scene], max_chunk=5)
    for a, b in zip(demos, small, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)


def test_several_scenes_and_a_shared_simulator(scene: Scene):
    other = make_straight_road_scene(num_vehicles=4, num_frames=20, rng=np.random.default_rng(5))
    other = Scene(**{**other.__dict__, "scene_id": "other"})
    sim = Simulator([scene, other])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos, report = extract_demonstrations([scene, other], simulator=sim, return_report=True)
    assert report.num_vehicles == 11 and report.num_kept == 10
    assert report.skipped_short == {scene.scene_id: 1, "other": 0}
    assert [d.scene_id for d in demos].count("other") == 4


def test_errors(scene: Scene):
    with pytest.raises(ValueError, match="min_length"):
        extract_demonstrations([scene], min_length=0)
    other = make_straight_road_scene(num_vehicles=2, num_frames=20)
    with pytest.raises(ValueError, match="same scenes"):
        extract_demonstrations([scene], simulator=Simulator([other]))
    with pytest.raises(ValueError, match="no demonstrations"):
        stack_demonstrations([])


def test_constant_speed_log_gives_zero_expert_accel():
    # a car at exactly 20 m/s along +x for 4 s: after smoothing, its expert accelerations must be ~0 everywhere,
    # including the ends of its run (a one-sided average there made them reach ±15 m/s² on the CommonRoad scenes)
    t = np.arange(40) * 0.1
    x = (20.0 * t)[None, :]
    present = np.ones((1, 40), dtype=bool)
    _, _, heading, speed = smooth_trajectories(x, np.zeros_like(x), present, 0.1)
    acc, _ = dynamics.inverse(heading, speed, 0.1)
    np.testing.assert_allclose(acc, 0.0, atol=0.1)


@pytest.mark.skipif(not DATA.is_dir(), reason="shared CommonRoad data not found at ../shared/data")
def test_real_scene(expert_action_reference):
    from sb3_psgail.data.commonroad import load_commonroad

    scene = load_commonroad(DATA / "USA_US101-8_1_T-1.xml")  # a loader error fails the test (it used to skip it)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos, report = extract_demonstrations([scene], return_report=True)
    assert report.num_vehicles == scene.num_vehicles
    assert report.num_kept + report.skipped_short[scene.scene_id] == scene.num_vehicles
    assert report.num_kept > 0
    obs, act = stack_demonstrations(demos)
    assert len(obs) == report.num_pairs and np.isfinite(obs).all()
    clipped, expected = expert_action_reference(scene, demos)
    assert report.num_clipped == clipped == 0  # this file's smoothed log stays within the bounds
    np.testing.assert_allclose(act, np.concatenate(expected), atol=1e-5)


def test_skipped_vehicles_warning_is_one_short_line_with_the_count(scene: Scene):
    # 30 scenes with one short vehicle each: the old warning listed every scene and ran to ~900 characters on real data
    scenes = [dataclasses.replace(scene, scene_id=f"recording-{i:02d}") for i in range(30)]
    with pytest.warns(UserWarning) as caught:
        extract_demonstrations(scenes)
    (warning,) = [w for w in caught if "skipped" in str(w.message)]
    text = str(warning.message)
    assert "skipped 30 of 210 vehicles" in text and "30 of 30 scenes" in text
    assert "\n" not in text and len(text) < 160 and "recording-" not in text
