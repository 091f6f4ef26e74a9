"""The realism score against hand-computed likelihoods, and its configuration checks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.evaluation import RealismConfig, RealismFeature, RealismMetric, realism_likelihoods, realism_scores
from sb3_psgail.evaluation.realism import DEFAULT_REALISM_FEATURES, FeatureKind

SPEED = RealismFeature("linear_speed", "speed", FeatureKind.HISTOGRAM, 0.5, "kinematic", 0.0, 10.0, 2)
COLLISION = RealismFeature("collision_indication", "is_colliding", FeatureKind.INDICATOR, 0.5, "interactive")


def two_sample_rows() -> pd.DataFrame:
    """One vehicle, two simulations of two steps: speeds (1, 6) and (2, 3); logged (1, 7); only sample 0 collides."""
    return pd.DataFrame(
        {
            "rollout": [0, 0, 0, 0],
            "sample": [0, 0, 1, 1],
            "vehicle_index": [4, 4, 4, 4],
            "step": [1, 2, 1, 2],
            "speed": [1.0, 6.0, 2.0, 3.0],
            "logged_speed": [1.0, 7.0, 1.0, 7.0],
            "is_colliding": [False, True, False, False],
            "logged_is_colliding": [False, False, False, False],
        }
    )


def test_hand_computed_likelihoods() -> None:
    config = RealismConfig(features=(SPEED, COLLISION), smoothing=0.1)
    lik = realism_likelihoods(two_sample_rows(), config)
    # histogram [0, 5) [5, 10): simulated counts 3 and 1 of 4; logged bins 0 then 1
    p0, p1 = (3 + 0.1) / (4 + 0.2), (1 + 0.1) / (4 + 0.2)
    assert lik["linear_speed"].item() == pytest.approx(np.sqrt(p0 * p1))
    # one of the two simulations collides, the log does not: (1 + 0.1) / (2 + 0.2) of "no collision"
    assert lik["collision_indication"].item() == pytest.approx(1 - 1.1 / 2.2)
    scores = realism_scores(two_sample_rows(), config)
    assert scores["meta_metric"] == pytest.approx(0.5 * np.sqrt(p0 * p1) + 0.5 * 0.5)
    assert scores["kinematic_metrics"] == pytest.approx(np.sqrt(p0 * p1))


def test_per_step_histograms_and_clipping() -> None:
    config = RealismConfig(
        features=(RealismFeature("s", "speed", FeatureKind.HISTOGRAM, 1.0, "kinematic", 0.0, 10.0, 2),), pool_time=False
    )
    df = two_sample_rows()
    df.loc[df.step == 2, "speed"] = 50.0  # above the range: clipped into the last bin, like the logged 7
    lik = realism_likelihoods(df, config)
    step1 = (2 + 0.1) / (2 + 0.2)  # both simulations in bin 0 at step 1, logged 1
    step2 = (2 + 0.1) / (2 + 0.2)  # both in bin 1 at step 2, logged 7
    assert lik["s"].item() == pytest.approx(np.sqrt(step1 * step2))


def test_replay_is_the_ceiling_of_its_own_log() -> None:
    df = two_sample_rows()
    df["speed"] = df["logged_speed"]
    df["is_colliding"] = df["logged_is_colliding"]
    config = RealismConfig(features=(SPEED, COLLISION))
    assert realism_scores(df, config)["meta_metric"] > realism_scores(two_sample_rows(), config)["meta_metric"]
    assert RealismMetric(config).compute(df)["collision_indication"] == pytest.approx(2.1 / 2.2)


def test_configuration_checks() -> None:
    assert sum(f.weight for f in DEFAULT_REALISM_FEATURES) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sum to 1"):
        RealismConfig(features=(SPEED,))
    with pytest.raises(ValueError, match="unique"):
        RealismConfig(features=(SPEED, SPEED))
    with pytest.raises(ValueError, match="high > low"):
        RealismFeature("x", "speed", FeatureKind.HISTOGRAM, 1.0, "kinematic", 1.0, 1.0)
    with pytest.raises(ValueError, match="smoothing"):
        RealismConfig(features=(SPEED, COLLISION), smoothing=0.0)
    df = two_sample_rows()
    df.loc[0, "speed"] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        realism_likelihoods(df, RealismConfig(features=(SPEED, COLLISION)))
    with pytest.raises(ValueError, match="needs columns"):
        realism_scores(two_sample_rows())  # the default features need more columns
