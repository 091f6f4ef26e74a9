"""The paper's metrics, computed from the DataFrame of :func:`~sb3_psgail.evaluation.rollout.evaluate`.

- **RMSE at horizon t** of the global position, the lane offset and the speed, for t = 1 .. 20 s:

  .. math:: \\mathrm{RMSE}(t) = \\sqrt{\\frac{1}{m} \\sum_{i=1}^{m} \\lVert q_i^{sim}(t) - q_i^{log}(t) \\rVert^2}

  over the m simulated trajectories (one per controlled vehicle, rollout and sample). This is the true RMSE; the
  original notebooks averaged absolute errors instead.
- **Emergent rates**: offroad duration (fraction of steps with the vehicle centre more than 1 m past a road edge),
  collision rate (fraction of steps colliding) and hard-brake rate (fraction of steps with accel <= -3 m/s²), over
  all controlled-vehicle steps.
- **Mean RMSE over the episode** (Fig. 3): the mean over the steps 1 .. horizon of the per-step RMSE, and its sweep
  over the number of controlled vehicles, :func:`rmse_vs_n_controlled`.

Metrics are ``<Thing>Metric`` classes with a ``compute(df)`` method, registered by name in the one metric registry
(:mod:`sb3_psgail.sim.metric_registry`, shared with the per-step metrics); :data:`METRICS` is its view of these
rollout metrics and :func:`make_metric` builds one. The functions below are shortcuts over them; the summaries
(:func:`summary_scalars`, :func:`logger_summary`, :func:`~sb3_psgail.evaluation.results.summarize`) report every
metric registered with ``summary=True``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sb3_psgail.sim.metric_registry import (
    DataFrameMetric,
    MetricClassView,
    RateMetric,
    get_metric_class,
    register_metric,
    require_columns,
    summary_metric_names,
)

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene
    from sb3_psgail.evaluation.rollout import NControlled

#: Quantities compared with the log, and their (simulated, logged) column pairs.
QUANTITY_COLUMNS: dict[str, tuple[tuple[str, str], ...]] = {
    "position": (("x", "logged_x"), ("y", "logged_y")),
    "lane_offset": (("lane_offset", "logged_lane_offset"),),
    "speed": (("speed", "logged_speed"),),
}
QUANTITIES: tuple[str, ...] = tuple(QUANTITY_COLUMNS)
#: Emergent rates and the boolean column each is the mean of.
RATE_COLUMNS: dict[str, str] = {
    "collision_rate": "is_colliding",
    "offroad_rate": "is_offroad",
    "hard_brake_rate": "hard_brake",
}


def squared_error(df: pd.DataFrame, quantity: str) -> np.ndarray:
    """Squared error against the log of one quantity, row by row.

    :param df: rollout rows
    :param quantity: ``"position"`` (squared Euclidean distance), ``"lane_offset"`` or ``"speed"``
    :return: (num_rows,) squared errors. Units: m², m² or (m/s)²
    """
    if quantity not in QUANTITY_COLUMNS:
        raise ValueError(f"unknown quantity {quantity!r}; known: {list(QUANTITY_COLUMNS)}")
    pairs = QUANTITY_COLUMNS[quantity]
    require_columns(df, [c for pair in pairs for c in pair], f"the {quantity} error")
    return sum((df[a].to_numpy(np.float64) - df[b].to_numpy(np.float64)) ** 2 for a, b in pairs)  # type: ignore[return-value]


def frame_period(df: pd.DataFrame) -> float:
    """Simulation period of the rows (``time_s / step``). Units: s"""
    require_columns(df, ["step", "time_s"], "the frame period")
    ok = df["step"].to_numpy() > 0
    if not ok.any():
        raise ValueError("no row has step > 0")
    return float(df["time_s"].to_numpy()[ok][0] / df["step"].to_numpy()[ok][0])


def horizon_steps(df: pd.DataFrame, horizons_s: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray]:
    """Steps of the requested horizons (default: every whole second up to the longest rollout).

    :return: ``(horizons_s, steps)`` arrays
    :raises ValueError: for a horizon that is not a whole number of steps or is beyond the rollouts
    """
    dt = frame_period(df)
    last = int(df["step"].max())
    if horizons_s is None:
        h = np.arange(1, int(np.floor(last * dt + 1e-9)) + 1, dtype=np.float64)
        if len(h) == 0:
            raise ValueError(f"the rollouts last {last * dt:g} s, shorter than the first whole-second horizon")
    else:
        h = np.asarray(horizons_s, dtype=np.float64).reshape(-1)
    steps = np.rint(h / dt).astype(np.int64)
    off = np.abs(steps * dt - h) > 1e-6
    if off.any():
        raise ValueError(f"horizon {h[off][0]} s is not a whole number of {dt} s steps")
    beyond = (steps < 1) | (steps > last)
    if beyond.any():
        raise ValueError(f"horizon {h[beyond][0]} s is outside the rollouts' steps 1..{last} ({last * dt:g} s)")
    return h, steps


#: Every rollout (DataFrame) metric by name: a read-only view of the registry.
METRICS: MetricClassView = MetricClassView("rollout")


def make_metric(name: str, **kwargs: Any) -> DataFrameMetric:
    """The registered metric of that name, built with ``kwargs``."""
    cls: type[DataFrameMetric] = get_metric_class(name, "rollout")
    return cls(**kwargs)


@register_metric
class RMSEMetric(DataFrameMetric):
    """RMSE of one quantity against the log at each horizon: the square root of the mean over all trajectories
    (rows at that step) of the squared error. True RMSE, not the mean absolute error of the original notebooks.

    :param quantity: ``"position"``, ``"lane_offset"`` or ``"speed"``
    :param horizons_s: horizons (default: every whole second up to the longest rollout). Units: s
    """

    name = "rmse"

    def __init__(self, quantity: str = "position", horizons_s: Sequence[float] | None = None) -> None:
        if quantity not in QUANTITY_COLUMNS:
            raise ValueError(f"unknown quantity {quantity!r}; known: {list(QUANTITY_COLUMNS)}")
        self.quantity = quantity
        self.horizons_s = horizons_s

    def compute(self, df: pd.DataFrame) -> pd.Series:
        """The RMSE at each horizon, over the trajectories that reach it.

        :return: RMSE indexed by ``horizon_s`` (m for position and lane offset, m/s for speed); NaN at a horizon
            that no trajectory reaches
        """
        h, steps = horizon_steps(df, self.horizons_s)
        sums, counts = _error_sums(df, self.quantity, int(steps.max()))
        with np.errstate(invalid="ignore", divide="ignore"):
            rmse = np.where(counts[steps] > 0, np.sqrt(sums[steps] / counts[steps]), np.nan)
        return pd.Series(rmse, index=pd.Index(h, name="horizon_s"), name=f"rmse_{self.quantity}")


def _error_sums(df: pd.DataFrame, quantity: str, last_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the finite squared errors of a quantity at each step, and how many there are.

    Rows at a step are the trajectories that reach it, so an instance that ends early (a shorter recording) counts
    only at the steps it has; a non-finite error (e.g. a row padded with NaN) is left out of both.

    :return: ``(sums, counts)``, each (max(last_step, steps in df) + 1,) indexed by step
    """
    err = squared_error(df, quantity)
    ok = np.isfinite(err)
    step = df["step"].to_numpy(np.int64)[ok]
    n = max(last_step, int(step.max(initial=0))) + 1
    return np.bincount(step, weights=err[ok], minlength=n), np.bincount(step, minlength=n)


@register_metric
class MeanRMSEMetric(DataFrameMetric):
    """Mean over the steps 1 .. horizon of the per-step RMSE of one quantity (Fig. 3 of the paper).

    :param quantity: ``"position"``, ``"lane_offset"`` or ``"speed"``
    """

    name = "mean_rmse"

    def __init__(self, quantity: str = "position") -> None:
        if quantity not in QUANTITY_COLUMNS:
            raise ValueError(f"unknown quantity {quantity!r}; known: {list(QUANTITY_COLUMNS)}")
        self.quantity = quantity

    def compute(self, df: pd.DataFrame) -> float:
        sums, counts = _error_sums(df, self.quantity, 0)
        present = counts > 0
        return float(np.sqrt(sums[present] / counts[present]).mean())


_RateMetric = RateMetric  # the name before the registry (private)


@register_metric
class CollisionRateMetric(RateMetric):
    """Fraction of steps on which a controlled vehicle's box overlaps another vehicle's."""

    name = "collision_rate"
    column = "is_colliding"


@register_metric
class OffroadRateMetric(RateMetric):
    """Offroad duration: fraction of steps with the vehicle centre more than 1 m past a road edge."""

    name = "offroad_rate"
    column = "is_offroad"


@register_metric
class HardBrakeRateMetric(RateMetric):
    """Fraction of steps with a longitudinal acceleration of -3 m/s² or less."""

    name = "hard_brake_rate"
    column = "hard_brake"


#: Acceleration magnitude above which a step counts as harsh (accelerating or braking). Units: m/s²
HARD_ACCEL_THRESHOLD = 3.0


@register_metric
class HardAccelRateMetric(RateMetric):
    """Fraction of steps with \\|accel\\| > 3 m/s² (harsh acceleration or braking), over the steps where the
    acceleration is defined."""

    name = "hard_accel_rate"
    column = "accel"

    def compute(self, df: pd.DataFrame) -> float:
        col = f"logged_{self.column}" if self.logged else self.column
        require_columns(df, [col], self.name)
        a = df[col].to_numpy(np.float64)
        ok = np.isfinite(a)
        return float(np.mean(np.abs(a[ok]) > HARD_ACCEL_THRESHOLD)) if ok.any() else float("nan")


#: The rates :class:`OverTimeMetric` reports per time bin, and the boolean column (or ``accel``) of each.
OVER_TIME_RATES: dict[str, str] = {**RATE_COLUMNS, "hard_accel_rate": "accel"}


@register_metric
class OverTimeMetric(DataFrameMetric):
    """Emergent rates and drift diagnostics per time bin of the rollout (the paper's Fig. 2 over time).

    Bin ``k`` (``time_s = k * bin_s``) holds the steps in ``((k - 1) bin_s, k bin_s]``; every value is over the rows
    of those steps, i.e. the trajectories that reach them, so an instance that ends early counts only in its bins.
    Columns, one row per bin (a tidy table):

    - ``method`` (from ``df.attrs``), ``time_s``, ``n_rows`` (vehicle steps), ``n_trajectories`` (trajectories with a
      row in the bin);
    - ``collision_rate``, ``offroad_rate``, ``hard_brake_rate``, ``hard_accel_rate`` (\\|accel\\| > 3 m/s²): fractions
      of the bin's vehicle steps, and ``expert_<rate>``, the same of the log on the same vehicles and steps;
    - ``speed_error_mean`` (model - log, signed: > 0 is too fast) and ``speed_error_rms``. Units: m/s;
    - ``speed_mean`` and ``logged_speed_mean``. Units: m/s;
    - ``position_error_rms`` and ``lane_offset_error_rms`` (lateral drift against the log). Units: m;
    - ``gap_to_leader_median`` and ``logged_gap_to_leader_median``, bumper-to-bumper distance to the vehicle ahead
      in the lane, model and log (over the rows that have a leader), and ``no_leader_frac``, the fraction of rows
      without one (only with a ``gap_to_leader`` column). Units: m

    :param bin_s: bin width, a whole number of steps. Units: s
    """

    name = "over_time"

    def __init__(self, bin_s: float = 1.0) -> None:
        if not bin_s > 0:
            raise ValueError(f"bin_s must be > 0, got {bin_s}")
        self.bin_s = float(bin_s)

    def compute(self, df: pd.DataFrame) -> pd.DataFrame:
        """:return: one row per time bin (columns in the class docstring)"""
        needed = ["rollout", "sample", "vehicle_index", "step", "time_s"]
        needed += [c for col in OVER_TIME_RATES.values() for c in (col, f"logged_{col}")]
        needed += [c for pair in QUANTITY_COLUMNS.values() for a, b in pair for c in (a, b)]
        require_columns(df, needed, "the rates over time")
        dt = frame_period(df)
        per_bin = round(self.bin_s / dt)
        if per_bin < 1 or abs(per_bin * dt - self.bin_s) > 1e-6:
            raise ValueError(f"bin_s={self.bin_s} s is not a whole number of {dt} s steps")
        step = df["step"].to_numpy(np.int64)
        if (step < 1).any():
            raise ValueError("rows with step < 1: the rates over time read rows of evaluate (steps 1 .. horizon)")
        b = (step - 1) // per_bin  # (num_rows,) bin index 0 ..
        n_bins = int(b.max()) + 1
        n_rows = np.bincount(b, minlength=n_bins)
        keep = n_rows > 0

        def mean(values: np.ndarray) -> np.ndarray:
            ok = np.isfinite(values)
            total = np.bincount(b[ok], weights=values[ok], minlength=n_bins)
            count = np.bincount(b[ok], minlength=n_bins)
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(count > 0, total / count, np.nan)

        traj = df.groupby(["rollout", "sample", "vehicle_index"], sort=False).ngroup().to_numpy(np.int64)
        pairs = np.unique(b * (int(traj.max()) + 1) + traj)
        out: dict[str, np.ndarray] = {
            "time_s": (np.arange(n_bins) + 1) * per_bin * dt,
            "n_rows": n_rows,
            "n_trajectories": np.bincount(pairs // (int(traj.max()) + 1), minlength=n_bins),
        }
        for prefix, tag in (("", ""), ("logged_", "expert_")):
            for rate, col in OVER_TIME_RATES.items():
                raw = df[prefix + col].to_numpy(np.float64)
                if col == "accel":  # |accel| > threshold where the acceleration is defined
                    raw = np.where(np.isfinite(raw), np.abs(raw) > HARD_ACCEL_THRESHOLD, np.nan)
                out[tag + rate] = mean(raw)
        speed_err = df["speed"].to_numpy(np.float64) - df["logged_speed"].to_numpy(np.float64)
        out["speed_error_mean"] = mean(speed_err)
        out["speed_error_rms"] = np.sqrt(mean(speed_err**2))
        out["speed_mean"] = mean(df["speed"].to_numpy(np.float64))
        out["logged_speed_mean"] = mean(df["logged_speed"].to_numpy(np.float64))
        out["position_error_rms"] = np.sqrt(mean(squared_error(df, "position")))
        out["lane_offset_error_rms"] = np.sqrt(mean(squared_error(df, "lane_offset")))
        if "gap_to_leader" in df.columns and "logged_gap_to_leader" in df.columns:
            for col in ("gap_to_leader", "logged_gap_to_leader"):
                gap = df[col].to_numpy(np.float64)
                has = np.isfinite(gap)
                median = pd.Series(gap[has]).groupby(b[has]).median()
                out[f"{col}_median"] = np.full(n_bins, np.nan)
                out[f"{col}_median"][median.index.to_numpy(np.int64)] = median.to_numpy()
            out["no_leader_frac"] = mean((~np.isfinite(df["gap_to_leader"].to_numpy(np.float64))).astype(np.float64))
        table = pd.DataFrame({k: v[keep] for k, v in out.items()})
        table.insert(0, "method", str((df.attrs.get("evaluation") or {}).get("method", "method")))
        return table.reset_index(drop=True)


# ----------------------------------------------------------------------------------------------------------------------
def rates_over_time(df: pd.DataFrame, bin_s: float = 1.0) -> pd.DataFrame:
    """Emergent rates and drift diagnostics per second of the rollout (the paper's Fig. 2 over time).

    :param df: rollout rows
    :param bin_s: bin width. Units: s
    :return: one row per bin; the columns of :class:`OverTimeMetric`
    """
    return OverTimeMetric(bin_s).compute(df)


def rmse_by_horizon(df: pd.DataFrame, horizons_s: Sequence[float] | None = None) -> pd.DataFrame:
    """RMSE of position, lane offset and speed at each horizon (Fig. 1).

    :param df: rollout rows
    :param horizons_s: horizons (default: every whole second up to the longest rollout). Units: s
    :return: indexed by ``horizon_s``; columns ``rmse_position``, ``rmse_lane_offset``, ``rmse_speed`` and
        ``n_trajectories``, the trajectories that reach the horizon (rows at that step with a finite position error):
        with instances of several lengths it falls with the horizon
    """
    out = pd.concat([RMSEMetric(q, horizons_s).compute(df) for q in QUANTITIES], axis=1)
    _, steps = horizon_steps(df, horizons_s)
    out["n_trajectories"] = _error_sums(df, "position", int(steps.max()))[1][steps]
    return out


def mean_rmse(df: pd.DataFrame) -> dict[str, float]:
    """Mean RMSE over the episode of every quantity.

    :return: ``{"rmse_position": ..., "rmse_lane_offset": ..., "rmse_speed": ...}``
    """
    return {f"rmse_{q}": MeanRMSEMetric(q).compute(df) for q in QUANTITIES}


def emergent_rates(df: pd.DataFrame, logged: bool = False) -> dict[str, float]:
    """Collision, offroad and hard-brake rates (Fig. 2).

    :param df: rollout rows
    :param logged: the rates of the log on the same rows (the expert) instead of the simulated ones
    :return: ``{"collision_rate": ..., "offroad_rate": ..., "hard_brake_rate": ...}``
    """
    return {name: make_metric(name, logged=logged).compute(df) for name in RATE_COLUMNS}


def summary_scalars(df: pd.DataFrame, logged: bool = False) -> dict[str, float]:
    """Every metric registered with ``summary=True`` (the emergent rates, and any added since), in registration order.

    :param df: rollout rows
    :param logged: the values of the log on the same rows instead; metrics that have no logged form are left out
    :return: name -> value
    """
    out: dict[str, float] = {}
    for name in summary_metric_names():
        cls = get_metric_class(name, "rollout")
        if not logged:
            out[name] = float(cls().compute(df))
        elif getattr(cls, "has_logged", False):
            out[name] = float(cls(logged=True).compute(df))
    return out


def logger_summary(df: pd.DataFrame, horizons_s: Sequence[float] = (1, 2, 3, 4, 5)) -> dict[str, float]:
    """The ``eval/...`` logger keys (``eval/rmse_pos_1s``, ``eval/collision_rate``, ...).

    :param df: rollout rows
    :param horizons_s: horizons to report; those beyond the rollouts are left out
    :return: key -> value, ready for ``logger.record``; every summary metric of the registry is ``eval/<name>``
    """
    last = int(df["step"].max()) * frame_period(df)
    keep = [h for h in horizons_s if h <= last + 1e-9]
    out: dict[str, float] = {}
    if keep:
        table = rmse_by_horizon(df, keep)
        short = {"position": "pos", "lane_offset": "lane_offset", "speed": "speed"}
        for q in QUANTITIES:
            for h, v in zip(table.index.to_numpy(dtype=float), table[f"rmse_{q}"].to_numpy(), strict=True):
                out[f"eval/rmse_{short[q]}_{h:g}s"] = float(v)
    out.update({f"eval/{k}": v for k, v in summary_scalars(df).items()})
    out["eval/mean_ep_length"] = float(df.groupby(["rollout", "sample", "vehicle_index"])["step"].max().mean())
    return out


def rmse_vs_n_controlled(
    model_or_driver: Any,
    scenes: Sequence[Scene] | None,
    n_controlled_values: Sequence[NControlled] = (1, 5, 10, 20, "all"),
    evaluate_fn: Callable[..., pd.DataFrame] | None = None,
    **evaluate_kwargs: Any,
) -> pd.DataFrame:
    """Mean RMSE over the episode as a function of the number of controlled vehicles (Fig. 3); the others replay.

    Every count is evaluated with the same seed and settings; the simulator is built once.

    :param model_or_driver: the method
    :param scenes: the recordings (or None with ``simulator=`` in ``evaluate_kwargs``)
    :param n_controlled_values: counts to sweep (ints or ``"all"``)
    :param evaluate_fn: the evaluation function (default :func:`~sb3_psgail.evaluation.rollout.evaluate`)
    :param evaluate_kwargs: passed to it (``n_rollouts``, ``horizon``, ``seed``, ...)
    :return: one row per count: ``n_controlled`` (the label, a string), ``mean_n_controlled`` (vehicles controlled
        per instance, on average), ``rmse_position``, ``rmse_lane_offset``, ``rmse_speed``, ``n_rows``
    """
    from sb3_psgail.common.observation_config import model_observation_config
    from sb3_psgail.evaluation.drivers import as_driver
    from sb3_psgail.evaluation.rollout import evaluate
    from sb3_psgail.sim.simulator import Simulator

    if len(n_controlled_values) == 0:
        raise ValueError("n_controlled_values is empty")
    run = evaluate_fn or evaluate
    kwargs = dict(evaluate_kwargs)
    if kwargs.get("simulator") is None:
        if scenes is None:
            raise ValueError("rmse_vs_n_controlled needs scenes or simulator=")
        kwargs["simulator"] = Simulator(
            scenes,
            kwargs.pop("dynamics_config", None),
            kwargs.pop("observation_config", None) or model_observation_config(model_or_driver),
            kwargs.pop("metrics_config", None),
        )
    driver = as_driver(model_or_driver, deterministic=kwargs.get("deterministic", True))
    rows = []
    for n in n_controlled_values:  # one evaluation per count
        df = run(driver, None, n_controlled=n, **kwargs)
        per_instance = df.groupby("rollout")["n_controlled"].first()
        rows.append(
            {"n_controlled": str(n), "mean_n_controlled": float(per_instance.mean()), **mean_rmse(df), "n_rows": len(df)}
        )
    return pd.DataFrame(rows)
