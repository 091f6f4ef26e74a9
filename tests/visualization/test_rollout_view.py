"""The rollout view: frames of a rollout, their colours and legend, and the GIF/MP4 writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.evaluation import ConstantVelocityDriver, evaluate
from sb3_psgail.sim.simulator import InstanceSpec
from sb3_psgail.visualization import (
    COLLIDING,
    CONTROLLED,
    GHOST,
    LEGEND,
    OFFROAD,
    TEXT,
    render_rollout,
    render_rollout_video,
    write_video,
)

SIZE = dict(width=400, height=160, view_length=60.0)


def has(frame: np.ndarray, colour: tuple[int, int, int]) -> bool:
    return bool((frame == np.array(colour, dtype=np.uint8)).all(axis=-1).any())


def _rollout(make_scene, two_cars, collide: bool, horizon: int, present: np.ndarray | None = None):
    scene = make_scene(*two_cars(collide), present=present)
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=horizon)
    return scene, evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=horizon)


def test_render_gif_highlights_the_collision(make_scene, two_cars, tmp_path: Path) -> None:
    iio = pytest.importorskip("imageio.v3")
    scene, df = _rollout(make_scene, two_cars, collide=True, horizon=20)  # the logged car jumps on at steps 10 and 11
    video = render_rollout(df, [scene], legend=False, **SIZE)
    assert video.shape == (21, 160, 400, 3) and video.dtype == np.uint8
    assert has(video[5], CONTROLLED) and not has(video[5], COLLIDING)
    assert has(video[10], COLLIDING) and not has(video[10], CONTROLLED)
    path = render_rollout_video(df, [scene], tmp_path / "rollout.gif", width=400, height=160)
    back = iio.imread(path)
    assert back.shape[0] == 21 and back.shape[1:3] == (160, 400)
    with pytest.raises(ValueError, match="no rows"):
        render_rollout(df, [scene], rollout=3)
    with pytest.raises(ValueError, match="view_length must be > 0"):
        render_rollout(df, [scene], view_length=0.0)


def test_every_video_frame_has_the_legend(make_scene, two_cars) -> None:
    scene, df = _rollout(make_scene, two_cars, collide=False, horizon=10)
    video = render_rollout(df, [scene], **SIZE)
    bare = render_rollout(df, [scene], legend=False, **SIZE)
    for frame in video[[0, 5, 10]]:
        bottom = frame[-40:]  # the legend wraps to two rows at this width
        for _, colour, _ in LEGEND:  # collision and offroad swatches too, though nothing collides or leaves the road
            assert has(bottom, colour), colour
        assert (bottom == np.array(TEXT, dtype=np.uint8)).all(axis=-1).sum() > 100  # the labels
    assert not has(bare[5], COLLIDING) and not has(bare[5], OFFROAD)


def test_ghosts_only_where_the_log_has_the_vehicle(make_scene, two_cars) -> None:
    """A rollout past the end of a controlled vehicle's log draws no ghost there (the old renderer raised on NaN)."""
    x, y = two_cars(False)
    x[0] += 0.1 * np.maximum(np.arange(40) - 5, 0) ** 2  # the logged car speeds up: its ghost pulls ahead of the rollout
    present = np.ones(x.shape, dtype=bool)
    present[0, 12:] = False  # and it leaves the log after step 6
    scene, cut = make_scene(x, y), make_scene(x, y, present=present)
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=10)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=10)
    full, short = render_rollout(df, [scene], legend=False, **SIZE), render_rollout(df, [cut], legend=False, **SIZE)
    np.testing.assert_array_equal(full[:7], short[:7])
    assert all(has(f, GHOST) for f in full[3:]) and not any(has(f, GHOST) for f in short[7:])


def test_write_video_rejects_bad_input(tmp_path: Path) -> None:
    frames = np.zeros((3, 8, 8, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match=r"gif or \.mp4"):
        write_video(frames, tmp_path / "x.avi")
    with pytest.raises(ValueError, match="fps must be > 0"):
        write_video(frames, tmp_path / "x.gif", fps=0)
    with pytest.raises(ValueError, match=r"\(num_frames, H, W, 3\) uint8"):
        write_video(frames.astype(np.float32), tmp_path / "x.gif")


def test_the_written_video_carries_the_overlays_and_the_plain_frames_do_not(make_scene, two_cars, monkeypatch) -> None:
    """The method, the scene and a scale bar are drawn on the frames a GIF/MP4 gets; ``render_rollout``'s default
    frames stay plain (the pixels of ``env.render()`` and of the old renderer)."""
    import sb3_psgail.visualization.rollout_view as rollout_view

    scene, df = _rollout(make_scene, two_cars, collide=False, horizon=10)
    df.attrs["evaluation"] = {"method": "idm"}
    written: list[np.ndarray] = []
    monkeypatch.setattr(rollout_view, "write_video", lambda frames, path, fps=10.0: written.append(frames) or Path(path))
    render_rollout_video(df, [scene], "unused.gif", **SIZE)
    plain = render_rollout(df, [scene], **SIZE)
    with_overlays = render_rollout(df, [scene], overlays=True, **SIZE)
    np.testing.assert_array_equal(written[0], with_overlays)
    top_right, top_left = (slice(0, 25), slice(SIZE["width"] - 155, None)), (slice(0, 25), slice(0, 240))
    for t in (0, 5, 10):
        assert (with_overlays[t][top_right] != plain[t][top_right]).any()  # the scale bar
        assert (with_overlays[t][top_left] != plain[t][top_left]).any()  # the padded time and the caption
    assert not (with_overlays[:, 40:] != plain[:, 40:]).any()  # nothing below the header moves
    bar_only = render_rollout(df, [scene], scale_bar=True, **SIZE)
    assert (bar_only[0][top_right] != plain[0][top_right]).any()
