"""evaluate(): the row layout, the oracle, the baselines' ordering, trained models, sampling and errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

import sb3_psgail
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.evaluation import (
    ROLLOUT_METRICS,
    ConstantVelocityDriver,
    IDMDriver,
    LoggedReplayDriver,
    PolicyDriver,
    RandomDriver,
    emergent_rates,
    evaluate,
    mean_rmse,
    realism_scores,
    rmse_by_horizon,
    rmse_vs_n_controlled,
    sample_instances,
)
from sb3_psgail.sim.simulator import InstanceSpec, Simulator


def test_rows_and_columns(straight_sim: Simulator) -> None:
    df = evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_controlled=3, n_rollouts=4, n_samples=2, horizon=20)
    assert len(df) == 4 * 2 * 3 * 20
    for name in ("scene_id", "rollout", "sample", "start_frame", "vehicle_id", "step", "time_s", "n_controlled", "x"):
        assert name in df.columns
    for name in (*ROLLOUT_METRICS, "x", "y", "heading"):
        assert name in df.columns and f"logged_{name}" in df.columns
    assert df.groupby(["rollout", "sample", "vehicle_index"]).size().eq(20).all()
    assert df["step"].min() == 1 and df["step"].max() == 20
    np.testing.assert_allclose(df["time_s"], df["step"] * 0.1)
    assert (df["n_controlled"] == 3).all()
    # the logged columns are the recording's values at start + step
    scene = straight_sim.scenes[0]
    frame = (df["start_frame"] + df["step"]).to_numpy()
    np.testing.assert_allclose(df["logged_x"], scene.x[df["vehicle_index"], frame])
    np.testing.assert_allclose(df["logged_speed"], scene.speed[df["vehicle_index"], frame])
    cfg = df.attrs["evaluation"]
    assert cfg["version"] == sb3_psgail.__version__ and cfg["seed"] == 0 and cfg["data_files"] == ["make_straight_road_scene"]
    assert cfg["method"] == "constant_velocity"


def test_logged_replay_is_exact(real_sim: Simulator) -> None:
    df = evaluate(LoggedReplayDriver(), simulator=real_sim, n_controlled=2, n_rollouts=6, n_samples=2, horizon=40)
    table = rmse_by_horizon(df)
    assert (table[["rmse_position", "rmse_lane_offset", "rmse_speed"]].to_numpy() == 0.0).all()
    for name in ROLLOUT_METRICS:
        np.testing.assert_array_equal(df[name].to_numpy(), df[f"logged_{name}"].to_numpy())


def test_baselines_order_on_real_traffic(real_sim: Simulator) -> None:
    """Replay < constant velocity < random in RMSE, and the reverse in realism; the replay scores best."""
    kwargs = dict(simulator=real_sim, n_controlled=2, n_rollouts=12, n_samples=4, horizon=40, seed=1)
    runs = {d.name: evaluate(d, **kwargs) for d in (LoggedReplayDriver(), ConstantVelocityDriver(), RandomDriver())}
    err = {name: mean_rmse(df) for name, df in runs.items()}
    for q in ("rmse_position", "rmse_speed"):
        assert err["logged_replay"][q] == 0.0 < err["constant_velocity"][q] < err["random"][q]
    meta = {name: realism_scores(df)["meta_metric"] for name, df in runs.items()}
    assert meta["logged_replay"] > meta["constant_velocity"] > meta["random"]
    assert 0.0 < meta["random"] and meta["logged_replay"] <= 1.0


def test_idm_mobil_passes_a_slow_leader(make_scene) -> None:
    frames = np.arange(80)
    # ego at 25 m/s behind a logged vehicle at 15 m/s in the right lane; the left lane is free
    x = np.stack([20.0 + 2.5 * frames, 60.0 + 1.5 * frames])
    y = np.zeros((2, 80))
    speed = np.stack([np.full(80, 25.0), np.full(80, 15.0)])
    scene = make_scene(x, y, speed=speed, num_lanes=2)
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=60)
    lane_keeping = evaluate(IDMDriver(mobil=False), [scene], instances=[spec], horizon=60)
    changing = evaluate(IDMDriver(), [scene], instances=[spec], horizon=60)
    assert not lane_keeping["is_colliding"].any() and not changing["is_colliding"].any()
    assert lane_keeping["speed"].iloc[-1] < 20.0 and abs(lane_keeping["y"]).max() < 0.05  # follows, stays in lane
    assert changing["y"].iloc[-1] == pytest.approx(3.7, abs=0.3)  # moved to the left lane centre
    assert changing["speed"].iloc[-1] > lane_keeping["speed"].iloc[-1]


class PredictSpy:
    """Forwards predict() to a model and records what it was given."""

    def __init__(self, model) -> None:
        self.model = model
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.calls: list[tuple[object, np.ndarray]] = []
        self.returned: list[object] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.calls.append((state, np.array(episode_start)))
        actions, new_state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        self.returned.append(new_state)
        return actions, new_state


def test_psgail_model(straight_scene) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = DrivingVecEnv([straight_scene], n_slots=10, agents_per_scene=5, horizon=30)
        model = PSGAIL(
            "MlpGruPolicy",
            env,
            extract_demonstrations([straight_scene]),
            n_steps=30,
            discriminator_trainer_kwargs=dict(n_epochs=1),
        )
    spy = PredictSpy(model)
    df = evaluate(spy, [straight_scene], n_controlled=5, n_rollouts=2, n_samples=2, horizon=30, deterministic=False)
    assert len(df) == 2 * 2 * 5 * 30 and np.isfinite(df[["x", "y", "speed"]].to_numpy()).all()
    # recurrent state: none and episode_start at t = 0, then the state predict returned, never an episode start
    assert spy.calls[0][0] is None and spy.calls[0][1].all() and len(spy.calls[0][1]) == 20
    for (state, start), previous in zip(spy.calls[1:], spy.returned[:-1], strict=True):
        assert state is previous and not start.any()
    # the same seed reproduces stochastic rollouts; deterministic ones do not depend on it
    again = evaluate(model, [straight_scene], n_controlled=5, n_rollouts=2, n_samples=2, horizon=30, deterministic=False)
    np.testing.assert_array_equal(df["x"].to_numpy(), again["x"].to_numpy())
    assert df.attrs["evaluation"]["method"] == "PredictSpy"
    assert PolicyDriver(model).name == "PSGAIL"


class ConstantActionDriver(ConstantVelocityDriver):
    """The same normalised action for every controlled vehicle at every step."""

    name = "constant_action"

    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.asarray(action, dtype=np.float64)

    def act(self, observations, state, simulator) -> np.ndarray:
        return np.tile(self.action, (len(state.controlled), 1))


@pytest.mark.parametrize("action", [(0.0, 0.0), (0.25, -0.5)], ids=["zero", "accel-and-turn"])
def test_sb3_ppo_model_drives_the_vehicles_with_its_actions(straight_scene, action) -> None:
    """A PPO model whose deterministic action is a known constant gives the rollouts of a driver taking that action."""
    env = DrivingVecEnv([straight_scene], n_slots=4, agents_per_scene=2, horizon=20)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, seed=0, device="cpu")
    with th.no_grad():  # the Gaussian's mean is action_net's bias alone
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.copy_(th.as_tensor(action))
    kwargs = dict(n_controlled=2, n_rollouts=3, horizon=20)
    df = evaluate(model, [straight_scene], **kwargs)
    reference = evaluate(ConstantActionDriver(action), [straight_scene], **kwargs)
    assert len(df) == 3 * 2 * 20 and df.attrs["evaluation"]["method"] == "PPO"
    for name in ("x", "y", "heading", "speed", *ROLLOUT_METRICS):
        np.testing.assert_allclose(df[name].to_numpy(dtype=float), reference[name].to_numpy(dtype=float), atol=1e-5)
    assert emergent_rates(df) == emergent_rates(reference)
    if action == (0.0, 0.0):  # and, taking no action, keeps every vehicle's speed
        first = df.groupby(["rollout", "vehicle_index"])["speed"].transform("first")
        np.testing.assert_allclose(df["speed"], first, atol=1e-9)


def test_rmse_vs_n_controlled_known_answer(make_scene) -> None:
    """Constant velocity against vehicles that accelerate at ±a: the errors at step k are a (k dt)² / 2 in position
    and a k dt in speed whichever vehicles are controlled, so every count of the sweep has the same known RMSE."""
    n, num_frames, dt, a, horizon = 12, 80, 0.1, 0.5, 20
    t = np.arange(num_frames) * dt
    accel = np.where(np.arange(n) % 2 == 0, a, -a)[:, None]  # (n, 1) Units: m/s²
    x0 = 20.0 + 50.0 * (np.arange(n) // 3)[:, None]  # 4 vehicles per lane, 50 m apart
    x = x0 + 20.0 * t + 0.5 * accel * t**2
    y = np.repeat((np.arange(n) % 3)[:, None] * 3.7, num_frames, axis=1)  # lane centres
    scene = make_scene(x, y, speed=20.0 + accel * t, num_lanes=3)
    sweep = rmse_vs_n_controlled(ConstantVelocityDriver(), [scene], [1, 4, "all"], n_rollouts=3, horizon=horizon)
    assert sweep["n_controlled"].tolist() == ["1", "4", "all"]
    assert sweep["mean_n_controlled"].tolist() == [1.0, 4.0, 12.0]
    k = np.arange(1, horizon + 1)
    np.testing.assert_allclose(sweep["rmse_position"], np.mean(0.5 * a * (k * dt) ** 2), rtol=1e-6)
    np.testing.assert_allclose(sweep["rmse_speed"], np.mean(a * k * dt), rtol=1e-6)
    np.testing.assert_allclose(sweep["rmse_lane_offset"], 0.0, atol=1e-9)


def test_sample_instances(straight_sim: Simulator) -> None:
    a = sample_instances(straight_sim, 4, 6, horizon=30, prime_steps=5, rng=np.random.default_rng(3))
    b = sample_instances(straight_sim, 4, 6, horizon=30, prime_steps=5, rng=np.random.default_rng(3))
    for s, t in zip(a, b, strict=True):
        assert (s.scene, s.start) == (t.scene, t.start) and np.array_equal(s.controlled, t.controlled)
        assert len(np.unique(s.controlled)) == 4 and np.all(np.diff(s.controlled) > 0)
        assert s.start >= 5 and s.start + 30 < straight_sim.scenes[0].num_frames
    assert len({s.start for s in a}) == 6  # windows are drawn without replacement while they last


def test_errors(straight_scene, straight_sim: Simulator) -> None:
    with pytest.raises(ValueError, match="n_controlled"):
        evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_controlled=0)
    with pytest.raises(ValueError, match="no window"):
        evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_controlled=13, horizon=20)
    with pytest.raises(ValueError, match="no window"):
        evaluate(ConstantVelocityDriver(), simulator=straight_sim, horizon=200)
    with pytest.raises(ValueError, match="same scenes"):
        evaluate(ConstantVelocityDriver(), [straight_scene, straight_scene], simulator=straight_sim, horizon=20)
    with pytest.raises(TypeError, match="neither a Driver"):
        evaluate(object(), simulator=straight_sim, horizon=20)

    class Bad(ConstantVelocityDriver):
        def act(self, observations, state, simulator):
            return np.zeros((len(state.controlled), 3))

    with pytest.raises(ValueError, match="expected"):
        evaluate(Bad(), simulator=straight_sim, horizon=20)

    class Wrong:
        observation_space = type("Box", (), {"shape": (4,)})()

        def predict(self, *args, **kwargs):
            raise AssertionError

    with pytest.raises(ValueError, match="observation space"):
        evaluate(Wrong(), simulator=straight_sim, horizon=20)
