"""Evaluation against the log: rollouts of any method, the paper's metrics, a realism score, results, figures, video.

``evaluate(model_or_driver, scenes, ...)`` returns one DataFrame row per controlled vehicle per step; every metric is
computed from it. Baselines (logged replay, constant velocity, IDM + MOBIL, random) share the :class:`Driver`
interface with trained models.
"""

from sb3_psgail.evaluation.baselines import (
    BASELINES,
    ConstantVelocityDriver,
    IDMDriver,
    IDMParams,
    LoggedReplayDriver,
    RandomDriver,
)
from sb3_psgail.evaluation.callbacks import BestCheckpointCallback, ValidationEvalCallback
from sb3_psgail.evaluation.drivers import Driver, PolicyDriver, as_driver
from sb3_psgail.evaluation.long_horizon import car_following_summary, evaluate_car_following, n_controlled_sweep
from sb3_psgail.evaluation.metrics import (
    METRICS,
    CollisionRateMetric,
    HardAccelRateMetric,
    HardBrakeRateMetric,
    MeanRMSEMetric,
    OffroadRateMetric,
    OverTimeMetric,
    RMSEMetric,
    emergent_rates,
    logger_summary,
    make_metric,
    mean_rmse,
    rates_over_time,
    rmse_by_horizon,
    rmse_vs_n_controlled,
    summary_scalars,
)
from sb3_psgail.evaluation.plots import (
    plot_all,
    plot_emergent_rates,
    plot_n_controlled_sweep,
    plot_rates_over_time,
    plot_rmse_vs_horizon,
    plot_rmse_vs_n_controlled,
)
from sb3_psgail.evaluation.realism import RealismConfig, RealismFeature, RealismMetric, realism_likelihoods, realism_scores
from sb3_psgail.evaluation.results import EvaluationResult, load_results, load_rollouts, save_results, save_rollouts, summarize
from sb3_psgail.evaluation.log_table import ROLLOUT_METRICS
from sb3_psgail.evaluation.rollout import evaluate, sample_instances
from sb3_psgail.sim.metric_registry import DataFrameMetric, RateMetric, register_metric, unregister_metric
from sb3_psgail.visualization.rollout_view import render_rollout, render_rollout_video, write_video

__all__ = [
    "BASELINES",
    "METRICS",
    "ROLLOUT_METRICS",
    "BestCheckpointCallback",
    "CollisionRateMetric",
    "ConstantVelocityDriver",
    "DataFrameMetric",
    "Driver",
    "EvaluationResult",
    "HardAccelRateMetric",
    "HardBrakeRateMetric",
    "IDMDriver",
    "IDMParams",
    "LoggedReplayDriver",
    "MeanRMSEMetric",
    "OffroadRateMetric",
    "OverTimeMetric",
    "PolicyDriver",
    "RMSEMetric",
    "RandomDriver",
    "RateMetric",
    "RealismConfig",
    "RealismFeature",
    "RealismMetric",
    "ValidationEvalCallback",
    "as_driver",
    "car_following_summary",
    "emergent_rates",
    "evaluate",
    "evaluate_car_following",
    "load_results",
    "load_rollouts",
    "logger_summary",
    "make_metric",
    "mean_rmse",
    "n_controlled_sweep",
    "plot_all",
    "plot_emergent_rates",
    "plot_n_controlled_sweep",
    "plot_rates_over_time",
    "plot_rmse_vs_horizon",
    "plot_rmse_vs_n_controlled",
    "rates_over_time",
    "realism_likelihoods",
    "realism_scores",
    "register_metric",
    "render_rollout",
    "render_rollout_video",
    "rmse_by_horizon",
    "rmse_vs_n_controlled",
    "sample_instances",
    "save_results",
    "save_rollouts",
    "summarize",
    "summary_scalars",
    "unregister_metric",
    "write_video",
]
