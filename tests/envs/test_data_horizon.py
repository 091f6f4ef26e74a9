"""DrivingVecEnv with episode lengths that follow the data (``min_horizon``), controllable masks and scene weights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.simulator import Simulator
from sb3_psgail.testing.scenes import make_straight_road_scene

PRIME = 5


def _scene(num_frames: int, scene_id: str, num_vehicles: int = 6, seed: int = 0) -> Scene:
    scene = make_straight_road_scene(num_vehicles=num_vehicles, num_frames=num_frames, rng=np.random.default_rng(seed))
    return dataclasses.replace(scene, scene_id=scene_id, source=scene_id)


def _staggered(num_frames: int = 120) -> Scene:
    """Six vehicles that leave the recording one after the other: vehicle ``v`` is present up to frame ``40 + 10 v``."""
    scene = _scene(num_frames, "staggered")
    present = scene.present.copy()
    for v in range(scene.num_vehicles):
        present[v, 40 + 10 * v + 1 :] = False
    nan = np.where(present, 0.0, np.nan)
    return dataclasses.replace(
        scene, present=present, x=scene.x + nan, y=scene.y + nan, heading=scene.heading + nan, speed=scene.speed + nan
    ).validate()


@pytest.fixture(scope="module")
def long_and_short() -> tuple[Scene, Scene]:
    return _scene(260, "long", seed=1), _scene(60, "short", seed=2)


def test_each_scene_gets_its_own_horizon(long_and_short) -> None:
    """200 steps where the recording lasts, as long as it lasts elsewhere; the fixed horizon cannot use the short one."""
    env = DrivingVecEnv(
        long_and_short, n_slots=8, horizon=200, min_horizon=20, prime_steps=PRIME, seed=0, scene_weights=[1, 1]
    )
    # the short scene's last frame is 59; a start needs PRIME logged frames before it, so it lasts 59 - 5 steps
    np.testing.assert_array_equal(env.horizons_for(1), [200, 59 - PRIME])
    env.reset()
    specs = env.current_state().specs
    assert {(s.scene, s.horizon) for s in specs} == {(0, 200), (1, 54)}
    fixed = DrivingVecEnv(long_and_short, n_slots=8, horizon=200, prime_steps=PRIME, seed=0)
    fixed.reset()
    assert {s.scene for s in fixed.current_state().specs} == {0}
    with pytest.raises(ValueError, match="no recording has a vehicle present"):
        DrivingVecEnv(long_and_short[1:], n_slots=2, horizon=200, prime_steps=PRIME)
    only_short = DrivingVecEnv(long_and_short[1:], n_slots=2, horizon=200, min_horizon=20, prime_steps=PRIME)
    np.testing.assert_array_equal(only_short.horizons_for(1), [54])


def test_min_horizon_excludes_recordings_shorter_than_it(long_and_short) -> None:
    env = DrivingVecEnv(long_and_short, n_slots=4, horizon=200, min_horizon=60, prime_steps=PRIME, seed=0)
    np.testing.assert_array_equal(env.horizons_for(1), [200, 0])
    env.reset()
    assert {s.scene for s in env.current_state().specs} == {0}


def test_horizon_shrinks_with_the_vehicles_asked_for() -> None:
    """k vehicles can be controlled as long as the k-th longest stay allows: 40 + 10 (6 - k) - PRIME steps."""
    env = DrivingVecEnv([_staggered()], n_slots=6, horizon=200, min_horizon=10, prime_steps=PRIME, seed=0)
    for k in range(1, 7):
        assert env.horizons_for(k)[0] == 40 + 10 * (6 - k) - PRIME
    env.set_agents_per_scene(3)
    env.reset()
    for spec in env.current_state().specs:
        assert spec.horizon == 65
        assert set(spec.controlled.tolist()) <= {3, 4, 5}  # only those stay 65 steps after a start at frame 5


def test_instances_truncate_at_their_own_horizon_with_the_true_terminal_observation(long_and_short) -> None:
    """The short instance ends alone at its horizon: truncated (so its value is bootstrapped), with the observation the
    simulator gives at that step, while the long one runs on; the slot then starts a new episode."""
    env = _one_long_one_short(long_and_short, n_slots=2)
    specs = env.current_state().specs
    k = next(j for j, s in enumerate(specs) if s.scene == 1)
    h = specs[k].horizon
    assert h == 54 and len(specs) == 2
    slot = k  # one vehicle per instance, so instance k owns slot k
    sim = Simulator(long_and_short)
    ref_state, _ = sim.reset([specs[k]])
    actions = np.zeros((2, 2), dtype=np.float32)
    accel, turn = dynamics.denormalize_action(actions[:1], sim.dynamics_config)
    for t in range(1, h + 1):
        _, _, done, infos = env.step(actions)
        ref_state, ref = sim.step(ref_state, accel, turn)
        if t < h:
            assert not done.any()
            continue
        assert done[slot] and not done[1 - slot]
        assert infos[slot]["TimeLimit.truncated"] is True
        np.testing.assert_allclose(infos[slot]["terminal_observation"], ref.observation[0], rtol=1e-6, atol=1e-6)
        assert "terminal_observation" not in infos[1 - slot]
    state = env.current_state()
    assert state.t[k] == 0 and state.t[1 - k] == h  # replaced alone, the other instance untouched


def _one_long_one_short(scenes: tuple[Scene, Scene], **kwargs) -> DrivingVecEnv:
    """A reset env whose first two instances are one of each scene (the first seed that draws that)."""
    for seed in range(50):
        env = DrivingVecEnv(scenes, horizon=200, min_horizon=20, prime_steps=PRIME, seed=seed, scene_weights=[1, 1], **kwargs)
        env.reset()
        if sorted(s.scene for s in env.current_state().specs[:2]) == [0, 1]:
            return env
    raise AssertionError("no seed in 0..49 draws both scenes")


class _Recorder(VecEnvWrapper):
    """Keeps the env's own rewards and dones of every step."""

    def __init__(self, venv: DrivingVecEnv) -> None:
        super().__init__(venv)
        self.rewards: list[np.ndarray] = []
        self.truncated: list[np.ndarray] = []

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):  # type: ignore[no-untyped-def]
        obs, rew, done, infos = self.venv.step_wait()
        self.rewards.append(rew.copy())
        self.truncated.append(np.array([bool(i.get("TimeLimit.truncated", False)) for i in infos]))
        return obs, rew, done, infos


@pytest.mark.slow
def test_recurrent_trpo_bootstraps_exactly_the_truncated_slots(long_and_short) -> None:
    """In a rollout, the reward stored for a slot whose instance hit its own horizon gets gamma * V(terminal), and
    no other reward changes."""
    from sb3_psgail.trpo_recurrent import RecurrentTRPO

    env = _one_long_one_short(long_and_short, n_slots=4, reward_weights=(0, 0, 0))
    rec = _Recorder(env)
    model = RecurrentTRPO("MlpGruPolicy", rec, n_steps=60, batch_size=240, seed=0, device="cpu")
    model.learn(60 * 4)
    truncated = np.array(rec.truncated)
    bootstrap = model.rollout_buffer.rewards - np.array(rec.rewards)
    assert truncated.any() and not truncated.all()
    np.testing.assert_allclose(bootstrap[~truncated], 0.0, atol=1e-7)
    assert np.abs(bootstrap[truncated]).min() > 1e-6


def test_controllable_mask_limits_the_controlled_vehicles(long_and_short) -> None:
    scene = long_and_short[0]
    mask = np.zeros(scene.num_vehicles, dtype=bool)
    mask[[1, 4]] = True
    env = DrivingVecEnv([scene], n_slots=6, horizon=40, controllable=[mask], prime_steps=PRIME, seed=0)
    assert env.max_agents_per_scene == 2
    env.reset()
    for spec in env.current_state().specs:
        assert set(spec.controlled.tolist()) <= {1, 4}
    with pytest.raises(ValueError, match="agents_per_scene=3"):
        env.set_agents_per_scene(3)
    with pytest.raises(ValueError, match=r"controllable\[0\].*shape \(6,\)"):
        DrivingVecEnv([scene], n_slots=2, horizon=40, controllable=[mask[:3]])
    with pytest.raises(ValueError, match="one mask"):
        DrivingVecEnv([scene], n_slots=2, horizon=40, controllable=[mask, mask])


def test_scene_weights_set_how_often_each_recording_is_sampled(long_and_short) -> None:
    env = DrivingVecEnv(long_and_short, n_slots=400, horizon=40, scene_weights=[1.0, 3.0], prime_steps=PRIME, seed=0)
    env.reset()
    scenes = np.array([s.scene for s in env.current_state().specs])
    assert abs(np.mean(scenes == 1) - 0.75) < 0.07  # uniform over windows would give 15 / (215 + 15) = 0.07
    with pytest.raises(ValueError, match="scene_weights must be 2"):
        DrivingVecEnv(long_and_short, n_slots=2, horizon=40, scene_weights=[1.0, -1.0])


@pytest.mark.parametrize("bad", [0, 201, 2.5, True])
def test_bad_min_horizon(long_and_short, bad) -> None:
    with pytest.raises(ValueError, match="min_horizon must be None or an integer in"):
        DrivingVecEnv(long_and_short, n_slots=2, horizon=200, min_horizon=bad)


def test_default_sampling_is_unchanged_by_the_new_options(long_and_short) -> None:
    """All-ones masks and min_horizon == horizon draw exactly what the plain env draws (same seed)."""
    plain = DrivingVecEnv(long_and_short, n_slots=8, agents_per_scene=2, horizon=40, prime_steps=PRIME, seed=5)
    masks = [np.ones(s.num_vehicles, dtype=bool) for s in long_and_short]
    new = DrivingVecEnv(
        long_and_short,
        n_slots=8,
        agents_per_scene=2,
        horizon=40,
        min_horizon=40,
        controllable=masks,
        prime_steps=PRIME,
        seed=5,
    )
    plain.reset(), new.reset()
    for a, b in zip(plain.current_state().specs, new.current_state().specs, strict=True):
        assert (a.scene, a.start, a.horizon) == (b.scene, b.start, b.horizon)
        np.testing.assert_array_equal(a.controlled, b.controlled)


def test_a_recording_with_fewer_vehicles_serves_as_many_as_it_has(long_and_short) -> None:
    """With min_horizon, 4 agents per scene still draws the one-follower pair (controlling 1), and an instance that
    ends alone is replaced by one of the same size, so every slot keeps one vehicle."""
    long, short = long_and_short
    pair = dataclasses.replace(long, scene_id="pair", source="pair")
    follower = np.zeros(pair.num_vehicles, dtype=bool)
    follower[2] = True
    scenes = (short, pair)
    env = DrivingVecEnv(
        scenes,
        n_slots=20,
        agents_per_scene=4,
        horizon=200,
        min_horizon=20,
        prime_steps=PRIME,
        seed=0,
        controllable=[None, follower],
        scene_weights=[1, 1],
    )
    np.testing.assert_array_equal(env.horizons_for(4), [54, 200])
    env.reset()
    sizes = {(s.scene, len(s.controlled)) for s in env.current_state().specs}
    assert (1, 1) in sizes and (0, 4) in sizes
    assert all(s.controlled.tolist() == [2] for s in env.current_state().specs if s.scene == 1)
    before = env.controlled_per_instance()
    for _ in range(60):  # past the short instances' horizon: they are replaced alone
        env.step(np.zeros((20, 2), dtype=np.float32))
    assert env.controlled_per_instance() == before
    fixed = DrivingVecEnv(scenes, n_slots=20, agents_per_scene=4, horizon=40, prime_steps=PRIME, controllable=[None, follower])
    fixed.reset()
    assert {s.scene for s in fixed.current_state().specs} == {0}  # without min_horizon, the pair cannot serve 4
