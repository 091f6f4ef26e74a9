"""How good is the model: one evaluation of a method and the baselines on the same instances, printed as a table.

``sb3-psgail train`` ends with it (on scenes held back from training) and ``sb3-psgail evaluate`` prints it. The
table has one row per method: position RMSE against the log at whole-second horizons (m), then the collision,
offroad and hard-brake rates (% of controlled-vehicle steps), and the realism meta-metric when it was computed.
Below it, one line per baseline says whether the model beats it, judged by the position RMSE at the longest horizon.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sb3_psgail.evaluation.results import EvaluationResult

#: the baselines a model is compared with (names in :data:`~sb3_psgail.evaluation.BASELINES`)
COMPARISON_BASELINES: tuple[str, ...] = ("constant_velocity", "idm_mobil")
#: how the built-in methods are named in the table
LABELS: dict[str, str] = {
    "constant_velocity": "constant velocity",
    "idm_mobil": "IDM + MOBIL",
    "logged_replay": "logged replay",
    "random": "random",
}
#: rate columns of the table: (key of EvaluationResult.rates, header)
RATE_HEADERS: tuple[tuple[str, str], ...] = (
    ("collision_rate", "collision [%]"),
    ("offroad_rate", "offroad [%]"),
    ("hard_brake_rate", "hard brake [%]"),
)
#: most whole-second horizons shown before the table keeps only 1 .. 5 s and the last one
MAX_HORIZON_COLUMNS = 6


def label(method: str) -> str:
    """The name a method is shown under."""
    return LABELS.get(method, method)


def table_horizons(result: EvaluationResult) -> list[float]:
    """The horizons shown: every whole second up to 5 s, and the longest one. Units: s

    :param result: a summary
    :return: horizons present in ``result.rmse_by_horizon``, ascending
    """
    hs = sorted(float(h) for h in result.rmse_by_horizon.index)
    if len(hs) <= MAX_HORIZON_COLUMNS:
        return hs
    return [h for h in hs if h <= 5.0] + [hs[-1]]


def comparison_rows(results: Sequence[EvaluationResult]) -> tuple[list[str], list[list[str]]]:
    """The table as plain strings: a header and one row per method (for printing and for tests).

    :param results: the model first, then the baselines, all evaluated on the same instances
    :return: ``(header, rows)``
    """
    if not results:
        raise ValueError("no results to tabulate")
    horizons = table_horizons(results[0])
    header = ["method", *[f"RMSE @{h:g} s [m]" for h in horizons], *[h for _, h in RATE_HEADERS]]
    with_realism = any(r.realism for r in results)
    if with_realism:
        header.append("realism [0-1]")
    rows = []
    for r in results:
        rmse = r.rmse_by_horizon["rmse_position"]
        row = [label(r.method), *[f"{float(rmse.loc[h]):.2f}" if h in rmse.index else "-" for h in horizons]]
        row += [f"{100 * r.rates[key]:.1f}" for key, _ in RATE_HEADERS]
        if with_realism:
            row.append(f"{r.realism['meta_metric']:.3f}" if r.realism and "meta_metric" in r.realism else "-")
        rows.append(row)
    return header, rows


def verdict_lines(results: Sequence[EvaluationResult]) -> list[str]:
    """One line per baseline: does the first method beat it on position RMSE at the longest horizon?

    :param results: the model first, then the baselines
    :return: the lines (none when there is no baseline)
    """
    model, *baselines = results
    h = table_horizons(model)[-1]
    mine = float(model.rmse_by_horizon["rmse_position"].loc[h])
    lines = []
    for b in baselines:
        theirs = float(b.rmse_by_horizon["rmse_position"].loc[h])
        ratio = mine / theirs if theirs > 0 else float("inf")
        if mine < theirs:
            word = f"beats {label(b.method)}"
        else:
            word = f"does not beat {label(b.method)}"
        lines.append(f"{label(model.method)} {word}: position RMSE @{h:g} s {mine:.2f} m vs {theirs:.2f} m ({ratio:.2f}x)")
    return lines


def print_comparison(results: Sequence[EvaluationResult], title: str, console: Any = None) -> None:
    """Print the table (a ``rich`` table) and the verdict lines.

    :param results: the model first, then the baselines
    :param title: the table's title (what was evaluated on what)
    :param console: a ``rich.console.Console`` (default: one on stdout)
    """
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    if console is None:
        console = Console()
        if not console.is_terminal:  # piped or logged: rich would wrap at 80 columns
            console = Console(width=max(console.width, 140))
    header, rows = comparison_rows(results)
    # the title as its own line, not the table's: rich wraps a title to the table's width
    console.print(title, highlight=False, markup=False, soft_wrap=True)
    # Text, not str: rich would read the units "[m]" and "[%]" as markup tags and drop them
    table = Table()
    for i, name in enumerate(header):
        table.add_column(Text(name), justify="left" if i == 0 else "right", no_wrap=True)
    for row in rows:
        table.add_row(*map(Text, row))
    console.print(table)
    for line in verdict_lines(results):
        console.print(line, highlight=False, markup=False)
    console.print(
        "rates are % of controlled-vehicle steps; RMSE is against the logged positions of the same vehicles",
        style="dim",
        highlight=False,
        markup=False,
    )
