"""Distributional realism in the style of the Waymo Open Sim Agents Challenge (WOSAC, 2023 edition).

Each sampled instance is simulated k times (``evaluate(..., n_samples=k)``, with ``deterministic=False`` for a
trained model, else its k simulations coincide). For every controlled vehicle and every
feature, the k simulations give an empirical distribution, and the score is how likely the *logged* behaviour of
that vehicle is under it:

1. **Histogram features** (speed, linear and angular speed and acceleration, distance to the nearest object, time to
   collision, distance to the road edge): the k simulations' values of the vehicle at all steps (``pool_time=True``,
   WOSAC's ``independent_timesteps``; False: one histogram per step) are binned over a fixed range, values outside
   it falling into the edge bins, with additive smoothing:

   .. math:: p_b = \\frac{n_b + \\alpha}{N + \\alpha B}

   and the vehicle's likelihood is :math:`\\exp(\\frac{1}{T}\\sum_t \\log p_{b(x^{log}_t)})`, the geometric mean over
   its logged steps of the probability of the logged value's bin, in (0, 1].
2. **Indicator features** (collision, offroad): whether the vehicle ever collided (went offroad) in the episode,
   per simulation; its likelihood is the smoothed frequency among the k simulations of the logged outcome,
   :math:`(n + \\alpha) / (k + 2\\alpha)`.

A feature's score is the mean likelihood over vehicles (and rollouts); the **meta-metric** is the weighted sum of the
feature scores with weights summing to 1 (WOSAC 2023: 0.05 for each kinematic feature, 0.1 for distance to the
nearest object, time to collision and distance to the road edge, 0.25 for collision and offroad), so it lies in [0, 1].

The logged replay reproduces the log in every simulation: its histogram is the log's own empirical distribution,
which maximises the unsmoothed likelihood, so it is the reference ceiling (up to the smoothing, which moves every
method's probabilities by the same pseudo-counts).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sb3_psgail.sim.metric_registry import DataFrameMetric, register_metric, require_columns


class FeatureKind(enum.Enum):
    """How a realism feature's distribution is estimated."""

    HISTOGRAM = "histogram"
    """Per-step values binned over a fixed range."""
    INDICATOR = "indicator"
    """A per-episode boolean: did it ever happen."""


@dataclass(frozen=True)
class RealismFeature:
    """One feature of the realism score.

    :param name: feature name in the results
    :param column: simulated column of the rollout DataFrame (the logged one is ``logged_<column>``)
    :param kind: histogram or episode indicator
    :param weight: weight in the meta-metric
    :param group: ``"kinematic"``, ``"interactive"`` or ``"map"``
    :param low: lower end of the histogram range (histograms only); values below fall into the first bin
    :param high: upper end; values above fall into the last bin
    :param n_bins: number of bins
    """

    name: str
    column: str
    kind: FeatureKind
    weight: float
    group: str
    low: float = 0.0
    high: float = 1.0
    n_bins: int = 10

    def __post_init__(self) -> None:
        if self.weight < 0:
            raise ValueError(f"realism feature {self.name!r}: weight must be >= 0, got {self.weight}")
        if self.group not in ("kinematic", "interactive", "map"):
            raise ValueError(f"realism feature {self.name!r}: group must be kinematic, interactive or map, got {self.group!r}")
        if self.kind is FeatureKind.HISTOGRAM:
            if not self.high > self.low:
                raise ValueError(f"realism feature {self.name!r}: need high > low, got ({self.low}, {self.high})")
            if self.n_bins < 1:
                raise ValueError(f"realism feature {self.name!r}: n_bins must be >= 1, got {self.n_bins}")

    def bin_of(self, values: np.ndarray) -> np.ndarray:
        """Bin index of each value, values outside the range clipped into the edge bins."""
        scaled = (np.asarray(values, dtype=np.float64) - self.low) / (self.high - self.low) * self.n_bins
        return np.clip(np.floor(scaled), 0, self.n_bins - 1).astype(np.int64)


_HIST, _IND = FeatureKind.HISTOGRAM, FeatureKind.INDICATOR
#: The default features: WOSAC's list and meta-metric weights, with ranges and bins suited to highway traffic.
DEFAULT_REALISM_FEATURES: tuple[RealismFeature, ...] = (
    RealismFeature("linear_speed", "speed", _HIST, 0.05, "kinematic", 0.0, 40.0, 20),  # Units: m/s, 2 m/s bins
    RealismFeature("linear_acceleration", "accel", _HIST, 0.05, "kinematic", -5.5, 5.5, 11),  # Units: m/s², centred on 0
    RealismFeature("angular_speed", "angular_speed", _HIST, 0.05, "kinematic", -0.275, 0.275, 11),  # Units: rad/s
    RealismFeature("angular_acceleration", "angular_accel", _HIST, 0.05, "kinematic", -2.75, 2.75, 11),  # Units: rad/s²
    RealismFeature("distance_to_nearest_object", "distance_to_nearest_object", _HIST, 0.10, "interactive", 0.0, 40.0, 20),
    RealismFeature("collision_indication", "is_colliding", _IND, 0.25, "interactive"),
    RealismFeature("time_to_collision", "time_to_collision", _HIST, 0.10, "interactive", 0.0, 5.0, 10),  # Units: s
    RealismFeature("distance_to_road_edge", "distance_to_road_edge", _HIST, 0.10, "map", -5.0, 15.0, 20),  # Units: m
    RealismFeature("offroad_indication", "is_offroad", _IND, 0.25, "map"),
)
del _HIST, _IND


@dataclass(frozen=True)
class RealismConfig:
    """Settings of the realism score.

    :param features: the features and their weights (must sum to 1)
    :param smoothing: additive smoothing pseudo-count :math:`\\alpha` per bin (0.1 in WOSAC)
    :param pool_time: one histogram per vehicle over all steps (True, WOSAC) or one per vehicle and step
    """

    features: tuple[RealismFeature, ...] = DEFAULT_REALISM_FEATURES
    smoothing: float = 0.1
    pool_time: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "features", tuple(self.features))
        if not self.features:
            raise ValueError("RealismConfig needs at least one feature")
        names = [f.name for f in self.features]
        if len(set(names)) != len(names):
            raise ValueError(f"realism feature names must be unique, got {names}")
        total = sum(f.weight for f in self.features)
        if abs(total - 1.0) > 1e-6:
            weights = {f.name: f.weight for f in self.features}
            raise ValueError(f"realism feature weights must sum to 1, got {total:.6f} ({weights})")
        if not self.smoothing > 0:
            raise ValueError(f"smoothing must be > 0 (a zero count would give log 0), got {self.smoothing}")


def _vehicle_codes(df: pd.DataFrame) -> tuple[np.ndarray, pd.DataFrame]:
    """Dense code of the (rollout, vehicle) of every row, and the table of those pairs."""
    keys = df[["rollout", "vehicle_index"]].to_numpy(np.int64)
    pairs, code = np.unique(keys, axis=0, return_inverse=True)
    table = pd.DataFrame(pairs, columns=["rollout", "vehicle_index"])
    return code.reshape(-1), table


def _histogram_likelihood(
    feature: RealismFeature, df: pd.DataFrame, code: np.ndarray, num: int, alpha: float, pool_time: bool
) -> np.ndarray:
    """(num,) geometric-mean likelihood of each vehicle's logged values under its simulations' histogram."""
    sim_bin = feature.bin_of(df[feature.column].to_numpy())
    log_rows = df["sample"].to_numpy() == 0  # the logged columns repeat for every sample: read them once
    log_bin = feature.bin_of(df[f"logged_{feature.column}"].to_numpy()[log_rows])
    b = feature.n_bins
    if pool_time:
        cell, num_cells = code, num
    else:
        step = df["step"].to_numpy(np.int64)
        width = int(step.max()) + 1
        cell, num_cells = code * width + step, num * width
    counts = np.bincount(cell * b + sim_bin, minlength=num_cells * b).reshape(num_cells, b).astype(np.float64)
    prob = (counts + alpha) / (counts.sum(axis=1, keepdims=True) + alpha * b)
    loglik = np.log(prob[cell[log_rows], log_bin])
    total = np.bincount(code[log_rows], weights=loglik, minlength=num)
    n = np.bincount(code[log_rows], minlength=num)
    return np.exp(total / np.maximum(n, 1))


def _indicator_likelihood(feature: RealismFeature, df: pd.DataFrame, code: np.ndarray, num: int, alpha: float) -> np.ndarray:
    """(num,) smoothed frequency, among each vehicle's simulations, of its logged episode outcome."""
    sample = df["sample"].to_numpy(np.int64)
    k = int(sample.max()) + 1
    ever_sim = np.zeros(num * k, dtype=bool)
    np.logical_or.at(ever_sim, code * k + sample, df[feature.column].to_numpy(dtype=bool))
    ever_log = np.zeros(num, dtype=bool)
    np.logical_or.at(ever_log, code, df[f"logged_{feature.column}"].to_numpy(dtype=bool))
    seen = np.zeros(num * k, dtype=bool)
    seen[code * k + sample] = True
    n_true = ever_sim.reshape(num, k).sum(axis=1)
    n_sims = seen.reshape(num, k).sum(axis=1)
    p_true = (n_true + alpha) / (n_sims + 2 * alpha)
    return np.where(ever_log, p_true, 1.0 - p_true)


def realism_likelihoods(df: pd.DataFrame, config: RealismConfig | None = None) -> pd.DataFrame:
    """Likelihood of every feature for every (rollout, controlled vehicle).

    :param df: rollout rows from ``evaluate(..., n_samples=k)``
    :param config: features, smoothing and pooling
    :return: one row per (rollout, vehicle): ``rollout``, ``vehicle_index``, ``n_samples`` and one column per feature
        name, each a likelihood in (0, 1]
    """
    config = config or RealismConfig()
    cols = ["rollout", "sample", "vehicle_index", "step"]
    for f in config.features:
        cols += [f.column, f"logged_{f.column}"]
    require_columns(df, cols, "the realism score")
    for f in config.features:
        for c in (f.column, f"logged_{f.column}"):
            if df[c].isna().any():
                raise ValueError(f"the realism score: column {c!r} holds NaN at {int(df[c].isna().sum())} rows")
    code, table = _vehicle_codes(df)
    num = len(table)
    k = df.groupby(["rollout", "vehicle_index"])["sample"].nunique().to_numpy()
    table["n_samples"] = k
    for f in config.features:
        if f.kind is FeatureKind.HISTOGRAM:
            table[f.name] = _histogram_likelihood(f, df, code, num, config.smoothing, config.pool_time)
        else:
            table[f.name] = _indicator_likelihood(f, df, code, num, config.smoothing)
    return table


def realism_scores(df: pd.DataFrame, config: RealismConfig | None = None) -> pd.Series:
    """Feature scores, group scores and the meta-metric.

    :param df: rollout rows from ``evaluate(..., n_samples=k)``
    :param config: features, smoothing and pooling
    :return: one value per feature name (mean likelihood over vehicles), ``kinematic_metrics``,
        ``interactive_metrics`` and ``map_based_metrics`` (weighted means within each group) and ``meta_metric``
        (the weighted sum), all in [0, 1]
    """
    config = config or RealismConfig()
    lik = realism_likelihoods(df, config)
    scores = {f.name: float(lik[f.name].mean()) for f in config.features}
    out = dict(scores)
    for group, key in (
        ("kinematic", "kinematic_metrics"),
        ("interactive", "interactive_metrics"),
        ("map", "map_based_metrics"),
    ):
        members = [f for f in config.features if f.group == group and f.weight > 0]
        if members:
            w = sum(f.weight for f in members)
            out[key] = sum(f.weight * scores[f.name] for f in members) / w
    out["meta_metric"] = sum(f.weight * scores[f.name] for f in config.features)
    return pd.Series(out, name="realism")


@register_metric
class RealismMetric(DataFrameMetric):
    """The WOSAC-style realism meta-metric and its parts (see the module docstring).

    :param config: features, smoothing and pooling
    """

    name = "realism"

    def __init__(self, config: RealismConfig | None = None) -> None:
        self.config = config or RealismConfig()

    def compute(self, df: pd.DataFrame) -> pd.Series:
        """:return: feature scores, group scores and ``meta_metric``"""
        return realism_scores(df, self.config)
