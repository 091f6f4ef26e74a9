"""Results files and figures (the rollout video is tested in tests/visualization/)."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import sb3_psgail
from sb3_psgail.evaluation import (
    ConstantVelocityDriver,
    LoggedReplayDriver,
    evaluate,
    load_results,
    load_rollouts,
    plot_all,
    rmse_vs_n_controlled,
    save_results,
    save_rollouts,
    summarize,
)
from sb3_psgail.sim.simulator import Simulator


@pytest.fixture(scope="module")
def results(straight_sim: Simulator) -> list:
    out = []
    for driver in (LoggedReplayDriver(), ConstantVelocityDriver()):
        kwargs = dict(simulator=straight_sim, n_rollouts=3, horizon=30, seed=0)
        df = evaluate(driver, n_controlled=2, n_samples=2, **kwargs)
        sweep = rmse_vs_n_controlled(driver, None, [1, 3], **kwargs)
        out.append(summarize(df, rmse_vs_n_controlled=sweep, extra_config={"note": "test"}))
    return out


def test_results_round_trip(results: list, tmp_path: Path) -> None:
    paths = save_results(results, tmp_path)
    assert {"json", "rmse_by_horizon", "rates", "realism", "rmse_vs_n_controlled"} <= set(paths)
    payload = json.loads(paths["json"].read_text())
    assert payload["sb3_psgail_version"] == sb3_psgail.__version__
    cfg = payload["results"][1]["config"]
    assert cfg["seed"] == 0 and cfg["data_files"] == ["make_straight_road_scene"] and cfg["note"] == "test"
    assert cfg["horizon"] == 30 and cfg["n_samples"] == 2 and cfg["version"] == sb3_psgail.__version__
    loaded = load_results(tmp_path)
    assert [r.method for r in loaded] == ["logged_replay", "constant_velocity"]
    for a, b in zip(results, loaded, strict=True):
        np.testing.assert_allclose(a.rmse_by_horizon.to_numpy(dtype=float), b.rmse_by_horizon.to_numpy(dtype=float))
        assert a.rates == pytest.approx(b.rates) and a.realism == pytest.approx(b.realism)
        assert b.rmse_vs_n_controlled is not None and b.rmse_vs_n_controlled["n_controlled"].astype(str).tolist() == ["1", "3"]
    assert loaded[0].mean_rmse["rmse_position"] == 0.0 and loaded[1].seed == 0
    with pytest.raises(ValueError, match="unique"):
        save_results([results[0], results[0]], tmp_path)


def test_rollouts_round_trip(straight_sim: Simulator, tmp_path: Path) -> None:
    df = evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_rollouts=2, horizon=10)
    back = load_rollouts(save_rollouts(df, tmp_path / "rows.csv"))
    np.testing.assert_allclose(back["x"], df["x"])
    assert back.attrs["evaluation"]["seed"] == 0 and back["is_colliding"].dtype == bool


def test_figures(results: list, tmp_path: Path) -> None:
    save_results(results, tmp_path)
    paths = plot_all(tmp_path, tmp_path / "figs")
    assert set(paths) == {"fig1", "fig2", "fig3", "fig2_over_time"}
    for p in paths.values():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = iio.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 600 and img.std() > 10  # drawn, not blank


def test_a_method_keeps_its_colour_in_every_figure(results: list, tmp_path: Path, monkeypatch) -> None:
    import dataclasses

    from matplotlib.colors import to_hex

    from sb3_psgail.evaluation import plots

    # a method without a sweep first: Fig. 3 skips it, and Fig. 2 adds the expert's bars first; neither may shift colours
    no_sweep = dataclasses.replace(results[1], method="my_model", rmse_vs_n_controlled=None)
    items = [no_sweep, dataclasses.replace(results[1], method="constant_velocity"), results[0]]
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or Path(path))
    plots.plot_all(items, tmp_path)
    fig1, fig2, fig3, fig2_over_time = figures
    lines_t = {ln.get_label(): to_hex(ln.get_color()) for ln in fig2_over_time.axes[0].get_lines()}
    lines1 = {ln.get_label(): to_hex(ln.get_color()) for ln in fig1.axes[0].get_lines()}
    lines3 = {ln.get_label(): to_hex(ln.get_color()) for ln in fig3.axes[0].get_lines()}
    bars2 = {c.get_label(): to_hex(c.patches[0].get_facecolor()) for c in fig2.axes[0].containers}
    assert lines3["constant_velocity"] == lines1["constant_velocity"] == bars2["constant_velocity"]
    assert lines_t["constant_velocity"] == lines1["constant_velocity"] and lines_t["my_model"] == lines1["my_model"]
    assert lines1["my_model"] == bars2["my_model"] != lines1["constant_velocity"]
    assert plots.method_colours(["CV?", "constant_velocity"])["constant_velocity"] == lines1["constant_velocity"]
