"""Mirrored scenes: every feature of the mirror image is the recording's, reflected left for right."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.data import load_scenes
from sb3_psgail.data.augment import MIRROR_SUFFIX, mirror_scene, with_mirror_images
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.sim.features import FEATURE_INDEX, NUM_FEATURES

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
US101 = DATA / "ngsim_us101_commonroad"
I80 = DATA / "ngsim_i80_pairs"

pytestmark = pytest.mark.skipif(not US101.is_dir() or not I80.is_dir(), reason="needs ../shared/data (real recordings)")


def reflection() -> tuple[np.ndarray, np.ndarray]:
    """Column permutation and signs that take a vehicle's features to those of its mirror image."""
    f = FEATURE_INDEX
    idx, sign = np.arange(NUM_FEATURES), np.ones(NUM_FEATURES)
    for name in (
        "relative_offset",
        "relative_heading",
        "lane_curvature",
        "turn_rate_global",
        "angular_rate_global",
        "turn_rate_frenet",
        "angular_rate_frenet",
    ):
        sign[f[name]] = -1.0
    for a, b in (("markerdist_left", "markerdist_right"), ("distance_road_edge_left", "distance_road_edge_right")):
        idx[f[a]], idx[f[b]] = f[b], f[a]
    # beam 20 points ahead and beam 10 behind; beam k and beam 20 - k are each other's reflection
    for k in (*range(1, 10), *range(11, 20)):
        for prefix in ("lidar_", "rangerate_lidar_"):
            idx[f[f"{prefix}{k}"]] = f[f"{prefix}{20 - k}"]
    return idx, sign


def one_scene(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return next(iter(load_scenes(str(path), ignore_unknown=True)))


@pytest.mark.parametrize(
    "path",
    [US101 / "USA_US101-10_1_T-1.xml", US101 / "USA_US101-14_1_T-1.xml", I80 / "trajectories-i80-pair-101-92.txt"],
    ids=lambda p: p.name,
)
def test_mirror_reflects_every_feature_and_turn(path: Path) -> None:
    scene = one_scene(path)
    mirror = mirror_scene(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        original, mirrored = extract_demonstrations([scene]), extract_demonstrations([mirror])
    assert [d.vehicle_id for d in original] == [d.vehicle_id for d in mirrored]
    obs = np.concatenate([d.observations for d in original])
    obs_m = np.concatenate([d.observations for d in mirrored])
    idx, sign = reflection()
    np.testing.assert_allclose(obs_m, obs[:, idx] * sign, atol=1e-6)
    act, act_m = np.concatenate([d.actions for d in original]), np.concatenate([d.actions for d in mirrored])
    np.testing.assert_allclose(act_m, act * np.array([1.0, -1.0]), atol=1e-9)
    # the reflection matters: these roads are not symmetric, so the turn actions do not simply repeat
    assert np.abs(obs[:, FEATURE_INDEX["relative_offset"]]).max() > 0.1


def test_mirror_keeps_speeds_and_names_itself() -> None:
    scene = one_scene(US101 / "USA_US101-12_1_T-1.xml")
    mirror = mirror_scene(scene)
    assert mirror.scene_id == scene.scene_id + MIRROR_SUFFIX
    assert mirror.meta["mirrored_from"] == scene.scene_id
    np.testing.assert_array_equal(mirror.present, scene.present)
    np.testing.assert_array_equal(mirror.speed[scene.present], scene.speed[scene.present])
    np.testing.assert_array_equal(mirror.y[scene.present], -scene.y[scene.present])
    lanes, lanes_m = scene.roadway.lanes, mirror.roadway.lanes
    assert [(ln.left, ln.right) for ln in lanes_m] == [(ln.right, ln.left) for ln in lanes]
    with pytest.raises(ValueError, match="already mirrored"):
        mirror_scene(mirror)
    both = with_mirror_images([scene])
    assert [s.scene_id for s in both] == [scene.scene_id, mirror.scene_id]
