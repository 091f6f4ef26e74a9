"""The batched scene simulator: exact replay, controlled vehicles, instance management, agreement with the expert."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import Demonstration, extract_demonstrations
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.features import FEATURE_INDEX
from sb3_psgail.sim.simulator import InstanceSpec, Simulator, SimState

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
# a real scene of moderate size (27 vehicles, 76 frames); the biggest, US101-23, is replayed once on its own
REAL = DATA / "USA_US101-8_1_T-1.xml"
F = FEATURE_INDEX


def load_real(path: Path = REAL) -> Scene:
    """A real CommonRoad scene, or a skip when the data is absent (a loader error fails the test)."""
    if not path.is_file():
        pytest.skip(f"shared CommonRoad data not found at {path}")
    from sb3_psgail.data.commonroad import load_commonroad

    return load_commonroad(path)


@pytest.fixture(scope="module")
def synthetic() -> Scene:
    return make_straight_road_scene(num_vehicles=12, num_frames=60, num_lanes=3)


@pytest.fixture(scope="module")
def real() -> Scene:
    return load_real()


@pytest.fixture(scope="module")
def sim_both(synthetic: Scene, real: Scene) -> Simulator:
    """Scene 0 synthetic, scene 1 real; built once because packing a real roadway takes seconds."""
    return Simulator([synthetic, real])


@pytest.fixture(scope="module")
def demos_both(sim_both: Simulator) -> dict[tuple[int, int], Demonstration]:
    """Demonstrations of both scenes by (scene index, vehicle id)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short vehicles are skipped with a warning; not what is tested here
        demos = extract_demonstrations(sim_both.scenes, simulator=sim_both)
    ids = [s.scene_id for s in sim_both.scenes]
    return {(ids.index(d.scene_id), d.vehicle_id): d for d in demos}


def assert_replays_log(sim: Simulator, k: int, start: int, horizon: int) -> None:
    scene = sim.scenes[k]
    state, res = sim.reset([InstanceSpec(k, start, np.zeros(0, dtype=np.int64), horizon)])
    assert res.observation.shape == (0, 66)
    vid = state.vid
    # every vehicle seen in the window takes part, absent ones included
    np.testing.assert_array_equal(vid, np.flatnonzero(scene.present[:, start : start + horizon + 1].any(axis=1)))
    for t in range(horizon + 1):
        f = start + t
        for name in ("x", "y", "heading", "speed", "present"):
            np.testing.assert_array_equal(getattr(state, name), getattr(scene, name)[vid, f], err_msg=f"{name} frame {f}")
        ok = state.present
        fr = sim.roads.project(sim.scene_road[k], scene.x[vid[ok], f], scene.y[vid[ok], f])
        np.testing.assert_allclose(state.frenet.t[ok], fr.t, atol=1e-12)
        np.testing.assert_array_equal(state.frenet.lane[ok], fr.lane)
        if t < horizon:
            state, res = sim.step(state, np.zeros(0), np.zeros(0))
    assert state.done.all()


class TestReplay:
    def test_synthetic_scene_bit_for_bit(self, synthetic: Scene):
        assert_replays_log(Simulator([synthetic]), 0, start=2, horizon=synthetic.num_frames - 3)

    def test_synthetic_scene_with_entries_and_exits(self, synthetic: Scene):
        present = synthetic.present.copy()
        present[0, :20] = False  # enters at frame 20
        present[1, 35:] = False  # leaves after frame 34
        nan = np.where(present, 0.0, np.nan)
        scene = Scene(
            "gappy", synthetic.dt, synthetic.roadway, synthetic.vehicle_ids, synthetic.length, synthetic.width,
            synthetic.x + nan, synthetic.y + nan, synthetic.heading + nan, synthetic.speed + nan, present,
        ).validate()  # fmt: skip
        assert_replays_log(Simulator([scene]), 0, start=5, horizon=50)

    def test_real_scene_bit_for_bit(self, sim_both: Simulator, real: Scene):
        assert_replays_log(sim_both, 1, start=2, horizon=real.num_frames - 3)

    def test_biggest_real_scene_bit_for_bit(self):
        scene = load_real(DATA / "USA_US101-23_1_T-1.xml")
        assert_replays_log(Simulator([scene]), 0, start=2, horizon=scene.num_frames - 3)


class TestControlled:
    def test_controlled_vehicles_keep_going_after_a_collision(self, synthetic: Scene):
        # vehicles 0 and 3 share lane 0, 40 m apart: the rear one floors it, the front one brakes hard
        sim = Simulator([synthetic])
        state, _ = sim.reset([InstanceSpec(0, 2, np.array([0, 3]), 50)])
        first_hit = None
        for k in range(50):
            prev = state
            state, res = sim.step(state, np.array([9.0, -9.0]), np.zeros(2))  # clipped to +-4 m/s²
            np.testing.assert_array_equal(res.accel, [4.0, -4.0])
            c = state.controlled
            assert state.present[c].all()
            np.testing.assert_allclose(state.speed[c], prev.speed[c] + np.array([4.0, -4.0]) * 0.1)
            assert (state.x[c] > prev.x[c]).all()  # still moving forward, whatever happened
            if first_hit is None and res.is_colliding.any():
                first_hit = k
        assert first_hit is not None and first_hit < 40, "the two vehicles should have collided"
        assert state.done.all()
        assert res.hard_brake.tolist() == [False, True]

    def test_step_follows_the_dynamics_and_logged_vehicles_the_log(self, synthetic: Scene):
        sim = Simulator([synthetic])
        state, _ = sim.reset([InstanceSpec(0, 4, np.array([5, 2]), 20)])
        acc, turn = np.array([1.0, -2.0]), np.array([0.05, -0.1])
        c = state.controlled
        exp = dynamics.forward(state.x[c], state.y[c], state.heading[c], state.speed[c], acc, turn, sim.dynamics_config)
        new, res = sim.step(state, acc, turn)
        for got, want in zip((new.x[c], new.y[c], new.heading[c], new.speed[c]), exp, strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(new.vid[c], [5, 2])  # slot order is the spec's order
        logged = ~new.is_controlled
        np.testing.assert_array_equal(new.x[logged], synthetic.x[new.vid[logged], 5])
        # history shifts by one step; the turn-rate feature reads the applied turn rate back
        np.testing.assert_array_equal(new.prev_speed[:, 0], state.speed)
        np.testing.assert_allclose(res.observation[:, F["turn_rate_global"]], turn, atol=1e-12)
        np.testing.assert_allclose(res.observation[:, F["accel"]], acc, atol=1e-12)

    def test_instances_only_see_their_own_vehicles(self, sim_both: Simulator):
        sim = sim_both
        cand = sim.window_candidates(1, 20, 10, 2)[:3]
        specs = [
            InstanceSpec(0, 2, np.array([0, 4]), 10),
            InstanceSpec(1, 20, cand, 10),
            InstanceSpec(0, 2, np.array([7]), 10),
        ]
        _, together = sim.reset(specs)
        alone = np.concatenate([sim.reset([s])[1].observation for s in specs])
        np.testing.assert_array_equal(together.observation, alone)


class TestInstances:
    def test_reset_instances_replaces_one_and_keeps_the_others(self, synthetic: Scene):
        sim = Simulator([synthetic])
        specs = [InstanceSpec(0, 2, np.array([0, 1]), 40), InstanceSpec(0, 10, np.array([4]), 30)]
        state, _ = sim.reset(specs)
        rng = np.random.default_rng(0)
        for _ in range(3):
            state, _ = sim.step(state, rng.uniform(-2, 2, 3), rng.uniform(-0.1, 0.1, 3))
        new_spec = InstanceSpec(0, 20, np.array([6, 9]), 25)
        new = sim.reset_instances(state, [1], [new_spec])
        assert new.specs == (specs[0], new_spec)
        assert new.t.tolist() == [3, 0]
        keep_old, keep_new = state.inst == 0, new.inst == 0
        for name in ("x", "y", "heading", "speed", "present", "phi", "prev_speed", "prev_valid", "vid", "is_controlled"):
            np.testing.assert_array_equal(getattr(new, name)[keep_new], getattr(state, name)[keep_old], err_msg=name)
        for a, b in zip(new.frenet, state.frenet, strict=True):
            np.testing.assert_array_equal(a[keep_new], b[keep_old])
        # the new instance starts from the log at its start frame, with 3 controlled slots in total
        fresh = new.inst == 1
        np.testing.assert_array_equal(new.x[fresh], synthetic.x[new.vid[fresh], 20])
        np.testing.assert_array_equal(new.vid[new.controlled], [0, 1, 6, 9])
        # the kept instance observes and steps exactly as it would have without the reset
        np.testing.assert_array_equal(sim.observe(new).observation[:2], sim.observe(state).observation[:2])
        acc, turn = np.array([1.0, -1.0, 0.5, 0.0]), np.zeros(4)
        after_new, res_new = sim.step(new, acc, turn)
        after_old, res_old = sim.step(state, acc[:3], turn[:3])
        np.testing.assert_array_equal(res_new.observation[:2], res_old.observation[:2])
        np.testing.assert_array_equal(after_new.x[keep_new], after_old.x[keep_old])

    def test_a_replaced_instance_is_assembled_as_a_fresh_reset_field_by_field(self, synthetic: Scene):
        sim = Simulator([synthetic])
        a, b = InstanceSpec(0, 2, np.array([1, 0]), 40), InstanceSpec(0, 20, np.array([9, 6]), 25)
        state, _ = sim.reset([a, InstanceSpec(0, 10, np.array([4]), 30), a])
        replaced = sim.reset_instances(state, [1], [b])
        fresh, _ = sim.reset([a, b, a])
        for field in dataclasses.fields(SimState):
            got, want = getattr(replaced, field.name), getattr(fresh, field.name)
            if field.name == "specs":
                assert got == want
                continue
            for g, w in zip(got, want, strict=True) if field.name == "frenet" else [(got, want)]:
                assert g.dtype == w.dtype, field.name
                np.testing.assert_array_equal(g, w, err_msg=field.name)
        # the controlled rows follow each spec's order, not the vehicles' index order
        np.testing.assert_array_equal(fresh.vid[fresh.controlled], [1, 0, 9, 6, 1, 0])
        np.testing.assert_array_equal(fresh.inst[fresh.controlled], [0, 0, 1, 1, 2, 2])

    @pytest.mark.parametrize("k, start", [(0, 7), (1, 30)], ids=["synthetic", "real"])
    def test_observation_at_reset_equals_expert_features(self, sim_both: Simulator, demos_both, k: int, start: int):
        scene = sim_both.scenes[k]
        cand = sim_both.window_candidates(k, start, 10, 2)
        assert len(cand) >= 5
        _, res = sim_both.reset([InstanceSpec(k, start, cand, 10)])
        expert = []
        for v in cand:
            d = demos_both[k, int(scene.vehicle_ids[v])]
            expert.append(d.observations[np.flatnonzero(d.frames == start)[0]])
        np.testing.assert_array_equal(res.observation.astype(np.float32), np.stack(expert))

    def test_expert_actions_track_the_log(self, sim_both: Simulator, demos_both, real: Scene):
        """Driving the controlled vehicles with the demonstrations' actions reproduces the logged positions.

        Measured over every 10th start frame of all 21 CommonRoad scenes (all vehicles present for the window), after
        1 s (10 steps): max 0.128 m, mean 0.0067 m over 3788 vehicle-windows whose expert actions are within the
        bounds; 16 windows had an action clipped to [-1, 1] and reach 0.27 m. On US101-8 (89 in-bounds windows): max
        0.019 m, mean 0.006 m. Asserted: max 0.15 m, mean 0.02 m.
        """
        sim = sim_both
        errors = []
        for start in (10, 20, 30, 40, 50):
            cand = sim.window_candidates(1, start, 10, 2)
            acts = []
            for v in cand:
                d = demos_both[1, int(real.vehicle_ids[v])]
                k = np.flatnonzero(d.frames == start)[0]
                acts.append(d.actions[k : k + 10])
            actions = np.stack(acts, axis=1)  # (10 steps, num_controlled, 2)
            in_bounds = (np.abs(actions) < 1).all(axis=(0, 2))
            state, _ = sim.reset([InstanceSpec(1, start, cand[in_bounds], 10)])
            for step_actions in actions[:, in_bounds]:
                state, _ = sim.step(state, *dynamics.denormalize_action(step_actions, sim.dynamics_config))
            logged = sim.logged(state)
            c = state.controlled
            errors.append(np.hypot(state.x[c] - logged["x"], state.y[c] - logged["y"]))
        err = np.concatenate(errors)
        assert len(err) >= 30
        assert err.max() < 0.15 and err.mean() < 0.02, (err.max(), err.mean())


class TestErrors:
    def test_window_out_of_range(self, synthetic: Scene):
        sim = Simulator([synthetic])
        for start, horizon in ((1, 10), (2, synthetic.num_frames - 2), (50, 20)):
            with pytest.raises(ValueError, match="need frames"):
                sim.reset([InstanceSpec(0, start, np.array([0]), horizon)])
        assert len(sim.window_candidates(0, 50, 20, 2)) == 0

    def test_controlled_vehicle_absent(self, synthetic: Scene):
        present = synthetic.present.copy()
        present[3, 30:] = False
        nan = np.where(present, 0.0, np.nan)
        scene = Scene(
            "leaves", synthetic.dt, synthetic.roadway, synthetic.vehicle_ids, synthetic.length, synthetic.width,
            synthetic.x + nan, synthetic.y + nan, synthetic.heading + nan, synthetic.speed + nan, present,
        ).validate()  # fmt: skip
        sim = Simulator([scene])
        with pytest.raises(ValueError, match="must be present"):
            sim.reset([InstanceSpec(0, 10, np.array([1, 3]), 25)])
        assert 3 not in sim.window_candidates(0, 10, 25, 2)
        sim.reset([InstanceSpec(0, 10, np.array([1, 3]), 19)])  # 3 is there until frame 29

    def test_controlled_vehicle_out_of_range_or_repeated(self, synthetic: Scene):
        sim = Simulator([synthetic])
        with pytest.raises(ValueError, match="vehicle index 12"):
            sim.reset([InstanceSpec(0, 2, np.array([0, 12]), 10)])
        with pytest.raises(ValueError, match="more than once"):
            sim.reset([InstanceSpec(0, 2, np.array([4, 4]), 10)])

    def test_step_past_the_horizon(self, synthetic: Scene):
        sim = Simulator([synthetic])
        state, _ = sim.reset([InstanceSpec(0, 2, np.array([0]), 2)])
        for _ in range(2):
            state, _ = sim.step(state, np.zeros(1), np.zeros(1))
        assert state.done.all()
        with pytest.raises(ValueError, match="horizon"):
            sim.step(state, np.zeros(1), np.zeros(1))

    def test_scenes_must_share_dt(self, synthetic: Scene):
        other = make_straight_road_scene(3, 20, dt=0.2)
        with pytest.raises(ValueError, match="share one dt"):
            Simulator([synthetic, other])
        with pytest.raises(ValueError, match="at least one scene"):
            Simulator([])


def test_window_counts_match_presence_spans_and_the_candidates() -> None:
    """The one window count (env, evaluator and CLI): vehicles whose logged span covers each start's whole window."""
    rng = np.random.default_rng(4)
    scene = make_straight_road_scene(num_vehicles=15, num_frames=60, rng=rng)
    present = scene.present.copy()
    for v in range(15):  # staggered entries and exits
        a, b = sorted(rng.integers(0, 60, size=2))
        present[v, :a] = False
        present[v, b + 1 :] = False
    scene = dataclasses.replace(scene, present=present)
    sim = Simulator([scene, make_straight_road_scene(num_vehicles=4, num_frames=30, rng=rng)])
    horizon, prime = 12, 3
    counts = sim.window_counts(horizon, prime)
    assert len(counts) == 2 and sim.window_counts(horizon, prime) is counts  # computed once
    for k, s in enumerate(sim.scenes):
        assert counts[k].shape == (s.num_frames,) and not counts[k].flags.writeable
        for start in range(s.num_frames):
            lo, hi = start - prime, start + horizon
            fits = lo >= 0 and hi < s.num_frames
            expected = int(s.present[:, lo : hi + 1].all(axis=1).sum()) if fits else 0
            # without gaps in presence, the span count is the candidate count
            assert counts[k][start] == expected == len(sim.window_candidates(k, start, horizon, prime))
    assert sim.max_window_count(horizon, prime) == max(int(c.max()) for c in counts) > 0
    assert sim.max_window_count(59, 3) == 0  # no window of 63 frames fits
