"""The numba kernels against the numpy reference: same features, same flags, same projection; and the backend switch."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.sim import dynamics, features, kernels
from sb3_psgail.sim.config import DynamicsConfig, ObservationConfig
from sb3_psgail.sim.features import FEATURE_INDEX, NUM_FEATURES, VehicleSnapshot, compute_features
from sb3_psgail.datatypes.roadway import Frenet
from sb3_psgail.sim.simulator import InstanceSpec, Simulator

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
ROOT = Path(__file__).resolve().parents[2]
F = FEATURE_INDEX
#: Columns that are flags or counts: they must agree exactly, not within a tolerance.
FLAGS = [F[n] for n in ("is_colliding", "out_of_lane", "negative_velocity", "timegap_is_avail", "time_to_collision_is_avail")]
#: Features may differ by the last bits of numba's and numpy's sin/cos/atan2 (none did on the data tried).
ATOL = 1e-9

numba = pytest.importorskip("numba", reason="the 'numba' extra is not installed")


def both(fn, *args, **kwargs):
    """``fn`` run once with the numpy reference and once with the kernels."""
    with kernels.use_backend("numpy"):
        ref = fn(*args, **kwargs)
    with kernels.use_backend("numba"):
        new = fn(*args, **kwargs)
    return ref, new


def real_scenes(names: tuple[str, ...]) -> list:
    if not DATA.is_dir():
        pytest.skip(f"shared CommonRoad data not found at {DATA}")
    from sb3_psgail.data.commonroad import load_commonroad

    return [load_commonroad(DATA / f"USA_US101-{n}_1_T-1.xml") for n in names]


@pytest.fixture(scope="module")
def real_sim() -> Simulator:
    """Four real scenes (packing their roadways takes about a second each)."""
    return Simulator(real_scenes(("1", "8", "15", "23")))


def random_snapshot(rng: np.random.Generator, n: int, num_groups: int) -> tuple[VehicleSnapshot, Frenet]:
    """Vehicles crowded into small areas: overlaps, egos inside other boxes, ties in s, axis-aligned headings."""
    heading = rng.uniform(-np.pi, np.pi, n)
    heading[rng.random(n) < 0.2] = rng.choice([0.0, np.pi / 2, -np.pi, -np.pi / 2], size=None)  # dx == 0 beams
    s = rng.uniform(0, 80, n)
    s[rng.random(n) < 0.2] = 10.0  # ties: tied vehicles are not leaders of each other
    snap = VehicleSnapshot(
        x=rng.uniform(0, 40, n),
        y=rng.uniform(0, 12, n),
        heading=heading,
        speed=rng.normal(15, 8, n),  # some negative
        length=rng.uniform(2, 12, n),
        width=rng.uniform(1.2, 2.8, n),
        present=rng.random(n) < 0.9,
        group=rng.integers(0, num_groups, n),
        prev_speed=rng.normal(15, 8, (n, 2)),
        prev_heading=rng.uniform(-np.pi, np.pi, (n, 2)),
        prev_phi=rng.uniform(-0.5, 0.5, (n, 2)),
        prev_valid=rng.random((n, 2)) < 0.8,
    )
    frenet = Frenet(
        lane=rng.integers(0, 3, n),
        s=s,
        t=rng.normal(0, 2.5, n),
        lane_heading=rng.uniform(-np.pi, np.pi, n),
        curvature=rng.normal(0, 0.01, n),
        width=rng.uniform(2.9, 4.2, n),
        to_left_edge=rng.uniform(2, 12, n),
        to_right_edge=rng.uniform(2, 12, n),
    )
    return snap, frenet


def assert_same_features(ref: np.ndarray, new: np.ndarray) -> None:
    assert new.shape == ref.shape
    np.testing.assert_array_equal(new[:, FLAGS], ref[:, FLAGS])
    np.testing.assert_allclose(new, ref, rtol=0, atol=ATOL)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(
    "config",
    [
        ObservationConfig(),
        ObservationConfig(lidar_range=8.0, timegap_flag_missing=True, leader_max_distance=20, censor_time=2),
    ],
    ids=["paper", "odd"],
)
def test_features_match_the_numpy_reference_on_random_crowds(seed, config):
    rng = np.random.default_rng(seed)
    snap, frenet = random_snapshot(rng, n=120, num_groups=4)
    ego = rng.permutation(np.flatnonzero(snap.present))[:80]
    ref, new = both(compute_features, snap, frenet, ego, 0.1, config)
    assert_same_features(ref, new)
    # the crowd exercises what the kernel must get right: collisions, an ego inside a box, leaders, missing leaders
    assert ref[:, F["is_colliding"]].any()
    assert (ref[:, F["lidar_1"] : F["lidar_1"] + 20] == 0).all(axis=1).any()
    assert (ref[:, F["time_to_collision_is_avail"]] == 0).any() and (ref[:, F["time_to_collision_is_avail"]] == 1).any()


def test_features_of_no_egos_and_of_a_lone_vehicle():
    rng = np.random.default_rng(0)
    snap, frenet = random_snapshot(rng, n=5, num_groups=5)
    snap = snap._replace(present=np.ones(5, dtype=bool), group=np.arange(5))
    for ego in (np.zeros(0, dtype=np.int64), np.array([3])):
        ref, new = both(compute_features, snap, frenet, ego, 0.1)
        assert new.shape == (len(ego), NUM_FEATURES)
        if len(ego):
            assert_same_features(ref, new)


def test_projection_matches_the_numpy_reference(real_sim):
    rng = np.random.default_rng(1)
    batch = real_sim.roads
    road = rng.integers(0, len(batch.roadways), 3000)
    lo = np.array([batch.roadways[r].bounds()[:2] for r in road])
    hi = np.array([batch.roadways[r].bounds()[2:] for r in road])
    # mostly on and near the roads, some far off the grid (the brute-force fallback)
    p = lo - 40 + rng.random((3000, 2)) * (hi - lo + 80)
    ref, new = both(kernels.project, batch, road, p[:, 0], p[:, 1])
    np.testing.assert_array_equal(new.lane, ref.lane)
    for name in Frenet._fields[1:]:
        np.testing.assert_allclose(getattr(new, name), getattr(ref, name), rtol=0, atol=ATOL, err_msg=name)
    assert ref.s.shape == (3000,)


def test_an_episode_on_real_scenes_is_the_same_with_both_backends(real_sim):
    """10 instances of up to 10 controlled vehicles; hard random actions, so that vehicles collide and leave the road."""
    rng = np.random.default_rng(2)
    horizon = 30
    specs = []
    for k in range(10):
        scene = k % len(real_sim.scenes)
        for start in rng.permutation(np.arange(2, real_sim.scenes[scene].num_frames - horizon - 1)):
            cand = real_sim.window_candidates(scene, int(start), horizon, 2)
            if len(cand) >= 3:
                break
        specs.append(InstanceSpec(scene, int(start), np.sort(rng.choice(cand, min(10, len(cand)), replace=False)), horizon))
    n = sum(len(s.controlled) for s in specs)
    accel, turn = dynamics.denormalize_action(rng.uniform(-1, 1, (horizon, n, 2)) * [1.0, 1.0], real_sim.dynamics_config)

    def episode():
        state, first = real_sim.reset(specs)
        results = [first]
        for k in range(horizon):
            state, res = real_sim.step(state, accel[k], turn[k])
            results.append(res)
        return results, state

    (ref, ref_state), (new, new_state) = both(episode)
    for a, b in zip(ref, new, strict=True):
        assert_same_features(a.observation, b.observation)
        np.testing.assert_array_equal(b.is_colliding, a.is_colliding)
        np.testing.assert_array_equal(b.is_offroad, a.is_offroad)
    for name in ("x", "y", "heading", "speed", "phi"):
        np.testing.assert_allclose(getattr(new_state, name), getattr(ref_state, name), rtol=0, atol=ATOL)
    np.testing.assert_array_equal(new_state.frenet.lane, ref_state.frenet.lane)
    assert sum(r.is_colliding.sum() for r in ref) > 0 and sum(r.is_offroad.sum() for r in ref) > 0


def test_the_projected_log_is_the_same_with_both_backends():
    scenes = real_scenes(("8",))
    ref, new = both(Simulator, scenes)
    for name in Frenet._fields:
        np.testing.assert_allclose(getattr(new.bank_frenet, name), getattr(ref.bank_frenet, name), rtol=0, atol=ATOL)
    np.testing.assert_allclose(new.bank_phi, ref.bank_phi, rtol=0, atol=ATOL)


def test_expert_extraction_is_the_same_with_both_backends(real_sim):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short vehicles are skipped with a warning
        (ref, ref_report), (new, new_report) = both(
            extract_demonstrations, real_sim.scenes, simulator=real_sim, max_chunk=1500, return_report=True
        )
    assert new_report.as_dict() == ref_report.as_dict()
    assert [(d.scene_id, d.vehicle_id) for d in new] == [(d.scene_id, d.vehicle_id) for d in ref]
    for a, b in zip(ref, new, strict=True):
        np.testing.assert_array_equal(b.frames, a.frames)
        np.testing.assert_array_equal(b.actions, a.actions)
        assert_same_features(a.observations.astype(np.float64), b.observations.astype(np.float64))


# ----------------------------------------------------------------------------------------------------------------------
# the switch
def test_the_environment_variable_forces_the_numpy_path(monkeypatch):
    monkeypatch.setenv(kernels.ENV_VAR, "numpy")
    assert kernels.active_backend() == "numpy"

    def fail(*args, **kwargs):
        raise AssertionError("the kernel ran although the numpy path was forced")

    monkeypatch.setattr(kernels, "compute_features", fail)
    snap, frenet = random_snapshot(np.random.default_rng(0), 10, 1)
    features.compute_features(snap, frenet, np.flatnonzero(snap.present), 0.1)
    monkeypatch.setenv(kernels.ENV_VAR, "NUMBA")
    assert kernels.active_backend() == "numba"
    with kernels.use_backend("numpy"):  # the in-process override wins over the variable
        assert kernels.active_backend() == "numpy"
    assert kernels.active_backend() == "numba"


def test_a_bad_backend_name_is_rejected_naming_the_variable(monkeypatch):
    monkeypatch.setenv(kernels.ENV_VAR, "fortran")
    with pytest.raises(ValueError, match=f"{kernels.ENV_VAR} must be one of auto, numpy, numba, got 'fortran'"):
        kernels.active_backend()
    with pytest.raises(ValueError, match="backend must be one of"):
        kernels.set_backend("cuda")  # type: ignore[arg-type]


def test_without_numba_the_numpy_path_runs_and_asking_for_numba_says_which_extra(tmp_path):
    """In a subprocess where numba cannot be imported: auto falls back, =numba fails naming the extra."""
    script = textwrap.dedent(
        """
        import sys
        sys.modules["numba"] = None  # as if not installed: `import numba` raises ImportError
        import numpy as np
        from sb3_psgail.testing.scenes import make_straight_road_scene
        from sb3_psgail.sim import kernels, _numba_kernels  # the kernels module itself still imports
        from sb3_psgail.sim.simulator import Simulator, InstanceSpec
        assert kernels.active_backend() == "numpy"
        sim = Simulator([make_straight_road_scene(num_vehicles=8, num_frames=30, num_lanes=2)])
        state, res = sim.reset([InstanceSpec(0, 2, np.array([0, 1]), 10)])
        state, res = sim.step(state, np.zeros(2), np.zeros(2))
        assert res.observation.shape == (2, 66)
        kernels.set_backend("numba")
        try:
            kernels.active_backend()
        except RuntimeError as err:
            print(err)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop(kernels.ENV_VAR, None)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'pip install "sb3-psgail[numba]"' in proc.stdout


def test_the_default_is_the_kernels_when_numba_is_installed(monkeypatch):
    monkeypatch.delenv(kernels.ENV_VAR, raising=False)
    assert kernels.requested_backend() == "auto"
    assert kernels.active_backend() == "numba"
    sim = Simulator([make_straight_road_scene(num_vehicles=8, num_frames=30, num_lanes=2)])
    state, _ = sim.reset([InstanceSpec(0, 2, np.array([0, 1]), 10)])
    ref, new = both(sim.step, state, np.array([1.0, -2.0]), np.array([0.1, -0.05]))
    assert_same_features(ref[1].observation, new[1].observation)


def test_dynamics_match_the_numpy_reference(rng):
    n = 500
    args = (rng.uniform(-100, 100, n), rng.uniform(-100, 100, n), rng.uniform(-4, 4, n), rng.normal(10, 10, n))
    action = (rng.uniform(-4, 4, n), rng.uniform(-0.15, 0.15, n))
    config = DynamicsConfig(dt=0.1, n_substeps=3)
    ref, new = both(kernels.forward, *args, *action, config)
    for a, b in zip(ref, new, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=ATOL)
    assert (np.abs(new[2]) <= np.pi).all()
