"""The paper's figures from saved results (matplotlib, Agg canvas, PNG).

- Fig. 1 :func:`plot_rmse_vs_horizon`: RMSE of position, lane offset and speed against the horizon, one line per method.
- Fig. 2 :func:`plot_emergent_rates`: collision, offroad and hard-brake rates per method in %, with the expert (the log);
  a rate of 0 is marked on the axis.
- Fig. 3 :func:`plot_rmse_vs_n_controlled`: mean RMSE over the episode against the number of controlled vehicles.
- Fig. 2 over time :func:`plot_rates_over_time`: the emergent rates (in %) and the drift diagnostics (speed error,
  gap to the leader, lane-offset error) per second of the rollout, one line per method.
- Fig. 3 at one horizon :func:`plot_n_controlled_sweep`: RMSE and rates at the horizon against 1 / 10 / 50 / 100
  controlled vehicles (:func:`~sb3_psgail.evaluation.long_horizon.n_controlled_sweep`), baselines included.

Every function takes summaries (:class:`~sb3_psgail.evaluation.results.EvaluationResult`) or a results folder, and
draws on its own ``Figure`` with the Agg canvas, so no pyplot state or display backend is touched.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from sb3_psgail.extras import require
from sb3_psgail.evaluation.results import EvaluationResult, load_results

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

Results = Sequence[EvaluationResult] | EvaluationResult | str | os.PathLike

#: Axis labels of the RMSE quantities.
_QUANTITY_LABELS = {
    "position": "position RMSE [m]",
    "lane_offset": "lane offset RMSE [m]",
    "speed": "speed RMSE [m/s]",
}
_RATE_LABELS = {"collision_rate": "collision", "offroad_rate": "offroad", "hard_brake_rate": "hard brake"}
EXPERT_METHOD = "logged_replay"
#: One colour per known method in every figure (matched case-insensitively); other methods take the unused colours of
#: :data:`_FREE_COLOURS` in the order they first appear.
METHOD_COLOURS: dict[str, str] = {
    "psgail": "#1f77b4",
    "gail": "#ff7f0e",
    "constant_velocity": "#2ca02c",
    "idm_mobil": "#9467bd",
    "random": "#8c564b",
    EXPERT_METHOD: "#444444",
}
_FREE_COLOURS = ("#d62728", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f", "#aec7e8", "#ffbb78", "#98df8a")


def method_colours(methods: Sequence[str]) -> dict[str, str]:
    """The colour of each method: fixed for the known ones, the next free one for the others.

    Every figure of :func:`plot_all` draws from one such mapping, so a method keeps its colour across the figures even
    when one figure skips a method (Fig. 3 without a sweep) or adds a series (Fig. 2's expert).

    :param methods: method names in order of appearance (duplicates are ignored)
    :return: name -> matplotlib colour
    """
    colours: dict[str, str] = {}
    free = list(_FREE_COLOURS)
    for m in methods:
        if m in colours:
            continue
        known = METHOD_COLOURS.get(m.lower())
        colours[m] = known if known is not None else free.pop(0) if free else "#000000"
    return colours


def _results(results: Results) -> list[EvaluationResult]:
    if isinstance(results, EvaluationResult):
        return [results]
    if isinstance(results, (str, os.PathLike)):
        return load_results(results)
    items = list(results)
    if not items:
        raise ValueError("no results to plot")
    return items


def _figure(ncols: int, width: float, height: float, nrows: int = 1) -> tuple[Figure, list[Axes]]:
    require("matplotlib", "plotting figures")
    # the object-oriented API with an explicit Agg canvas: safe in threads and headless runs
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(nrows * ncols)]
    return fig, axes


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"figures are written as PNG; got {target.name!r}")
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target)
    return target


def plot_rmse_vs_horizon(results: Results, path: str | os.PathLike, colours: dict[str, str] | None = None) -> Path:
    """Fig. 1: RMSE against the horizon, one panel per quantity, one line per method.

    :param results: summaries or a results folder
    :param path: PNG to write
    :param colours: method -> colour (default :func:`method_colours` of the results)
    :return: the path
    """
    items = _results(results)
    colours = method_colours([r.method for r in items]) if colours is None else colours
    fig, axes = _figure(3, 12.0, 3.6)
    for ax, q in zip(axes, _QUANTITY_LABELS, strict=True):
        for r in items:
            t = r.rmse_by_horizon
            ax.plot(
                t.index.to_numpy(dtype=float), t[f"rmse_{q}"].to_numpy(), marker="o", markersize=3, label=r.method,
                color=colours.get(r.method),
            )  # fmt: skip
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel(_QUANTITY_LABELS[q])
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("RMSE against the log")
    return _save(fig, path)


def plot_emergent_rates(
    results: Results, path: str | os.PathLike, include_expert: bool = True, colours: dict[str, str] | None = None
) -> Path:
    """Fig. 2: emergent rates per method, grouped by metric, with the expert.

    The expert is the method named ``"logged_replay"`` when present, else the log's rates on the first result's
    instances (``expert_rates``).

    :param results: summaries or a results folder
    :param path: PNG to write
    :param include_expert: add the expert's bars
    :param colours: method -> colour (default :func:`method_colours` of the results)
    :return: the path
    """
    items = _results(results)
    colours = method_colours([r.method for r in items]) if colours is None else colours
    expert_colour = METHOD_COLOURS[EXPERT_METHOD]
    series: list[tuple[str, dict[str, float], str | None]] = []
    has_replay = any(r.method == EXPERT_METHOD for r in items)
    if include_expert and not has_replay:
        series.append(("expert (log)", items[0].expert_rates, expert_colour))
    for r in items:
        label = "expert (logged replay)" if r.method == EXPERT_METHOD else r.method
        series.append((label, r.rates, colours.get(r.method)))
    fig, axes = _figure(1, 7.5, 3.8)
    ax = axes[0]
    metrics = list(_RATE_LABELS)
    x = np.arange(len(metrics))
    width = 0.8 / len(series)
    for i, (label, rates, colour) in enumerate(series):
        values = np.array([100.0 * rates.get(m, np.nan) for m in metrics])  # in %, as the command line prints them
        xs = x + (i - (len(series) - 1) / 2) * width
        bars = ax.bar(xs, values, width, label=label, color=colour)
        ax.bar_label(bars, fmt="%.2f", fontsize=6, padding=1)
        zero = values == 0
        if zero.any():  # a zero rate has no bar: a marker on the axis shows it was measured
            ax.plot(xs[zero], values[zero], marker="o", linestyle="none", markersize=4, color=colour, clip_on=False)
    ax.set_xticks(x, [_RATE_LABELS[m] for m in metrics])
    ax.set_ylabel("% of controlled-vehicle steps")
    ax.set_ylim(bottom=0)
    ax.set_title("Emergent behaviour")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_rmse_vs_n_controlled(results: Results, path: str | os.PathLike, colours: dict[str, str] | None = None) -> Path:
    """Fig. 3: mean RMSE over the episode against the number of controlled vehicles, one line per method.

    :param results: summaries (those without a sweep are skipped) or a results folder
    :param path: PNG to write
    :param colours: method -> colour (default :func:`method_colours` of all the results, skipped ones included)
    :return: the path
    :raises ValueError: when no result holds a sweep
    """
    every = _results(results)
    colours = method_colours([r.method for r in every]) if colours is None else colours
    items = [r for r in every if r.rmse_vs_n_controlled is not None]
    if not items:
        raise ValueError("no result holds an rmse_vs_n_controlled sweep")
    fig, axes = _figure(3, 12.0, 3.6)
    labels: list[str] = []
    for r in items:  # the union of the counts, in first-seen order, gives the categorical x axis
        assert r.rmse_vs_n_controlled is not None
        for n in r.rmse_vs_n_controlled["n_controlled"].astype(str):
            if n not in labels:
                labels.append(n)
    pos = {n: i for i, n in enumerate(labels)}
    for ax, q in zip(axes, _QUANTITY_LABELS, strict=True):
        for r in items:
            sweep = r.rmse_vs_n_controlled
            assert sweep is not None
            xs = [pos[n] for n in sweep["n_controlled"].astype(str)]
            ax.plot(xs, sweep[f"rmse_{q}"].to_numpy(), marker="o", markersize=4, label=r.method, color=colours.get(r.method))
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel("controlled vehicles per scene")
        ax.set_ylabel("mean " + _QUANTITY_LABELS[q])
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Mean RMSE over the episode against the number of controlled vehicles")
    return _save(fig, path)


#: Panels of :func:`plot_rates_over_time`: (column, y label, scale, the log's column or None).
_OVER_TIME_PANELS: tuple[tuple[str, str, float, str | None], ...] = (
    ("collision_rate", "colliding [% of vehicle steps]", 100.0, "expert_collision_rate"),
    ("offroad_rate", "off road [%]", 100.0, "expert_offroad_rate"),
    ("hard_brake_rate", "hard brake [%]", 100.0, "expert_hard_brake_rate"),
    ("hard_accel_rate", "|accel| > 3 m/s² [%]", 100.0, "expert_hard_accel_rate"),
    ("speed_error_mean", "mean speed error, model - log [m/s]", 1.0, None),
    ("gap_to_leader_median", "median gap to the leader [m]", 1.0, "logged_gap_to_leader_median"),
    ("lane_offset_error_rms", "lane offset error RMS [m]", 1.0, None),
    ("position_error_rms", "position error RMS [m]", 1.0, None),
)


def plot_rates_over_time(
    tables: Results | pd.DataFrame | Sequence[pd.DataFrame],
    path: str | os.PathLike,
    colours: dict[str, str] | None = None,
    title: str = "Emergent behaviour over the rollout",
) -> Path:
    """Fig. 2 over time: rates in % and drift diagnostics per second of the rollout, one line per method.

    Every point carries a marker, so a rate of exactly 0 stays visible on the axis; the log's own rates and gaps (on
    the first method's vehicles) are drawn dashed in grey.

    :param tables: tables of :func:`~sb3_psgail.evaluation.metrics.rates_over_time` (one per method, or one with
        several methods), or summaries / a results folder whose results hold ``over_time``
    :param path: PNG to write
    :param colours: method -> colour (default :func:`method_colours` of the methods)
    :param title: the figure's title
    :return: the path
    :raises ValueError: when there is no table
    """
    if isinstance(tables, pd.DataFrame):
        frames = [tables]
    elif isinstance(tables, (str, os.PathLike, EvaluationResult)) or (
        isinstance(tables, Sequence) and tables and isinstance(tables[0], EvaluationResult)
    ):
        frames = [r.over_time.assign(method=r.method) for r in _results(tables) if r.over_time is not None]  # type: ignore[arg-type]
    else:
        frames = list(tables)  # type: ignore[arg-type]
    if not frames:
        raise ValueError("no rates-over-time table to plot (summaries computed with over_time=False?)")
    data = pd.concat(frames, ignore_index=True)
    methods = list(dict.fromkeys(data["method"].astype(str)))
    colours = method_colours(methods) if colours is None else colours
    panels = [p for p in _OVER_TIME_PANELS if p[0] in data.columns]
    ncols, nrows = 4, -(-len(panels) // 4)
    fig, every = _figure(ncols, 15.0, 3.3 * nrows, nrows)
    for ax in every[len(panels) :]:
        ax.set_visible(False)
    axes = every[: len(panels)]
    first = data[data["method"].astype(str) == methods[0]]
    for ax, (col, label, scale, logged) in zip(axes, panels, strict=True):
        for m in methods:
            t = data[data["method"].astype(str) == m]
            ax.plot(
                t["time_s"].to_numpy(float), t[col].to_numpy(float) * scale, marker="o", markersize=3, label=m,
                color=colours.get(m), clip_on=False,
            )  # fmt: skip
        if logged is not None and logged in first.columns:
            ax.plot(
                first["time_s"].to_numpy(float), first[logged].to_numpy(float) * scale, linestyle="--", marker=".",
                markersize=3, color=METHOD_COLOURS[EXPERT_METHOD], label="log", clip_on=False,
            )  # fmt: skip
        if col == "speed_error_mean":
            ax.axhline(0.0, color="black", linewidth=0.6)
        else:
            ax.set_ylim(bottom=0)
        ax.set_xlabel("time into the rollout [s]")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


#: Panels of :func:`plot_n_controlled_sweep`: (column prefix, y label, scale).
_SWEEP_PANELS: tuple[tuple[str, str, float], ...] = (
    ("rmse_position_", "position RMSE at {h} [m]", 1.0),
    ("rmse_speed_", "speed RMSE at {h} [m/s]", 1.0),
    ("collision_rate", "colliding [% of steps]", 100.0),
    ("offroad_rate", "off road [%]", 100.0),
    ("hard_brake_rate", "hard brake [%]", 100.0),
    ("hard_accel_rate", "|accel| > 3 m/s² [%]", 100.0),
)


def plot_n_controlled_sweep(
    sweeps: pd.DataFrame | Sequence[pd.DataFrame],
    path: str | os.PathLike,
    colours: dict[str, str] | None = None,
    title: str = "RMSE and rates against the number of controlled vehicles",
) -> Path:
    """Fig. 3 at one horizon: RMSE and rates (in %) against the number of controlled vehicles, one line per method.

    :param sweeps: tables of :func:`~sb3_psgail.evaluation.long_horizon.n_controlled_sweep`, one per method (or
        concatenated), baselines included
    :param path: PNG to write
    :param colours: method -> colour (default :func:`method_colours` of the methods)
    :param title: the figure's title
    :return: the path
    """
    data = pd.concat([sweeps] if isinstance(sweeps, pd.DataFrame) else list(sweeps), ignore_index=True)
    if data.empty:
        raise ValueError("no sweep to plot")
    methods = list(dict.fromkeys(data["method"].astype(str)))
    colours = method_colours(methods) if colours is None else colours
    labels = list(dict.fromkeys(data["n_controlled"].astype(str)))
    pos = {n: i for i, n in enumerate(labels)}
    fig, axes = _figure(3, 13.0, 6.4, 2)
    for ax, (prefix, label, scale) in zip(axes, _SWEEP_PANELS, strict=True):
        cols = [c for c in data.columns if c.startswith(prefix) and (c == prefix or c.endswith("s"))]
        if not cols:
            ax.set_visible(False)
            continue
        col = cols[0]
        for m in methods:
            t = data[data["method"].astype(str) == m]
            xs = [pos[n] for n in t["n_controlled"].astype(str)]
            ax.plot(
                xs, t[col].to_numpy(float) * scale, marker="o", markersize=4, label=m, color=colours.get(m),
                clip_on=False,
            )  # fmt: skip
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel("controlled vehicles per scene")
        ax.set_ylabel(label.format(h=col[len(prefix) :] if col != prefix else ""), fontsize=8)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_all(results: Results, folder: str | os.PathLike) -> dict[str, Path]:
    """Every figure the results support, as ``fig1_rmse_vs_horizon.png`` and so on in ``folder``.

    :return: figure name -> path
    """
    items = _results(results)
    colours = method_colours([r.method for r in items])  # one mapping: a method has one colour in all figures
    out = Path(folder)
    paths = {
        "fig1": plot_rmse_vs_horizon(items, out / "fig1_rmse_vs_horizon.png", colours),
        "fig2": plot_emergent_rates(items, out / "fig2_emergent_rates.png", colours=colours),
    }
    if any(r.rmse_vs_n_controlled is not None for r in items):
        paths["fig3"] = plot_rmse_vs_n_controlled(items, out / "fig3_rmse_vs_n_controlled.png", colours)
    if any(r.over_time is not None for r in items):
        paths["fig2_over_time"] = plot_rates_over_time(items, out / "fig2_over_time.png", colours)
    return paths
