"""Traffic-v0 and TrafficVecEnv: entry and exit as in the log, the traffic drivers, the ego's outcome, SB3 on it."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_psgail.common.recurrent.policies import GruActorCriticPolicy
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.evaluation.drivers import _predict_recurrent
from sb3_psgail.sim.features import NUM_FEATURES
from sb3_psgail.testing.scenes import make_straight_road_scene, make_straight_roadway
from sb3_psgail.traffic import KinematicsConfig, LearnedTraffic, TrafficDriver, TrafficEnv, TrafficVecEnv
from sb3_psgail.traffic.drivers import _GruMode
from sb3_psgail.traffic.render import EGO

ENTERS, LEAVES = 20, 50  # frames of the entering vehicle's first and the leaving vehicle's first absent frame


def _masked(scene: Scene, present: np.ndarray) -> Scene:
    nan = ~present
    fields = {k: np.where(nan, np.nan, getattr(scene, k)) for k in ("x", "y", "heading", "speed")}
    return dataclasses.replace(scene, present=present, **fields).validate()


@pytest.fixture(scope="module")
def road() -> Scene:
    """Nine vehicles on three lanes over 80 frames; index 7 enters at frame 20, index 8 leaves after frame 49."""
    scene = make_straight_road_scene(num_vehicles=9, num_frames=80, rng=np.random.default_rng(0), num_lanes=3)
    present = scene.present.copy()
    present[7, :ENTERS] = False
    present[8, LEAVES:] = False
    return _masked(scene, present)


def _pair_scene(gap: float, num_frames: int = 60) -> Scene:
    """Two vehicles in one lane at 20 m/s in the log: the ego (id 1) and id 2, ``gap`` m behind it (ahead if < 0)."""
    t = np.arange(num_frames) * 0.1
    x = np.stack([50.0 + 20 * t, 50.0 - gap + 20 * t])
    n = 2
    return Scene(
        scene_id="pair", dt=0.1, roadway=make_straight_roadway(3, road_length=2000.0),
        vehicle_ids=np.array([1, 2]), length=np.full(n, 4.5), width=np.full(n, 1.9), x=x, y=np.zeros((n, num_frames)),
        heading=np.zeros((n, num_frames)), speed=np.full((n, num_frames), 20.0),
        present=np.ones((n, num_frames), dtype=bool), source="pair",
    ).validate()  # fmt: skip


def _policy() -> GruActorCriticPolicy:
    th.manual_seed(0)
    space = gym.spaces.Box(-np.inf, np.inf, (NUM_FEATURES,), np.float32)
    return GruActorCriticPolicy(space, gym.spaces.Box(-1, 1, (2,), np.float32), lambda _: 1e-3, squash_actions=True)


def _frame(env: TrafficVecEnv, k: int = 0) -> int:
    st = env.current_state()
    return int(st.specs[k].start + st.t[k])


def test_vehicles_enter_and_leave_as_logged(road):
    env = TrafficVecEnv([road], traffic="idm", ego=1, horizon=60, terminate_on_collision=False, terminate_on_offroad=False)
    env.reset()
    seen_enter = seen_leave = False
    for _ in range(59):
        st = env.current_state()
        f = _frame(env)
        rows = {int(v): i for i, v in enumerate(st.vid)}
        if 7 in rows:
            assert st.present[rows[7]] == (f >= ENTERS)
            if f == ENTERS:  # it enters at its logged state
                assert st.x[rows[7]] == road.x[7, f]
                seen_enter = True
            if f > ENTERS:  # then the traffic driver drives it
                assert st.is_controlled[rows[7]]
                assert rows[7] in set(env.traffic_vehicles.tolist())
        if 8 in rows:
            assert st.present[rows[8]] == (f < LEAVES)
            seen_leave |= f == LEAVES
        env.step(np.zeros((1, 2), np.float32))
    assert seen_enter and seen_leave


def test_replay_traffic_and_logged_ego_reproduce_the_log(road):
    env = TrafficVecEnv([road], traffic="replay", ego=1, horizon=40, ego_follows_log=True)
    env.reset()
    for _ in range(39):
        env.step(np.zeros((1, 2), np.float32))
        st, f = env.current_state(), _frame(env)
        on = st.present
        np.testing.assert_array_equal(st.x[on], road.x[st.vid[on], f])
        np.testing.assert_array_equal(on, road.present[st.vid, f])


class _Spy(TrafficDriver):
    """Records which vehicles are new at each call."""

    name = "spy"

    def reset(self, num_vehicles, rng):
        super().reset(num_vehicles, rng)
        self.calls = []

    def act(self, observations, vehicles, entered, state, simulator):
        self.calls.append((int(state.specs[0].start + state.t[0]), set(state.vid[vehicles[entered]].tolist())))
        return np.zeros((len(vehicles), 2))


def test_a_vehicle_is_new_exactly_at_its_first_step(road):
    spy = _Spy()
    env = TrafficVecEnv([road], traffic=spy, ego=1, horizon=30, terminate_on_collision=False, terminate_on_offroad=False)
    env.reset()
    for _ in range(29):
        env.step(np.zeros((1, 2), np.float32))
    _, first_new = spy.calls[0]
    assert 7 not in first_new and len(first_new) == 7  # every present traffic vehicle, the ego excepted
    later = {f: new for f, new in spy.calls[1:] if new}
    assert later == {ENTERS: {7}}


def test_learned_traffic_one_forward_pass_per_step_and_gru_reset_at_entry(road):
    policy = _policy()
    calls = []
    env = TrafficVecEnv(
        [road, road], traffic=policy, n_envs=2, ego=1, scene=0, horizon=30,
        terminate_on_collision=False, terminate_on_offroad=False,
    )  # fmt: skip
    env.reset()
    driver = env.traffic
    assert isinstance(driver, LearnedTraffic) and driver._fast is not None
    fast = driver._fast

    def counted(obs, hidden, start):
        calls.append(len(obs))
        return fast(obs, hidden, start)

    driver._fast = counted
    for _ in range(29):
        st = env.current_state()
        traffic = env.traffic_vehicles
        entering = traffic[(st.vid[traffic] == 7)]
        obs = env._features[env.num_envs :][np.isin(traffic, entering)].astype(np.float32)
        new_entry = len(entering) and not env._acted[entering].any()
        n_calls = len(calls)
        env.step(np.zeros((2, 2), np.float32))
        assert len(calls) == n_calls + 1  # the traffic of both instances in one call
        assert calls[-1] == len(traffic)
        if new_entry:  # its GRU state starts at zeros: one step from zeros gives what it holds now
            with th.no_grad():
                feats = policy.pi_features_extractor(th.as_tensor(obs))
                _, h = policy.lstm_actor(feats.unsqueeze(0), th.zeros(1, len(obs), 64))
            th.testing.assert_close(th.as_tensor(driver._hidden[:, entering]), h)


def _modules_mode(policy, obs, hidden, episode_start):
    """The deterministic action by the policy's modules, as the traffic driver computed it before its direct path."""
    with th.inference_mode():
        features = policy.pi_features_extractor(th.as_tensor(obs))
        keep = th.as_tensor(~episode_start, dtype=th.float32).view(1, -1, 1)
        out, h_new = policy.lstm_actor(features.unsqueeze(0), keep * hidden)
        mean = th.tanh(policy.action_net(policy.mlp_extractor.forward_actor(out[0])))
    return np.clip(mean.numpy(), policy.action_space.low, policy.action_space.high), h_new


def test_fast_mode_matches_predict_and_the_modules_exactly():
    policy = _policy()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(7, NUM_FEATURES)).astype(np.float32)
    h = th.randn(1, 7, 64)
    start = np.array([1, 0, 0, 1, 0, 0, 1], dtype=bool)
    assert _GruMode.supports(policy)
    fast, h_fast = _GruMode(policy)(obs, h.numpy().copy(), start)
    slow, (h_slow, _) = _predict_recurrent(policy, obs, (h, h), start, True)
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    th.testing.assert_close(th.as_tensor(h_fast), h_slow)
    ref, h_ref = _modules_mode(policy, obs, h, start)  # bit for bit: the same kernels on the same inputs
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(h_fast, h_ref.numpy())


def test_learned_traffic_steps_as_the_module_path_over_100_steps(road):
    # the whole env, driven by the direct path and by the policy's modules, gives the same observations and states
    def roll(direct):
        env = TrafficVecEnv([road, road], traffic=_policy(), n_envs=2, horizon=30, seed=0)
        if not direct:
            policy = env.traffic._policy

            def modules(obs, hidden, start):
                a, h = _modules_mode(policy, obs, th.as_tensor(hidden), start)
                return a, h.numpy()

            env.traffic._fast = modules
        out = [env.reset()]
        rng = np.random.default_rng(1)
        for _ in range(100):
            obs, rew, _, _ = env.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
            out += [obs, rew, env.current_state().x]
        return out

    for a, b in zip(roll(True), roll(False), strict=True):
        np.testing.assert_array_equal(a, b)


def test_reset_of_one_instance_keeps_the_others_gru_states(road):
    env = TrafficVecEnv([road], traffic=_policy(), n_envs=2, horizon=30, seed=0)
    env.reset()
    for _ in range(5):
        env.step(np.zeros((2, 2), np.float32))
    st = env.current_state()
    rows = np.flatnonzero(st.inst == 1)
    before = env.traffic._hidden[:, rows].copy()
    keys = list(zip(st.vid[rows].tolist(), st.x[rows].tolist(), strict=True))
    env._reset_instances(np.array([0]))
    st2 = env.current_state()
    rows2 = np.flatnonzero(st2.inst == 1)
    assert list(zip(st2.vid[rows2].tolist(), st2.x[rows2].tolist(), strict=True)) == keys
    np.testing.assert_array_equal(env.traffic._hidden[:, rows2], before)
    assert not env._acted[st2.inst == 0].any()


@pytest.mark.parametrize(
    "gap, ego_action, traffic, kind",
    [
        (8.0, -1.0, "replay", "rear_ended"),
        (8.0, -1.0, "constant_velocity", "rear_ended"),
        (-8.0, 1.0, "replay", "front"),
        (-8.0, 1.0, "constant_velocity", "front"),
    ],
)
def test_collision_kind(gap, ego_action, traffic, kind):
    # gap > 0: the follower (replayed, or at constant velocity) runs into a braking ego; gap < 0: the ego accelerates
    # into its leader
    env = TrafficVecEnv([_pair_scene(gap)], traffic=traffic, ego=1, horizon=40)
    env.reset()
    for _ in range(39):
        _, reward, done, infos = env.step(np.array([[ego_action, 0.0]], np.float32))
        if infos[0]["collision_kind"] is not None:
            assert infos[0]["collision_kind"] == kind
            assert done[0] and not infos[0]["TimeLimit.truncated"]  # ends on the collision
            assert reward[0] < -5
            return
    pytest.fail("no collision")


def _side_scene(drift: float, num_frames: int = 60) -> Scene:
    """The ego (id 1) in lane 0 and id 2 beside it in lane 1 (3.7 m to its left), both at 20 m/s along x; id 2's log
    drifts towards lane 0 at ``drift`` m/s (0: it keeps its lane)."""
    t = np.arange(num_frames) * 0.1
    n = 2
    y = np.stack([np.zeros(num_frames), 3.7 - drift * t])
    heading = np.stack([np.zeros(num_frames), np.full(num_frames, np.arctan2(-drift, 20.0))])
    return Scene(
        scene_id="side", dt=0.1, roadway=make_straight_roadway(3, road_length=2000.0),
        vehicle_ids=np.array([1, 2]), length=np.full(n, 4.5), width=np.full(n, 1.9),
        x=np.stack([50.0 + 20 * t, 50.0 + 20 * t]), y=y, heading=heading, speed=np.full((n, num_frames), 20.0),
        present=np.ones((n, num_frames), dtype=bool), source="side",
    ).validate()  # fmt: skip


@pytest.mark.parametrize(
    "drift, ego_turn, kind",
    [
        (2.0, 0.0, "sideswiped"),  # the replayed neighbour merges into an ego that keeps its lane: not the ego's fault
        (0.0, 0.3, "side"),  # the ego steers into a neighbour that keeps its lane: the ego's fault
    ],
)
def test_side_contact_fault_follows_who_closed_the_gap(drift, ego_turn, kind):
    # the old rule counted every side contact as the ego's fault, the first case included
    env = TrafficVecEnv([_side_scene(drift)], traffic="replay", ego=1, horizon=40, terminate_on_collision=False)
    env.reset()
    kinds = []
    for _ in range(39):
        kinds += [k for k in [env.step(np.array([[0.0, ego_turn]], np.float32))[3][0]["collision_kind"]] if k]
    assert kinds[:1] == [kind]


def test_hard_brakes_caused_by_the_ego():
    # an IDM follower 3.5 m behind the ego brakes hard at once; a replayed follower never does
    for traffic, caused in (("idm", True), ("replay", False)):
        env = TrafficVecEnv([_pair_scene(8.0)], traffic=traffic, ego=1, horizon=20, terminate_on_collision=False)
        env.reset()
        total = 0
        for _ in range(5):
            total += env.step(np.zeros((1, 2), np.float32))[3][0]["traffic_hard_brakes_caused"]
        assert (total > 0) == caused


def test_kinematics_table_known_answer():
    n = 3
    x = np.array([[50.0], [90.0], [300.0]]) + 2.0 * np.arange(40)[None, :]
    y = np.repeat(np.array([[0.0], [3.7], [0.0]]), 40, axis=1)
    scene = Scene(
        scene_id="k", dt=0.1, roadway=make_straight_roadway(3, road_length=2000.0), vehicle_ids=np.array([1, 2, 3]),
        length=np.full(n, 4.5), width=np.full(n, 1.9), x=x, y=y, heading=np.zeros((n, 40)),
        speed=np.full((n, 40), 20.0), present=np.ones((n, 40), dtype=bool), source="k",
    ).validate()  # fmt: skip
    env = TrafficVecEnv([scene], traffic="replay", ego=1, horizon=20, observation="kinematics",
                        kinematics=KinematicsConfig(n_vehicles=3))  # fmt: skip
    obs = env.reset()
    assert obs.shape == (1, 3, 7)
    np.testing.assert_allclose(obs[0, 0], [1, 0, 0, 0.5, 0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(obs[0, 1], [1, 0.4, 0.37, 0, 0, 1, 0], atol=1e-6)
    np.testing.assert_array_equal(obs[0, 2], 0)  # 250 m away: beyond max_distance


@pytest.mark.parametrize("observation", ["features", "kinematics"])
def test_check_env(road, observation):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = TrafficEnv([road], traffic="idm", horizon=20, observation=observation, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded Box and the 2-D kinematics table are flagged, not errors
        gym_check_env(env)
        sb3_check_env(env)


def test_render_shows_the_ego_in_its_colour(road):
    env = gym.make("sb3_psgail/Traffic-v0", data=[road], traffic="idm", horizon=20, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (300, 800, 3)
    assert (img.reshape(-1, 3) == np.array(EGO, dtype=np.uint8)).all(axis=1).sum() > 50


def test_ppo_trains_without_a_wrapper(road):
    from stable_baselines3 import PPO

    env = TrafficVecEnv([road], traffic=_policy(), n_envs=2, horizon=20, observation="kinematics", seed=0)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps == 256


def test_terminal_observation_only_when_done(road):
    env = TrafficVecEnv([road], traffic="constant_velocity", n_envs=3, horizon=10, seed=1)
    env.reset()
    for _ in range(25):
        _, _, dones, infos = env.step(np.zeros((3, 2), np.float32))
        for d, info in zip(dones, infos, strict=True):
            assert ("terminal_observation" in info) == bool(d)


def test_bad_arguments(road):
    with pytest.raises(ValueError, match="neither a traffic driver name"):
        TrafficVecEnv([road], traffic="nonsense")
    with pytest.raises(ValueError, match="vehicle id 999 is in none"):
        TrafficVecEnv([road], traffic="idm", ego=999)
    with pytest.raises(ValueError, match="observation must be"):
        TrafficVecEnv([road], traffic="idm", observation="pixels")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window"):
        TrafficVecEnv([road], traffic="idm", horizon=500)


@pytest.mark.slow  # generates a synthetic recording
def test_synthetic_inflow_lasts_the_whole_episode():
    from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes

    scenes = synthetic_scenes(SyntheticConfig.small())
    # a vehicle crosses the small config's 300 m road in about 12 s: 8 s episodes
    env = TrafficVecEnv(scenes, traffic="idm", horizon=80, seed=0, terminate_on_collision=False, terminate_on_offroad=False)
    env.reset()
    entries = []
    for _ in range(79):
        before = env.current_state().present.copy()
        env.step(np.zeros((1, 2), np.float32))
        entries.append(int((env.current_state().present & ~before).sum()))
    assert sum(entries[-20:]) > 0  # vehicles still enter in the last quarter


def test_load_policy_reads_a_model_saved_with_the_old_discriminator_name():
    # the committed long-horizon models hold critic.pth and a discriminator class pickled by its old module path
    from pathlib import Path

    from sb3_psgail.traffic import load_policy

    path = Path(__file__).resolve().parents[2] / "benchmarks/results/long_horizon_v1/models/psgail_seed0.zip"
    if not path.is_file():
        pytest.skip("the committed long-horizon model is not in this checkout")
    policy = load_policy(path)
    assert tuple(policy.observation_space.shape) == (NUM_FEATURES,)
    assert LearnedTraffic(policy)._fast is not None


def test_a_pretrained_driver_drives_the_traffic_by_name(road):
    from sb3_psgail.pretrained import load_pretrained_path
    from sb3_psgail.traffic import load_policy, make_traffic

    traffic = make_traffic("us101-i80-psgail")
    assert isinstance(traffic, LearnedTraffic) and traffic.name == "us101-i80-psgail"
    assert traffic._fast is not None  # the batched direct path, as for a zip
    same = LearnedTraffic(load_policy(load_pretrained_path("us101-i80-psgail")))

    def roll(driver: TrafficDriver) -> np.ndarray:
        env = TrafficVecEnv([road], traffic=driver, n_envs=1, horizon=20, seed=0, ego_follows_log=True)
        env.reset()
        for _ in range(10):
            env.step(np.zeros((1, 2), np.float32))
        st = env.current_state()
        return np.stack([st.x, st.y, st.speed])

    learned, replayed = roll(traffic), roll(make_traffic("replay"))
    np.testing.assert_array_equal(learned, roll(same))  # the name loads the pretrained zip's policy
    assert not np.allclose(learned, replayed, equal_nan=True)  # and it drives, not replays
