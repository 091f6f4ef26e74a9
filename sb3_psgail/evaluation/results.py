"""Evaluation results: the summary of one method's rollouts, saved as JSON and CSV with its provenance.

A folder written by :func:`save_results` holds

- ``results.json``: every method's summary, its evaluation configuration, seed, data files and the package version,
  and where it was computed (:func:`~sb3_psgail.evaluation.provenance.provenance`: CPU, library builds, threads,
  kernel path);
- ``rmse_by_horizon.csv``, ``rates.csv``, ``realism.csv``, ``rmse_vs_n_controlled.csv``, ``over_time.csv``: the same
  numbers as flat tables, one row per method (and horizon / count / second of the rollout), for spreadsheets and
  papers.

:func:`load_results` reads the folder back, and the figures (:mod:`sb3_psgail.evaluation.plots`) are drawn from it.
The rollout rows themselves can be kept with :func:`save_rollouts` (CSV plus a JSON sidecar of the configuration and
the provenance).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_psgail._version import __version__
from sb3_psgail.common.files import atomic_write_text, partial_path
from sb3_psgail.evaluation.metrics import mean_rmse, rates_over_time, rmse_by_horizon, summary_scalars
from sb3_psgail.evaluation.provenance import provenance
from sb3_psgail.evaluation.realism import RealismConfig, realism_scores

RESULTS_FILE = "results.json"


@dataclass
class EvaluationResult:
    """The summary of one method's evaluation.

    :param method: the method's name
    :param rmse_by_horizon: indexed by ``horizon_s``; ``rmse_position``, ``rmse_lane_offset``, ``rmse_speed``,
        ``n_trajectories``
    :param rates: ``collision_rate``, ``offroad_rate``, ``hard_brake_rate`` of the simulated vehicles, then every
        other summary metric of the registry (:func:`~sb3_psgail.evaluation.metrics.summary_scalars`)
    :param expert_rates: the same of the log on the same instances (the metrics that have a logged form)
    :param mean_rmse: mean RMSE over the episode of each quantity
    :param realism: realism scores (feature scores, group scores, ``meta_metric``), or None
    :param rmse_vs_n_controlled: the Fig. 3 sweep (see :func:`~sb3_psgail.evaluation.metrics.rmse_vs_n_controlled`),
        or None
    :param over_time: emergent rates and drift diagnostics per second of the rollout
        (:func:`~sb3_psgail.evaluation.metrics.rates_over_time`), or None
    :param config: how the rollouts were made: ``evaluate``'s settings, seed, data files, package version
    """

    method: str
    rmse_by_horizon: pd.DataFrame
    rates: dict[str, float]
    expert_rates: dict[str, float]
    mean_rmse: dict[str, float]
    realism: dict[str, float] | None = None
    rmse_vs_n_controlled: pd.DataFrame | None = None
    config: dict[str, Any] = field(default_factory=dict)
    over_time: pd.DataFrame | None = None

    @property
    def seed(self) -> Any:
        return self.config.get("seed")

    @property
    def data_files(self) -> list[str]:
        return list(self.config.get("data_files", []))

    @property
    def version(self) -> str:
        return str(self.config.get("version", ""))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        table = self.rmse_by_horizon.reset_index()
        return _plain(
            {
                "method": self.method,
                "config": self.config,
                "rmse_by_horizon": table.to_dict(orient="list"),
                "rates": self.rates,
                "expert_rates": self.expert_rates,
                "mean_rmse": self.mean_rmse,
                "realism": self.realism,
                "rmse_vs_n_controlled": None
                if self.rmse_vs_n_controlled is None
                else self.rmse_vs_n_controlled.to_dict(orient="list"),
                "over_time": None if self.over_time is None else self.over_time.to_dict(orient="list"),
            }
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EvaluationResult:
        """Inverse of :meth:`to_dict`."""
        try:
            table = pd.DataFrame(data["rmse_by_horizon"]).set_index("horizon_s")
            sweep = data.get("rmse_vs_n_controlled")
            over_time = data.get("over_time")  # absent from results written before it existed
            return cls(
                method=str(data["method"]),
                rmse_by_horizon=table,
                rates={k: float(v) for k, v in data["rates"].items()},
                expert_rates={k: float(v) for k, v in data["expert_rates"].items()},
                mean_rmse={k: float(v) for k, v in data["mean_rmse"].items()},
                realism=None if data.get("realism") is None else {k: float(v) for k, v in data["realism"].items()},
                rmse_vs_n_controlled=None if sweep is None else pd.DataFrame(sweep),
                config=dict(data.get("config") or {}),
                over_time=None if over_time is None else pd.DataFrame(over_time).astype({"time_s": float}),
            )
        except KeyError as err:
            raise ValueError(f"evaluation result for {data.get('method', '?')!r} lacks the field {err}") from err


def summarize(
    df: pd.DataFrame,
    method: str | None = None,
    *,
    horizons_s: Sequence[float] | None = None,
    realism: bool | RealismConfig = True,
    rmse_vs_n_controlled: pd.DataFrame | None = None,
    extra_config: dict[str, Any] | None = None,
    over_time: bool = True,
) -> EvaluationResult:
    """Summarise the rows of one ``evaluate`` call.

    :param df: rollout rows (its ``attrs["evaluation"]`` gives the configuration)
    :param method: name (default: the one ``evaluate`` recorded)
    :param horizons_s: RMSE horizons (default: every whole second of the rollouts). Units: s
    :param realism: compute the realism score (True: default configuration; or a :class:`RealismConfig`)
    :param rmse_vs_n_controlled: a Fig. 3 sweep of the same method to attach
    :param extra_config: more provenance to record (model path, training run, ...)
    :param over_time: also compute the rates and diagnostics per second of the rollout
    :return: the summary
    """
    config = dict(df.attrs.get("evaluation") or {})
    config.setdefault("version", __version__)
    if extra_config:
        config.update(extra_config)
    name = method or str(config.get("method") or "method")
    config["method"] = name
    score = None
    if realism is not False:
        cfg = realism if isinstance(realism, RealismConfig) else None
        scores = realism_scores(df, cfg)
        score = {str(k): float(v) for k, v in zip(scores.index, scores.to_numpy(), strict=True)}
    return EvaluationResult(
        method=name,
        rmse_by_horizon=rmse_by_horizon(df, horizons_s),
        rates=summary_scalars(df),
        expert_rates=summary_scalars(df, logged=True),
        mean_rmse=mean_rmse(df),
        realism=score,
        rmse_vs_n_controlled=rmse_vs_n_controlled,
        config=config,
        over_time=rates_over_time(df).assign(method=name) if over_time else None,
    )


def _plain(value: Any) -> Any:
    """Numpy scalars and arrays, tuples and paths turned into JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float) and not np.isfinite(value):
        return None if np.isnan(value) else str(value)
    return value


def save_results(results: EvaluationResult | Sequence[EvaluationResult], folder: str | os.PathLike) -> dict[str, Path]:
    """Write summaries to a folder (created if needed), overwriting earlier files of the same names, each atomically.

    :param results: one summary or several (method names must be unique)
    :param folder: target folder
    :return: name -> path of every file written
    """
    items = [results] if isinstance(results, EvaluationResult) else list(results)
    if not items:
        raise ValueError("no results to save")
    names = [r.method for r in items]
    if len(set(names)) != len(names):
        raise ValueError(f"method names must be unique to save results together, got {names}")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    payload = {"sb3_psgail_version": __version__, "provenance": provenance(), "results": [r.to_dict() for r in items]}
    paths["json"] = out / RESULTS_FILE
    atomic_write_text(paths["json"], json.dumps(payload, indent=2, allow_nan=False))
    rmse = pd.concat([r.rmse_by_horizon.reset_index().assign(method=r.method) for r in items], ignore_index=True)
    paths["rmse_by_horizon"] = _write_csv(rmse, out / "rmse_by_horizon.csv")
    rates = pd.DataFrame(
        [
            {"method": r.method, **r.rates, **{f"expert_{k}": v for k, v in r.expert_rates.items()}, **r.mean_rmse}
            for r in items
        ]
    )
    paths["rates"] = _write_csv(rates, out / "rates.csv")
    with_realism = [r for r in items if r.realism is not None]
    if with_realism:
        realism = pd.DataFrame([{"method": r.method, **(r.realism or {})} for r in with_realism])
        paths["realism"] = _write_csv(realism, out / "realism.csv")
    sweeps = [r.rmse_vs_n_controlled.assign(method=r.method) for r in items if r.rmse_vs_n_controlled is not None]
    if sweeps:
        paths["rmse_vs_n_controlled"] = _write_csv(pd.concat(sweeps, ignore_index=True), out / "rmse_vs_n_controlled.csv")
    over = [r.over_time.assign(method=r.method) for r in items if r.over_time is not None]
    if over:
        paths["over_time"] = _write_csv(pd.concat(over, ignore_index=True), out / "over_time.csv")
    return paths


def _write_csv(df: pd.DataFrame, path: Path) -> Path:
    cols = ["method", *[c for c in df.columns if c != "method"]]
    tmp = partial_path(path)
    try:
        df[cols].to_csv(tmp, index=False)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_results(folder: str | os.PathLike) -> list[EvaluationResult]:
    """Read the summaries of a folder written by :func:`save_results`.

    :param folder: the folder (or its ``results.json``)
    :return: the summaries, in the order they were saved
    """
    path = Path(folder)
    if path.is_dir():
        path = path / RESULTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no {RESULTS_FILE} at {path}")
    try:
        payload = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err
    if not isinstance(payload, dict) or "results" not in payload:
        raise ValueError(f"{path} has no 'results' list (not written by save_results?)")
    return [EvaluationResult.from_dict(r) for r in payload["results"]]


def save_rollouts(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Write rollout rows as CSV, with ``df.attrs`` (configuration, seed, data files, version) in a JSON sidecar.

    :param df: rows from ``evaluate``
    :param path: CSV path; the sidecar is the same path with ``.json``
    :return: the CSV path
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(target, index=False)
    target.with_suffix(".json").write_text(json.dumps(_plain({**df.attrs, "provenance": provenance()}), indent=2))
    return target


def load_rollouts(path: str | os.PathLike) -> pd.DataFrame:
    """Read rows written by :func:`save_rollouts` (with their ``attrs`` when the sidecar is there)."""
    target = Path(path)
    df = pd.read_csv(target)
    side = target.with_suffix(".json")
    if side.is_file():
        df.attrs.update(json.loads(side.read_text()))
    return df
