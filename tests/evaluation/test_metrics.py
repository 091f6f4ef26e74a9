"""Known answers for every metric: hand-built DataFrames, and scripted simulations whose outcome is known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.evaluation import (
    METRICS,
    ConstantVelocityDriver,
    evaluate,
    emergent_rates,
    logger_summary,
    make_metric,
    mean_rmse,
    rmse_by_horizon,
)
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.step_metrics import STEP_METRICS, box_distance, make_step_metric
from sb3_psgail.sim.simulator import InstanceSpec, Simulator


def rows(errors_xy: list[np.ndarray], horizon: int, dt: float = 0.1) -> pd.DataFrame:
    """Trajectories whose simulated position is the logged one plus the given per-step (x, y) offsets."""
    parts = []
    for i, off in enumerate(errors_xy):
        steps = np.arange(1, horizon + 1)
        lx = 10.0 * steps * dt
        parts.append(
            pd.DataFrame(
                {
                    "rollout": 0,
                    "sample": 0,
                    "vehicle_index": i,
                    "step": steps,
                    "time_s": steps * dt,
                    "x": lx + off[:, 0],
                    "y": off[:, 1],
                    "logged_x": lx,
                    "logged_y": 0.0,
                    "lane_offset": off[:, 1],
                    "logged_lane_offset": 0.0,
                    "speed": 10.0 + off[:, 0],
                    "logged_speed": 10.0,
                    "is_colliding": False,
                    "is_offroad": False,
                    "hard_brake": False,
                    "logged_is_colliding": False,
                    "logged_is_offroad": False,
                    "logged_hard_brake": False,
                    "accel": 0.0,
                    "logged_accel": 0.0,
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


class TestRMSE:
    def test_two_trajectories_with_a_known_offset(self) -> None:
        horizon = 30  # 3 s
        t = np.arange(1, horizon + 1) * 0.1
        # trajectory A drifts by (3t, 4t): error 5t; trajectory B is exact: RMSE(t) = sqrt((25 t² + 0) / 2)
        a = np.stack([3 * t, 4 * t], axis=1)
        b = np.zeros((horizon, 2))
        table = rmse_by_horizon(rows([a, b], horizon))
        np.testing.assert_allclose(table.index.to_numpy(), [1.0, 2.0, 3.0])
        np.testing.assert_allclose(table["rmse_position"].to_numpy(), 5 * np.array([1.0, 2.0, 3.0]) / np.sqrt(2))
        # lane offset error 4t on A only, speed error 3t on A only
        np.testing.assert_allclose(table["rmse_lane_offset"].to_numpy(), 4 * np.array([1.0, 2.0, 3.0]) / np.sqrt(2))
        np.testing.assert_allclose(table["rmse_speed"].to_numpy(), 3 * np.array([1.0, 2.0, 3.0]) / np.sqrt(2))
        assert (table["n_trajectories"] == 2).all()

    def test_is_root_mean_square_not_mean_absolute(self) -> None:
        # errors 1 and 3 at every step: RMSE sqrt(5), not the mean absolute error 2
        one = np.tile([1.0, 0.0], (10, 1))
        three = np.tile([3.0, 0.0], (10, 1))
        table = rmse_by_horizon(rows([one, three], 10), [1.0])
        assert table["rmse_position"].iloc[0] == pytest.approx(np.sqrt(5.0))

    def test_mean_over_the_episode(self) -> None:
        horizon = 20
        t = np.arange(1, horizon + 1) * 0.1
        a = np.stack([2 * t, 0 * t], axis=1)  # error 2t on one of two trajectories
        out = mean_rmse(rows([a, np.zeros((horizon, 2))], horizon))
        assert out["rmse_position"] == pytest.approx(np.mean(2 * t / np.sqrt(2)))
        assert make_metric("mean_rmse", quantity="speed").compute(rows([a, np.zeros((horizon, 2))], horizon)) == pytest.approx(
            np.mean(2 * t / np.sqrt(2))
        )

    def test_horizon_checks(self) -> None:
        df = rows([np.zeros((15, 2))], 15)
        with pytest.raises(ValueError, match="outside the rollouts"):
            rmse_by_horizon(df, [2.0])
        with pytest.raises(ValueError, match="whole number"):
            rmse_by_horizon(df, [0.55])
        with pytest.raises(ValueError, match="needs columns"):
            rmse_by_horizon(df.drop(columns=["logged_speed"]))
        with pytest.raises(ValueError, match="unknown quantity"):
            make_metric("rmse", quantity="heading")


class TestRates:
    def test_rates_are_fractions_of_steps(self) -> None:
        df = rows([np.zeros((40, 2)), np.zeros((40, 2))], 40)
        df.loc[(df.vehicle_index == 0) & df.step.between(5, 7), "is_colliding"] = True  # 3 of 80 steps
        df.loc[(df.vehicle_index == 1) & (df.step >= 31), "is_offroad"] = True  # 10 of 80
        df.loc[df.step == 12, "hard_brake"] = True  # 2 of 80
        df.loc[df.step == 1, "logged_hard_brake"] = True
        assert emergent_rates(df) == pytest.approx(
            {"collision_rate": 3 / 80, "offroad_rate": 10 / 80, "hard_brake_rate": 2 / 80}
        )
        assert emergent_rates(df, logged=True)["hard_brake_rate"] == pytest.approx(2 / 80)

    def test_registry_and_logger_keys(self) -> None:
        assert {"rmse", "mean_rmse", "collision_rate", "offroad_rate", "hard_brake_rate", "realism"} <= set(METRICS)
        with pytest.raises(ValueError, match="unknown metric"):
            make_metric("nope")
        keys = logger_summary(rows([np.ones((30, 2))], 30))
        assert keys["eval/rmse_pos_1s"] == pytest.approx(np.sqrt(2.0))
        assert "eval/rmse_pos_3s" in keys and "eval/rmse_pos_4s" not in keys  # beyond the 3 s rollouts
        assert keys["eval/collision_rate"] == 0.0 and keys["eval/mean_ep_length"] == 30.0
        assert keys["eval/hard_accel_rate"] == 0.0


# ----------------------------------------------------------------------------------------------------------------------
# scripted simulations
class ScriptedAccel:
    """Physical accelerations given per step (zero turn rate)."""

    def __init__(self, accels: dict[int, float]) -> None:
        self.accels = accels

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        self.calls = 0

    def act(self, observations, state, simulator):
        self.calls += 1  # the action of call i produces the row of step i
        a = np.full(len(state.controlled), self.accels.get(self.calls, 0.0))
        return dynamics.normalize_action(a, np.zeros_like(a), simulator.dynamics_config)


def test_scripted_collision_at_step_k(make_scene) -> None:
    horizon, start, k = 40, 5, 12
    frames = np.arange(start + horizon + 1)
    x = np.tile(10.0 + 20.0 * 0.1 * frames, (2, 1))  # both at 20 m/s, side by side
    y = np.zeros((2, len(frames)))
    y[1] = 3.7  # vehicle 1 (logged) one lane over ...
    y[1, start + k : start + k + 3] = 0.0  # ... jumps onto vehicle 0 for steps k, k + 1, k + 2
    scene = make_scene(x, y)
    spec = InstanceSpec(scene=0, start=start, controlled=np.array([0]), horizon=horizon)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=horizon)
    assert df.loc[df.is_colliding, "step"].tolist() == [k, k + 1, k + 2]
    assert emergent_rates(df)["collision_rate"] == pytest.approx(3 / horizon)
    assert emergent_rates(df, logged=True)["collision_rate"] == pytest.approx(3 / horizon)
    assert df.loc[df.step == k, "distance_to_nearest_object"].item() == 0.0
    # one lane apart: 3.7 m between centres less the two half widths
    assert df.loc[df.step == 1, "distance_to_nearest_object"].item() == pytest.approx(3.7 - 1.9)


def test_scripted_hard_brakes(make_scene) -> None:
    horizon = 20
    frames = np.arange(horizon + 8)
    scene = make_scene(np.tile(10.0 + 2.0 * frames, (1, 1)), np.zeros((1, len(frames))))
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=horizon)
    # -3.5 twice and exactly -3 once count; -2.9 does not
    driver = ScriptedAccel({3: -3.5, 4: -3.5, 8: -3.0, 9: -2.9})
    df = evaluate(driver, [scene], instances=[spec], horizon=horizon)
    assert df.loc[df.hard_brake, "step"].tolist() == [3, 4, 8]
    assert emergent_rates(df)["hard_brake_rate"] == pytest.approx(3 / horizon)
    np.testing.assert_allclose(df.loc[df.step.isin([3, 9]), "accel"].to_numpy(), [-3.5, -2.9])


def test_scripted_offroad(make_scene) -> None:
    horizon, start, v, theta = 40, 5, 20.0, 0.05
    frames = np.arange(start + horizon + 1)
    # in the left lane (centre y = 7.4, left road edge 1.85 m further), heading 0.05 rad to the left
    scene = make_scene(
        (10.0 + v * 0.1 * frames)[None, :], np.full((1, len(frames)), 7.4), heading=np.full((1, len(frames)), theta)
    )
    spec = InstanceSpec(scene=0, start=start, controlled=np.array([0]), horizon=horizon)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=horizon)
    drift = v * np.sin(theta) * 0.1 * np.arange(1, horizon + 1)  # lateral offset at each step. Units: m
    past = drift - 1.85  # beyond the road edge
    assert np.abs(past - 1.0).min() > 0.04  # no step is near the 1 m threshold
    np.testing.assert_allclose(df["distance_to_road_edge"].to_numpy(), 1.85 - drift, atol=1e-9)
    assert df.loc[df.is_offroad, "step"].tolist() == (np.flatnonzero(past > 1.0) + 1).tolist()
    assert emergent_rates(df)["offroad_rate"] == pytest.approx((past > 1.0).mean())
    assert not df["logged_is_offroad"].any()


def test_box_distance_known_cases(make_scene) -> None:
    # boxes 4.5 x 1.9: 10 m apart along x -> gap 5.5; 1 m apart -> overlap; rotated by 90 degrees -> 10 - 2.25 - 0.95
    x = np.array([[0.0], [10.0], [1.0], [10.0]]) + 100
    y = np.zeros((4, 1))
    heading = np.array([[0.0], [0.0], [0.0], [np.pi / 2]])
    sim = Simulator([make_scene(np.repeat(x, 3, axis=1), np.repeat(y, 3, axis=1), heading=np.repeat(heading, 3, axis=1))])
    state, _ = sim.reset([InstanceSpec(scene=0, start=2, controlled=np.zeros(0, dtype=np.int64), horizon=0)])
    d = box_distance(state, np.array([0, 0, 0]), np.array([1, 2, 3]))
    np.testing.assert_allclose(d, [5.5, 0.0, 10.0 - 2.25 - 0.95])


def test_step_metric_registry() -> None:
    assert {"is_colliding", "is_offroad", "hard_brake", "distance_to_nearest_object", "log_divergence"} <= set(STEP_METRICS)
    with pytest.raises(ValueError, match="unknown step metric"):
        make_step_metric("nope")
