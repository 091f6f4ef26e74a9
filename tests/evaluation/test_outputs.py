"""Results files, figures and the rollout video."""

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
    render_rollout,
    render_rollout_video,
    rmse_vs_n_controlled,
    save_results,
    save_rollouts,
    summarize,
    write_video,
)
from sb3_psgail.evaluation.render import draw_text
from sb3_psgail.sim.simulator import InstanceSpec, Simulator
from sb3_psgail.sim.visualization import COLLIDING, CONTROLLED, LEGEND, OFFROAD, TEXT, render_state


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
    assert set(paths) == {"fig1", "fig2", "fig3"}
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
    fig1, fig2, fig3 = figures
    lines1 = {ln.get_label(): to_hex(ln.get_color()) for ln in fig1.axes[0].get_lines()}
    lines3 = {ln.get_label(): to_hex(ln.get_color()) for ln in fig3.axes[0].get_lines()}
    bars2 = {c.get_label(): to_hex(c.patches[0].get_facecolor()) for c in fig2.axes[0].containers}
    assert lines3["constant_velocity"] == lines1["constant_velocity"] == bars2["constant_velocity"]
    assert lines1["my_model"] == bars2["my_model"] != lines1["constant_velocity"]
    assert plots.method_colours(["CV?", "constant_velocity"])["constant_velocity"] == lines1["constant_velocity"]


def has(frame: np.ndarray, colour: tuple[int, int, int]) -> bool:
    return bool((frame == np.array(colour, dtype=np.uint8)).all(axis=-1).any())


def test_render_gif_highlights_the_collision(make_scene, tmp_path: Path) -> None:
    frames = np.arange(40)
    x = np.tile(10.0 + 2.0 * frames, (2, 1))
    y = np.zeros((2, 40))
    y[1] = 3.7
    y[1, 15:17] = 0.0  # the logged vehicle jumps onto the controlled one at steps 10 and 11
    scene = make_scene(x, y)
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=20)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=20)
    video = render_rollout(df, [scene], width=400, height=160, view_length=60.0, legend=False)
    assert video.shape == (21, 160, 400, 3) and video.dtype == np.uint8
    assert has(video[5], CONTROLLED) and not has(video[5], COLLIDING)
    assert has(video[10], COLLIDING) and not has(video[10], CONTROLLED)
    path = render_rollout_video(df, [scene], tmp_path / "rollout.gif", width=400, height=160)
    back = iio.imread(path)
    assert back.shape[0] == 21 and back.shape[1:3] == (160, 400)
    with pytest.raises(ValueError, match=r"gif or \.mp4"):
        write_video(video, tmp_path / "x.avi")
    with pytest.raises(ValueError, match="no rows"):
        render_rollout(df, [scene], rollout=3)


def test_draw_text() -> None:
    img = np.zeros((30, 80, 3), dtype=np.uint8)
    draw_text(img, "t = 1.5 s", 5, 5, scale=2)
    assert (img == 240).all(axis=-1).sum() > 20
    with pytest.raises(ValueError, match="cannot draw"):
        draw_text(img, "HELLO", 0, 0)


def _two_car_instance(make_scene) -> tuple:
    frames = np.arange(40)
    x = np.tile(10.0 + 2.0 * frames, (2, 1))
    y = np.zeros((2, 40))
    y[1] = 3.7
    scene = make_scene(x, y)
    return scene, InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=10)


def test_every_video_frame_has_the_legend(make_scene) -> None:
    scene, spec = _two_car_instance(make_scene)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=10)
    video = render_rollout(df, [scene], width=400, height=160, view_length=60.0)
    bare = render_rollout(df, [scene], width=400, height=160, view_length=60.0, legend=False)
    for frame in video[[0, 5, 10]]:
        bottom = frame[-40:]  # the legend wraps to two rows at this width
        for _, colour, _ in LEGEND:  # collision and offroad swatches too, though nothing collides or leaves the road
            assert has(bottom, colour), colour
        assert (bottom == np.array(TEXT, dtype=np.uint8)).all(axis=-1).sum() > 100  # the labels
    assert not has(bare[5], COLLIDING) and not has(bare[5], OFFROAD)


def test_env_render_and_the_video_draw_the_same_frame(make_scene) -> None:
    scene, spec = _two_car_instance(make_scene)
    sim = Simulator([scene])
    state, _ = sim.reset([spec])
    env_frame = render_state(sim, state, 0, width=400, height=160, view_length=60.0)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=10)
    video = render_rollout(df, [scene], width=400, height=160, view_length=60.0)
    np.testing.assert_array_equal(env_frame, video[0])  # step 0: the logged start, drawn by the same renderer
