"""The rollout view: top-down video of one rollout, drawn from the rollout DataFrame and the recording.

Every step is drawn by :func:`~sb3_psgail.visualization.frame.draw_frame`, the renderer of the state view
(``DrivingVecEnv.render()``), so a video frame and an env frame look the same: road dark grey with light lane
markings; vehicles replaying the log grey; controlled vehicles blue, yellow while offroad, red in a collision (as is a
replayed vehicle they hit); the logged position of each controlled vehicle as an orange outline ("ghost"); the time
since the start in the top-left corner and a legend of the colours along the bottom. The view keeps a fixed
orientation (the road direction at the start, pointing right) and follows the controlled vehicles' centroid. The road
is rasterised once for the whole rollout and cropped for each frame. Frames are numpy arrays; writing a GIF needs the
``viz`` extra and an MP4 the ``video`` extra.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sb3_psgail.extras import require
from sb3_psgail.visualization.frame import Boxes, draw_frame, replayed_colours, road_raster
from sb3_psgail.visualization.raster import rotate, vehicle_colour

if TYPE_CHECKING:
    import pandas as pd

    from sb3_psgail.datatypes.scene import Scene

__all__ = ["render_rollout", "render_rollout_video", "write_video"]


def _rollout_rows(df: pd.DataFrame, rollout: int, sample: int) -> pd.DataFrame:
    rows = df[(df["rollout"] == rollout) & (df["sample"] == sample)]
    if len(rows) == 0:
        raise ValueError(f"no rows for rollout {rollout}, sample {sample} (rollouts: 0..{int(df['rollout'].max())})")
    return rows.sort_values(["vehicle_index", "step"])


def render_rollout(
    df: pd.DataFrame,
    scenes: Sequence[Scene],
    rollout: int = 0,
    sample: int = 0,
    *,
    width: int = 800,
    height: int = 300,
    view_length: float = 150.0,
    show_ghosts: bool = True,
    legend: bool = True,
    overlays: bool = False,
    title: str | None = None,
    scale_bar: bool | None = None,
) -> np.ndarray:
    """Frames of one rollout, from the start (step 0, the logged state) to its last step.

    :param df: rollout rows from ``evaluate``
    :param scenes: the recordings ``evaluate`` was given (``scene_index`` refers to them)
    :param rollout: which sampled instance
    :param sample: which simulation of it
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width
    :param show_ghosts: outline the logged position of every controlled vehicle (where the log has it)
    :param legend: draw the colour legend in every frame
    :param overlays: add the video's overlays to every frame: the method and the scene's id after the time, and a
        scale bar (off by default: the plain frames, the same pixels as ``env.render()``; :func:`render_rollout_video`
        turns them on)
    :param title: with ``overlays``, the method written after the time (default: the ``method`` of the rows), followed
        by the scene's id
    :param scale_bar: draw a scale bar in every frame (default: as ``overlays``)
    :return: (num_steps + 1, height, width, 3) uint8 frames
    """
    if width < 1 or height < 1:
        raise ValueError(f"width and height must be >= 1 px, got width={width}, height={height}")
    if not view_length > 0:
        raise ValueError(f"view_length must be > 0 m, got {view_length}")
    rows = _rollout_rows(df, rollout, sample)
    k = int(rows["scene_index"].iloc[0])
    if not 0 <= k < len(scenes) or scenes[k].scene_id != rows["scene_id"].iloc[0]:
        raise ValueError(f"scene_index {k} of the rows is not scene {rows['scene_id'].iloc[0]!r} of the given scenes")
    scene = scenes[k]
    caption = None
    if overlays:
        method = title if title is not None else str(df.attrs.get("evaluation", {}).get("method") or "")
        caption = f"{method} on {scene.scene_id}" if method else str(scene.scene_id)
    bar = overlays if scale_bar is None else scale_bar
    start = int(rows["start_frame"].iloc[0])
    vids = np.unique(rows["vehicle_index"].to_numpy())
    steps = int(rows["step"].max())
    n = len(vids)
    if len(rows) != n * steps:
        raise ValueError(f"rollout {rollout}: expected {n} vehicles x {steps} steps of rows, got {len(rows)}")
    frames = start + np.arange(steps + 1)
    # controlled poses (n, steps + 1): step 0 is the logged start
    pose = {}
    for name in ("x", "y", "heading"):
        sim = rows[name].to_numpy(np.float64).reshape(n, steps)  # (n * steps,) -> (n, steps)
        pose[name] = np.concatenate([getattr(scene, name)[vids, start][:, None], sim], axis=1)
    flags = {}
    for name in ("is_colliding", "is_offroad"):  # (n, steps + 1): nothing is flagged at the logged start
        flags[name] = np.concatenate([np.zeros((n, 1), dtype=bool), rows[name].to_numpy(bool).reshape(n, steps)], axis=1)
    colliding, offroad = flags["is_colliding"], flags["is_offroad"]
    # fixed view orientation: the controlled vehicles' mean heading at the start
    h0 = scene.heading[vids, start]
    ang = float(np.arctan2(np.sin(h0).mean(), np.cos(h0).mean()))
    cx, cy = pose["x"].mean(axis=0), pose["y"].mean(axis=0)  # (steps + 1,) view centre
    cu, cv = rotate(cx, cy, np.cos(ang), np.sin(ang))  # in the rotated frame
    scale = width / view_length  # px per m
    road = road_raster(scene.roadway, ang, scale, cu, cv, width, height)
    out = np.empty((steps + 1, height, width, 3), dtype=np.uint8)
    others = np.setdiff1d(np.arange(scene.num_vehicles), vids)
    for t, f in enumerate(frames):  # one frame per step
        present = others[scene.present[others, f]]
        replayed = Boxes(scene.x[present, f], scene.y[present, f], scene.heading[present, f], scene.length[present],
                         scene.width[present])  # fmt: skip
        controlled = Boxes(pose["x"][:, t], pose["y"][:, t], pose["heading"][:, t], scene.length[vids], scene.width[vids])
        ghosts = None
        if show_ghosts:
            g = vids[scene.present[vids, f]]
            ghosts = Boxes(scene.x[g, f], scene.y[g, f], scene.heading[g, f], scene.length[g], scene.width[g])
        out[t] = draw_frame(
            road, (ang, float(cu[t]), float(cv[t])), (width, height),
            replayed, replayed_colours(controlled, colliding[:, t], replayed),
            controlled, [vehicle_colour(bool(c), bool(o)) for c, o in zip(colliding[:, t], offroad[:, t], strict=True)],
            ghosts=ghosts, time_s=t * scene.dt, legend=legend, title=caption, scale_bar=bar,
        )  # fmt: skip
    return out


def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write frames as an animated GIF (``.gif``; the ``viz`` extra) or an MP4 (``.mp4``; the ``video`` extra).

    :param frames: (num_frames, H, W, 3) uint8
    :param path: output file; the suffix picks the format
    :param fps: frames per second (10 = real time at 10 Hz)
    :return: the path
    """
    target = Path(path)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be (num_frames, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    suffix = target.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"unsupported video format {target.suffix!r}: use .gif or .mp4")
    if suffix == ".mp4":
        # first, so that a user with neither package is sent to the extra that brings both
        require("imageio_ffmpeg", "writing MP4")
    require("imageio", "writing videos")
    import imageio.v3 as iio

    target.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        iio.imwrite(target, frames, extension=".gif", duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(target, frames, extension=".mp4", fps=fps)
    return target


def render_rollout_video(
    df: pd.DataFrame,
    scenes: Sequence[Scene],
    path: str | os.PathLike,
    rollout: int = 0,
    sample: int = 0,
    fps: float | None = None,
    **render_kwargs: float | int | bool | str | None,
) -> Path:
    """:func:`render_rollout` then :func:`write_video`, at real time by default.

    :param df: rollout rows from ``evaluate``
    :param scenes: the recordings ``evaluate`` was given
    :param path: ``.gif`` or ``.mp4`` file
    :param rollout: which sampled instance
    :param sample: which simulation of it
    :param fps: frames per second (default: 1 / dt of the recording)
    :param render_kwargs: ``width``, ``height``, ``view_length``, ``show_ghosts``, ``legend``, ``overlays`` (default
        here: True, the method, the scene and a scale bar on every frame), ``title``, ``scale_bar``
    :return: the path
    """
    render_kwargs.setdefault("overlays", True)
    frames = render_rollout(df, scenes, rollout, sample, **render_kwargs)  # type: ignore[arg-type]
    k = int(_rollout_rows(df, rollout, sample)["scene_index"].iloc[0])
    return write_video(frames, path, fps if fps is not None else 1.0 / scenes[k].dt)
