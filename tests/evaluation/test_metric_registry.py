"""The one metric registry: a new metric in one call reaches evaluate(), summarize() and logger_summary()."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.evaluation import (
    METRICS,
    ROLLOUT_METRICS,
    ConstantVelocityDriver,
    DataFrameMetric,
    evaluate,
    logger_summary,
    register_metric,
    summarize,
    unregister_metric,
)
from sb3_psgail.sim.metric_registry import metric_entries
from sb3_psgail.sim.simulator import Simulator
from sb3_psgail.sim.step_metrics import STEP_METRICS, MetricResult, StepMetric, make_step_metric

#: The columns evaluate() recorded before the registry, in their order.
BUILT_IN_COLUMNS = (
    "speed",
    "lane_offset",
    "accel",
    "angular_speed",
    "angular_accel",
    "is_colliding",
    "is_offroad",
    "hard_brake",
    "distance_to_nearest_object",
    "time_to_collision",
    "distance_to_road_edge",
    "gap_to_leader",
)


class FastMetric(StepMetric):
    """True where the vehicle drives faster than a threshold that splits the test scene's speeds."""

    name = "is_fast"
    threshold = 0.0  # set per test

    def compute(self, sim, state, obs) -> MetricResult:  # type: ignore[no-untyped-def]
        return MetricResult(state.speed[obs.vehicles] > self.threshold, np.ones(len(obs.vehicles), dtype=bool))


@pytest.fixture
def fast_metric() -> Iterator[type[FastMetric]]:
    before = metric_entries()
    register_metric(FastMetric, rate="fast_rate")  # the one call
    yield FastMetric
    for name in ("is_fast", "fast_rate"):
        unregister_metric(name)
    assert metric_entries() == before


def test_built_in_columns_and_summaries_are_unchanged() -> None:
    assert ROLLOUT_METRICS == BUILT_IN_COLUMNS
    assert tuple(ROLLOUT_METRICS) == BUILT_IN_COLUMNS
    assert list(STEP_METRICS) == [*BUILT_IN_COLUMNS, "log_divergence"]
    summary = [e.name for e in metric_entries("rollout") if e.summary]
    assert summary == ["collision_rate", "offroad_rate", "hard_brake_rate", "hard_accel_rate"]
    assert {"rmse", "mean_rmse", "realism"} <= set(METRICS) and "speed" not in METRICS


def test_new_metric_in_one_call_reaches_evaluate_summarize_and_logger(
    fast_metric: type[FastMetric], straight_sim: Simulator
) -> None:
    speeds = straight_sim.scenes[0].speed[straight_sim.scenes[0].present]
    fast_metric.threshold = float(np.median(speeds))
    assert ROLLOUT_METRICS[-1] == "is_fast" and "is_fast" in STEP_METRICS and "fast_rate" in METRICS
    df = evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_controlled=3, n_rollouts=4, horizon=20)
    assert df["is_fast"].dtype == bool and df["logged_is_fast"].dtype == bool
    np.testing.assert_array_equal(df["is_fast"].to_numpy(), df["speed"].to_numpy() > fast_metric.threshold)
    np.testing.assert_array_equal(df["logged_is_fast"].to_numpy(), df["logged_speed"].to_numpy() > fast_metric.threshold)
    rate = float(df["is_fast"].mean())
    assert 0.0 < rate < 1.0  # the threshold splits the rows, so a wrong column could not pass
    keys = logger_summary(df)
    assert keys["eval/fast_rate"] == rate
    result = summarize(df, realism=False)
    assert result.rates["fast_rate"] == rate
    assert result.expert_rates["fast_rate"] == float(df["logged_is_fast"].mean())
    assert list(result.rates)[:3] == ["collision_rate", "offroad_rate", "hard_brake_rate"]


def test_a_summary_rollout_metric_reaches_the_summaries(straight_sim: Simulator) -> None:
    @register_metric(summary=True)
    class MeanSpeed(DataFrameMetric):
        name = "mean_speed"

        def compute(self, df: pd.DataFrame) -> float:
            return float(df["speed"].mean())

    try:
        df = evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_controlled=2, n_rollouts=2, horizon=10)
        assert logger_summary(df)["eval/mean_speed"] == float(df["speed"].mean())
        result = summarize(df, realism=False)
        assert result.rates["mean_speed"] == float(df["speed"].mean())
        assert "mean_speed" not in result.expert_rates  # it has no logged form
    finally:
        unregister_metric("mean_speed")


def test_registration_errors(fast_metric: type[FastMetric]) -> None:
    register_metric(FastMetric, rate="fast_rate")  # the same registration again is a no-op

    class Other(FastMetric):
        name = "is_fast"

    with pytest.raises(ValueError, match="'is_fast' is already registered"):
        register_metric(Other)
    with pytest.raises(ValueError, match="'speed' is already registered"):

        @register_metric
        class Speed2(FastMetric):
            name = "speed"

    with pytest.raises(ValueError, match="rate='collision_rate' is already registered"):

        @register_metric(rate="collision_rate")
        class Fast2(FastMetric):
            name = "is_fast_2"

    assert "is_fast_2" not in STEP_METRICS  # a refused registration leaves nothing behind
    with pytest.raises(ValueError, match="summary=True is for rollout metrics"):

        @register_metric(summary=True)
        class Fast3(FastMetric):
            name = "is_fast_3"

    with pytest.raises(TypeError, match="neither a StepMetric nor a DataFrameMetric"):
        register_metric(dict)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="must be a class"):
        register_metric(FastMetric())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown step metric 'fast_rate'"):
        make_step_metric("fast_rate")  # one name space, but each maker builds its own kind
    with pytest.raises(ValueError, match="unknown metric 'nope'"):
        unregister_metric("nope")
