"""DrivingVecEnv: the SB3 VecEnv contract, expert replay on real scenes, agents per scene, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.sim.features import NUM_FEATURES
from sb3_psgail.sim.simulator import Simulator

#: Steps per episode on the real scenes (they hold 48-166 frames, so the paper's 200 cannot fit); conftest picks
#: recordings with enough vehicles over a window of this length.
HORIZON = 40

#: Keys of every slot's info dict (terminal slots add ``terminal_observation`` and ``TimeLimit.truncated``).
INFO_KEYS = {
    "vehicle_id",
    "scene_id",
    "scene_index",
    "n_controlled",
    "step",
    "is_colliding",
    "is_offroad",
    "hard_brake",
    "position",
    "logged_position",
    "lane_offset",
    "logged_lane_offset",
    "speed",
    "logged_speed",
    "accel",
}


def make_env(scenes: tuple[Scene, ...], sim: Simulator, n_slots: int = 12, **kwargs) -> DrivingVecEnv:
    kwargs.setdefault("horizon", HORIZON)
    kwargs.setdefault("seed", 0)
    return DrivingVecEnv(scenes, n_slots=n_slots, simulator=sim, **kwargs)


def random_actions(rng: np.random.Generator, n: int, steps: int) -> np.ndarray:
    """(steps, n, 2) float32 actions, gentle enough to stay on the road."""
    return rng.uniform(-0.3, 0.3, (steps, n, 2)).astype(np.float32)


def run(env: DrivingVecEnv, actions: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]]:
    out = [(np.asarray(env.reset()), np.zeros(0), np.zeros(0), [])]
    for a in actions:
        obs, rew, done, infos = env.step(a)
        out.append((np.asarray(obs), rew, done, infos))
    return out


# ----------------------------------------------------------------------------------------------------------------------
# the SB3 VecEnv contract
def test_outputs_have_num_envs_rows_and_sb3_dtypes(real_scenes, real_sim) -> None:
    env = make_env(real_scenes, real_sim, n_slots=12, agents_per_scene=4)
    obs = env.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (12, NUM_FEATURES) == (12, 66) and obs.dtype == np.float32
    assert env.reset_infos == [{}] * 12
    assert env.observation_space.contains(obs[0]) and env.action_space.shape == (2,)
    obs, rew, done, infos = env.step(np.zeros((12, 2), dtype=np.float32))
    assert obs.shape == (12, 66) and obs.dtype == np.float32
    assert rew.shape == (12,) and rew.dtype == np.float32
    assert done.shape == (12,) and done.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == 12
    assert np.isfinite(obs).all()
    assert len(env.get_attr("horizon")) == 12 and len(env.env_method("controlled_per_instance")) == 12
    assert env.env_is_wrapped(object) == [False] * 12  # type: ignore[arg-type]


def test_truncation_at_horizon_terminal_observation_and_auto_reset(real_scenes, real_sim) -> None:
    """No slot is done before the horizon; at it every slot is done, truncated, with its last observation."""
    env = make_env(real_scenes, real_sim, n_slots=12, agents_per_scene=4)
    steps = run(env, random_actions(np.random.default_rng(0), 12, HORIZON + 3))
    for t, (_, _, done, infos) in enumerate(steps[1:], start=1):
        assert [i["step"] for i in infos] == [t if t <= HORIZON else t - HORIZON] * 12
        if t == HORIZON:
            assert done.all()
            for info in infos:
                assert info["TimeLimit.truncated"] is True
                term = info["terminal_observation"]
                assert term.shape == (66,) and term.dtype == np.float32 and np.isfinite(term).all()
        else:
            assert not done.any()
            assert not any("terminal_observation" in i or "TimeLimit.truncated" in i for i in infos)
    # the observation returned at the horizon is the first one of the new episodes, not the terminal one
    obs_h = steps[HORIZON][0]
    term_h = np.stack([i["terminal_observation"] for i in steps[HORIZON][3]])
    assert not np.array_equal(obs_h, term_h)


def test_auto_reset_observation_is_the_new_episodes_first(real_scenes, real_sim) -> None:
    """After the horizon the env has re-packed: time is 0 and the observation is that of the fresh state."""
    env = make_env(real_scenes, real_sim, n_slots=12, agents_per_scene=4)
    env.reset()
    first_specs = _specs(env)
    for _ in range(HORIZON):
        obs, _, done, _ = env.step(np.zeros((12, 2), dtype=np.float32))
    assert done.all()
    state = env.current_state()
    assert (state.t == 0).all() and _specs(env) != first_specs
    np.testing.assert_array_equal(obs, env.sim.observe(state).observation.astype(np.float32))


def test_infos_carry_documented_keys(real_scenes, real_sim) -> None:
    env = make_env(real_scenes, real_sim, n_slots=12, agents_per_scene=5)
    env.reset()
    state = env.current_state()
    _, _, _, infos = env.step(np.zeros((12, 2), dtype=np.float32))
    assert all(set(i) == INFO_KEYS for i in infos)
    assert [i["n_controlled"] for i in infos] == [5] * 10 + [2] * 2  # 12 slots as instances of 5, 5 and 2
    assert [i["scene_index"] for i in infos] == [0] * 5 + [1] * 5 + [2] * 2
    c = state.controlled
    for slot, info in enumerate(infos):
        scene = real_scenes[state.specs[state.inst[c[slot]]].scene]
        assert info["scene_id"] == scene.scene_id
        assert info["vehicle_id"] == scene.vehicle_ids[state.vid[c[slot]]]
        assert len(info["position"]) == 2 and len(info["logged_position"]) == 2
        assert info["step"] == 1 and isinstance(info["is_colliding"], bool)
        assert info["accel"] == pytest.approx(0.0)  # action 0 is the middle of the symmetric accel bounds


def test_render_returns_rgb_frame() -> None:
    """On a small synthetic scene: a frame of a real one takes tens of seconds (see the report on render_state)."""
    scene = make_straight_road_scene(num_vehicles=6, num_frames=60, rng=np.random.default_rng(0), num_lanes=1)
    env = DrivingVecEnv([scene], n_slots=2, agents_per_scene=1, horizon=20, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.render()
    env.reset()
    frame = env.render(instance=1)
    assert frame is not None and frame.shape == (300, 800, 3) and frame.dtype == np.uint8
    colours = {tuple(c) for c in frame.reshape(-1, 3)[::97].tolist()}
    assert len(colours) >= 3  # background, road and something else are drawn
    with pytest.raises(ValueError, match="rgb_array"):
        env.render("human")
    with pytest.raises(ValueError, match=r"instance must be in 0\.\.1"):
        env.render(instance=2)


# ----------------------------------------------------------------------------------------------------------------------
# expert replay on real scenes
@pytest.mark.parametrize("agents_per_scene", [1, 10, "all"])
def test_logged_actions_track_logged_trajectories(real_scenes, real_sim, expert, agents_per_scene) -> None:
    """Driving every controlled vehicle with its logged action keeps it on its logged trajectory.

    Measured over the 40-step horizon (4 s) with seed 0 on the four real scenes, 40 slots: position error max
    0.077 / 0.056 / 0.052 m and mean 0.010 / 0.012 / 0.012 m for 1 / 10 / all agents per scene (the rest is the Euler
    sub-stepping against the smoothed log and the few logged turn rates beyond ±0.15 rad/s, which the env clips).
    Asserted: max < 0.1 m, mean < 0.015 m, speed within 0.05 m/s.
    """
    env = make_env(real_scenes, real_sim, n_slots=40, agents_per_scene=agents_per_scene)
    env.reset()
    pos_err, speed_err = [], []
    for _ in range(HORIZON):
        _, _, done, infos = env.step(expert(env.current_state(), env.scenes, env.sim.dynamics_config))
        pos = np.array([i["position"] for i in infos]) - np.array([i["logged_position"] for i in infos])
        pos_err.append(np.hypot(pos[:, 0], pos[:, 1]))
        speed_err.append(np.abs([i["speed"] - i["logged_speed"] for i in infos]))
    assert done.all()
    pos_err_a = np.array(pos_err)  # (horizon, slots)
    assert pos_err_a.max() < 0.1, pos_err_a.max()
    assert pos_err_a.mean() < 0.015, pos_err_a.mean()
    assert np.max(speed_err) < 0.05


# ----------------------------------------------------------------------------------------------------------------------
# agents per scene
def test_set_agents_per_scene_keeps_slots_and_changes_instances(real_scenes, real_sim) -> None:
    env = make_env(real_scenes, real_sim, n_slots=20, agents_per_scene=1)
    obs = env.reset()
    assert env.controlled_per_instance() == [1] * 20 and obs.shape == (20, 66)
    env.set_agents_per_scene(10)
    # takes effect at the next re-pack: here the end of the common horizon
    _, _, _, infos = env.step(np.zeros((20, 2), dtype=np.float32))
    assert env.controlled_per_instance() == [1] * 20 and {i["n_controlled"] for i in infos} == {1}
    for _ in range(HORIZON - 1):
        obs, _, done, _ = env.step(np.zeros((20, 2), dtype=np.float32))
    assert done.all() and obs.shape == (20, 66)
    assert env.controlled_per_instance() == [10, 10]
    _, _, _, infos = env.step(np.zeros((20, 2), dtype=np.float32))
    assert [i["n_controlled"] for i in infos] == [10] * 20 and [i["scene_index"] for i in infos] == [0] * 10 + [1] * 10
    # "all": each instance controls every vehicle present over its window, the last one what is left of the slots
    env.set_agents_per_scene("all")
    obs = env.reset()
    state = env.current_state()
    counts = env.controlled_per_instance()
    assert obs.shape == (20, 66) and sum(counts) == 20 and env.num_envs == 20
    spec = state.specs[0]
    candidates = real_sim.window_candidates(spec.scene, spec.start, HORIZON, env.prime_steps)
    assert counts[0] == min(len(candidates), 20)
    assert len(counts) == 1 or counts[0] == len(candidates)


def test_one_instance_of_100_agents_on_a_large_scene(big_scene) -> None:
    env = DrivingVecEnv([big_scene], n_slots=100, agents_per_scene=100, horizon=50, seed=0)
    obs = env.reset()
    assert env.controlled_per_instance() == [100] and obs.shape == (100, 66)
    obs, _, _, infos = env.step(np.zeros((100, 2), dtype=np.float32))
    assert [i["n_controlled"] for i in infos] == [100] * 100
    assert len({i["vehicle_id"] for i in infos}) == 100
    env.set_agents_per_scene(1)
    env.reset()
    assert env.controlled_per_instance() == [1] * 100
    env.set_agents_per_scene("all")
    env.reset()
    assert env.controlled_per_instance() == [100]  # 160 candidates, cut to the 100 slots


# ----------------------------------------------------------------------------------------------------------------------
# determinism
def _specs(env: DrivingVecEnv) -> list[tuple[int, int, list[int]]]:
    return [(s.scene, s.start, s.controlled.tolist()) for s in env.current_state().specs]


def test_same_seed_same_scenes_vehicles_and_trajectories(real_scenes, real_sim) -> None:
    actions = random_actions(np.random.default_rng(1), 15, HORIZON + 5)  # crosses one re-pack
    a = make_env(real_scenes, real_sim, n_slots=15, agents_per_scene=5, seed=3)
    b = make_env(real_scenes, real_sim, n_slots=15, agents_per_scene=5, seed=3)
    a.reset(), b.reset()
    assert _specs(a) == _specs(b)
    for step in range(HORIZON + 5):
        oa, ra, da, ia = a.step(actions[step])
        ob, rb, db, ib = b.step(actions[step])
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        assert [i["position"] for i in ia] == [i["position"] for i in ib]
        assert _specs(a) == _specs(b)
    # a different seed samples other instances
    c = make_env(real_scenes, real_sim, n_slots=15, agents_per_scene=5, seed=4)
    c.reset()
    b.seed(3)
    b.reset()
    assert _specs(c) != _specs(b)


def test_seed_then_reset_reproduces(real_scenes, real_sim) -> None:
    actions = random_actions(np.random.default_rng(2), 10, 10)
    env = make_env(real_scenes, real_sim, n_slots=10, agents_per_scene=2, seed=None)
    assert env.seed(11) == [11] * 10
    first = run(env, actions)
    specs = _specs(env)
    env.seed(11)
    second = run(env, actions)
    assert _specs(env) == specs
    for (o1, r1, d1, _), (o2, r2, d2, _) in zip(first, second, strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
    # a second reset without reseeding continues the sampling instead of repeating it
    env.reset()
    env.reset()
    fresh = make_env(real_scenes, real_sim, n_slots=10, agents_per_scene=2, seed=11)
    fresh.reset()
    assert _specs(env) != _specs(fresh)


# ----------------------------------------------------------------------------------------------------------------------
# bad arguments
@pytest.mark.parametrize("n_slots", [0, -3, 2.5])
def test_bad_n_slots(real_scenes, real_sim, n_slots) -> None:
    with pytest.raises(ValueError, match="n_slots must be an integer >= 1"):
        make_env(real_scenes, real_sim, n_slots=n_slots)


def test_too_many_agents_names_the_scenes_and_counts(real_scenes, real_sim) -> None:
    with pytest.raises(ValueError, match=r"agents_per_scene=46 but no recording has more than 45 vehicles") as err:
        make_env(real_scenes, real_sim, agents_per_scene=46)
    message = str(err.value)
    assert all(f"{s.scene_id}: " in message for s in real_scenes)
    assert "USA_US101-23_1_T-1: 45" in message and "USA_US101-24_1_T-1: 37" in message
    env = make_env(real_scenes, real_sim, agents_per_scene=45)
    with pytest.raises(ValueError, match="agents_per_scene=100 but"):
        env.set_agents_per_scene(100)
    assert env.agents_per_scene == 45  # a rejected change leaves the setting alone


@pytest.mark.parametrize("k", [0, -1, True, 2.0, "most"])
def test_bad_agents_per_scene(real_scenes, real_sim, k) -> None:
    with pytest.raises(ValueError, match="agents_per_scene must be an integer >= 1 or 'all'"):
        make_env(real_scenes, real_sim, agents_per_scene=k)


def test_unknown_option_and_bad_prime_steps(real_scenes, real_sim) -> None:
    with pytest.raises(TypeError, match="agents_per_sceen"):
        make_env(real_scenes, real_sim, agents_per_sceen=3)
    for prime in (0, 1):
        with pytest.raises(ValueError, match="prime_steps must be an integer >= 2"):
            make_env(real_scenes, real_sim, prime_steps=prime)
    with pytest.raises(ValueError, match=r"whole window of 5 \+ 500 \+ 1 frames.*USA_US101-23_1_T-1.*141 frames"):
        make_env(real_scenes, real_sim, horizon=500)


def test_bad_actions(real_scenes, real_sim) -> None:
    env = make_env(real_scenes, real_sim, n_slots=4, agents_per_scene=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((4, 2)))
    env.reset()
    for shape in [(4,), (3, 2), (4, 3), (8,), (1, 4, 2)]:
        with pytest.raises(ValueError, match=r"actions must have shape \(4, 2\)"):
            env.step(np.zeros(shape))
    for bad in (np.nan, np.inf):
        actions = np.zeros((4, 2))
        actions[2, 1] = bad
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(actions)
    # a rejected batch did not advance time
    _, _, _, infos = env.step(np.zeros((4, 2)))
    assert {i["step"] for i in infos} == {1}


# ----------------------------------------------------------------------------------------------------------------------
# early termination
def test_terminate_on_collision_ends_only_the_colliding_instance(real_scenes, real_sim) -> None:
    """Full throttle and full left turn crashes instances one at a time; each ends alone and is replaced in place.

    A twin env without termination, driven with the same actions, shows that the instances which did not end were
    untouched by the others' resets (bit-identical observations for as long as they run).
    """
    n = 30
    env = make_env(real_scenes, real_sim, n_slots=n, agents_per_scene=5, terminate_on_collision=True)
    twin = make_env(real_scenes, real_sim, n_slots=n, agents_per_scene=5)
    env.reset(), twin.reset()
    slot_instance = env.current_state().inst[env.current_state().controlled]
    replaced = np.zeros(6, dtype=bool)  # instances of `env` that were reset at least once
    actions = np.ones((n, 2), dtype=np.float32)
    n_partial = n_compared = 0
    for _ in range(HORIZON - 1):
        obs, rew, done, infos = env.step(actions)
        tobs, _, tdone, _ = twin.step(actions)
        assert not tdone.any()
        colliding = np.array([i["is_colliding"] for i in infos])
        ended = np.bincount(slot_instance, colliding, minlength=6) > 0
        np.testing.assert_array_equal(done, ended[slot_instance])  # all slots of an instance end together
        if done.any() and not done.all():
            n_partial += 1
        for i in np.flatnonzero(done):
            assert infos[i]["TimeLimit.truncated"] is False and "terminal_observation" in infos[i]
        assert not any("terminal_observation" in infos[i] for i in np.flatnonzero(~done))
        replaced |= ended
        keep = ~replaced[slot_instance]
        np.testing.assert_array_equal(obs[keep], tobs[keep])
        n_compared += int(replaced.any() and keep.any())
        state = env.current_state()
        np.testing.assert_array_equal(state.inst[state.controlled], slot_instance)  # slots keep their instance
        assert env.controlled_per_instance() == [5] * 6
        assert (state.t[ended] == 0).all()
        assert np.all(rew[colliding] <= -1.0)
    assert n_partial >= 2 and n_compared >= 2


# ----------------------------------------------------------------------------------------------------------------------
# properties (hypothesis)
PACK_SCENE = make_straight_road_scene(num_vehicles=24, num_frames=60, rng=np.random.default_rng(1), num_lanes=3)
PACK_SIM = Simulator([PACK_SCENE])


@settings(max_examples=40, deadline=None)
@given(n_slots=st.integers(1, 40), agents=st.one_of(st.integers(1, 24), st.just("all")), seed=st.integers(0, 2**16))
def test_property_slot_packing_covers_every_slot_once(n_slots, agents, seed):
    """For any slot count, agents per scene and seed, every slot drives exactly one vehicle, and each instance's slots
    are one contiguous run of at most ``agents_per_scene`` distinct vehicles, full instances first; this holds after
    instances that end alone (random actions, offroad ends an instance) and after the full re-pack at the horizon."""
    env = DrivingVecEnv(
        [PACK_SCENE], n_slots=n_slots, agents_per_scene=agents, horizon=12, seed=seed, simulator=PACK_SIM,
        terminate_on_offroad=True, terminate_on_collision=True,
    )  # fmt: skip
    env.reset()
    k = 24 if agents == "all" else agents
    rng = np.random.default_rng(seed)
    for _ in range(14):  # past the horizon
        state = env.current_state()
        counts = env.controlled_per_instance()
        assert sum(counts) == n_slots == len(state.controlled) and all(1 <= c <= k for c in counts)
        slot_inst = state.inst[state.controlled]
        assert (np.diff(slot_inst) >= 0).all() and np.bincount(slot_inst).tolist() == counts  # contiguous runs
        assert len(np.unique(state.controlled)) == n_slots  # no vehicle is driven by two slots
        if agents != "all":
            assert counts[:-1] == [k] * (len(counts) - 1)
        env.step(rng.uniform(-1, 1, (n_slots, 2)).astype(np.float32))
