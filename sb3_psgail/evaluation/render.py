"""Top-down video of one rollout, drawn from the rollout DataFrame and the recording (numpy frames, imageio output).

Colours: road dark grey with light lane markings; vehicles replaying the log grey; controlled vehicles blue, with
the logged position of each drawn as an orange outline ("ghost"); any vehicle in a collision red; the time since
the start in the top-left corner. The view keeps a fixed orientation (the road direction at the start, pointing
right) and follows the controlled vehicles' centroid. The road (lane quadrilaterals and their edges as markings) is
rasterised once for the whole rollout and cropped for each frame.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from sb3_psgail.common.extras import require
from sb3_psgail.sim.features import boxes_overlap
from sb3_psgail.sim.visualization import BACKGROUND, COLLIDING, CONTROLLED, LOGGED, MARKING, ROAD

if TYPE_CHECKING:
    from sb3_psgail.data.scene import Scene

#: Outline colour of the logged position of a controlled vehicle.
GHOST = (250, 160, 40)
TEXT = (240, 240, 240)

# 3 x 5 pixel glyphs of the characters a time stamp needs
_GLYPHS: dict[str, tuple[str, ...]] = {
    "0": ("111", "101", "101", "101", "111"),
    "1": ("010", "110", "010", "010", "111"),
    "2": ("111", "001", "111", "100", "111"),
    "3": ("111", "001", "111", "001", "111"),
    "4": ("101", "101", "111", "001", "001"),
    "5": ("111", "100", "111", "001", "111"),
    "6": ("111", "100", "111", "101", "111"),
    "7": ("111", "001", "001", "001", "001"),
    "8": ("111", "101", "111", "101", "111"),
    "9": ("111", "101", "111", "001", "111"),
    ".": ("000", "000", "000", "000", "010"),
    "-": ("000", "000", "111", "000", "000"),
    "=": ("000", "111", "000", "111", "000"),
    "s": ("000", "111", "110", "011", "111"),
    "t": ("010", "111", "010", "010", "011"),
    " ": ("000", "000", "000", "000", "000"),
}


def draw_text(img: np.ndarray, text: str, row: int, col: int, scale: int = 3, colour: tuple[int, int, int] = TEXT) -> None:
    """Write ``text`` (digits, ``.-=st`` and spaces) into an RGB image in place, on a dark box.

    :param img: (H, W, 3) uint8 image
    :param text: the text
    :param row: top pixel row
    :param col: left pixel column
    :param scale: pixels per glyph pixel
    :param colour: RGB of the text
    """
    bad = sorted(set(text) - set(_GLYPHS))
    if bad:
        raise ValueError(f"draw_text cannot draw {bad}; it knows {''.join(sorted(_GLYPHS))!r}")
    h, w = 5 * scale, (4 * len(text) - 1) * scale
    r0, c0 = max(row - scale, 0), max(col - scale, 0)
    img[r0 : row + h + scale, c0 : col + w + scale] = (0, 0, 0)
    for i, ch in enumerate(text):
        bits = np.array([[c == "1" for c in line] for line in _GLYPHS[ch]])
        mask = np.kron(bits, np.ones((scale, scale), dtype=bool))
        top, left = row, col + 4 * i * scale
        region = img[top : top + mask.shape[0], left : left + mask.shape[1]]
        region[mask[: region.shape[0], : region.shape[1]]] = colour


def _fill_box(
    img: np.ndarray,
    u: float,
    v: float,
    heading: float,
    length: float,
    width: float,
    scale: float,
    colour: tuple,
    outline: bool,
) -> None:
    """Draw one oriented box given in view coordinates (u right, v up, metres from the image centre)."""
    height, width_px = img.shape[:2]
    cu, cv = width_px / 2 + u * scale, height / 2 - v * scale  # pixel column and row of the centre
    reach = np.hypot(length, width) / 2 * scale + 1
    c0, c1 = int(max(np.floor(cu - reach), 0)), int(min(np.ceil(cu + reach), width_px))
    r0, r1 = int(max(np.floor(cv - reach), 0)), int(min(np.ceil(cv + reach), height))
    if c0 >= c1 or r0 >= r1:
        return
    cols = (np.arange(c0, c1) + 0.5 - width_px / 2) / scale - u
    rows = (height / 2 - np.arange(r0, r1) - 0.5) / scale - v
    du, dv = np.meshgrid(cols, rows)
    c, s = np.cos(heading), np.sin(heading)
    lon, lat = np.abs(du * c + dv * s), np.abs(-du * s + dv * c)
    inside = (lon <= length / 2) & (lat <= width / 2)
    if outline:
        edge = 1.5 / scale  # about one and a half pixels of outline
        inside &= (lon >= length / 2 - edge) | (lat >= width / 2 - edge)
    img[r0:r1, c0:c1][inside] = colour


def _fill_boxes(
    img: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    scale: float,
    colours: Sequence[tuple[int, int, int]],
    outline: bool,
) -> None:
    """Draw boxes (view coordinates, headings relative to the view) one by one; each touches only its own pixels."""
    for j in range(len(u)):  # drawing: a few dozen small boxes per frame
        _fill_box(
            img, float(u[j]), float(v[j]), float(heading[j]), float(length[j]), float(width[j]), scale, colours[j], outline
        )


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
) -> np.ndarray:
    """Frames of one rollout, from the start (step 0, the logged state) to its last step.

    :param df: rollout rows from ``evaluate``
    :param scenes: the recordings ``evaluate`` was given (``scene_index`` refers to them)
    :param rollout: which sampled instance
    :param sample: which simulation of it
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width
    :param show_ghosts: outline the logged position of every controlled vehicle
    :return: (num_steps + 1, height, width, 3) uint8 frames
    """
    rows = _rollout_rows(df, rollout, sample)
    k = int(rows["scene_index"].iloc[0])
    if not 0 <= k < len(scenes) or scenes[k].scene_id != rows["scene_id"].iloc[0]:
        raise ValueError(f"scene_index {k} of the rows is not scene {rows['scene_id'].iloc[0]!r} of the given scenes")
    scene = scenes[k]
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
        sim = rows[name].to_numpy(np.float64).reshape(n, steps)
        pose[name] = np.concatenate([getattr(scene, name)[vids, start][:, None], sim], axis=1)
    colliding = np.concatenate([np.zeros((n, 1), dtype=bool), rows["is_colliding"].to_numpy(bool).reshape(n, steps)], axis=1)
    # fixed view orientation: the controlled vehicles' mean heading at the start
    h0 = scene.heading[vids, start]
    ang = float(np.arctan2(np.sin(h0).mean(), np.cos(h0).mean()))
    ca, sa = np.cos(ang), np.sin(ang)
    cx, cy = pose["x"].mean(axis=0), pose["y"].mean(axis=0)  # (steps + 1,) view centre
    cu, cv = cx * ca + cy * sa, -cx * sa + cy * ca  # in the rotated frame
    scale = width / view_length  # px per m
    road = _road_raster(scene, ang, scale, cu, cv, width, height)
    out = np.empty((steps + 1, height, width, 3), dtype=np.uint8)
    others = np.setdiff1d(np.arange(scene.num_vehicles), vids)
    for t, f in enumerate(frames):  # one frame per step; vehicles drawn one by one within the view
        r_off = round((road.v_max - cv[t]) * scale - height / 2)
        c_off = round((cu[t] - road.u_min) * scale - width / 2)
        img = road.image[r_off : r_off + height, c_off : c_off + width].copy()
        present = others[scene.present[others, f]]
        ox, oy, oh = scene.x[present, f], scene.y[present, f], scene.heading[present, f]
        hit = _hit_by(pose, colliding[:, t], t, scene, vids, present, ox, oy, oh)
        centre = (ca, sa, cu[t], cv[t])
        u, v = _to_view(ox, oy, *centre)
        colours = [COLLIDING if h else LOGGED for h in hit]
        _fill_boxes(img, u, v, oh - ang, scene.length[present], scene.width[present], scale, colours, outline=False)
        if show_ghosts:
            gu, gv = _to_view(scene.x[vids, f], scene.y[vids, f], *centre)
            heading = scene.heading[vids, f] - ang
            _fill_boxes(img, gu, gv, heading, scene.length[vids], scene.width[vids], scale, [GHOST] * n, outline=True)
        u, v = _to_view(pose["x"][:, t], pose["y"][:, t], *centre)
        colours = [COLLIDING if h else CONTROLLED for h in colliding[:, t]]
        _fill_boxes(
            img, u, v, pose["heading"][:, t] - ang, scene.length[vids], scene.width[vids], scale, colours, outline=False
        )
        draw_text(img, f"t = {t * scene.dt:.1f} s", 8, 8)
        out[t] = img
    return out


def _to_view(x: np.ndarray, y: np.ndarray, ca: float, sa: float, cu: float, cv: float) -> tuple[np.ndarray, np.ndarray]:
    """World points to view coordinates: rotated by the view angle (cosine ``ca``, sine ``sa``), centred on (cu, cv)."""
    return x * ca + y * sa - cu, -x * sa + y * ca - cv


def _hit_by(
    pose: dict[str, np.ndarray],
    colliding: np.ndarray,
    t: int,
    scene: Scene,
    vids: np.ndarray,
    present: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    oh: np.ndarray,
) -> np.ndarray:
    """(len(present),) True for replayed vehicles overlapping a colliding controlled vehicle at step ``t``."""
    hit = np.zeros(len(present), dtype=bool)
    if not colliding.any() or len(present) == 0:
        return hit
    a = np.flatnonzero(colliding)
    overlap = boxes_overlap(
        pose["x"][a, t, None], pose["y"][a, t, None], pose["heading"][a, t, None],
        scene.length[vids[a], None], scene.width[vids[a], None],
        ox[None, :], oy[None, :], oh[None, :], scene.length[present][None, :], scene.width[present][None, :],
    )  # fmt: skip
    return np.asarray(overlap.any(axis=0), dtype=bool)


class _RoadRaster:
    """The road drawn once over the whole area the view sweeps, in the rotated frame."""

    def __init__(self, image: np.ndarray, u_min: float, v_max: float) -> None:
        self.image = image
        self.u_min = u_min
        self.v_max = v_max


def _road_raster(
    scene: Scene, ang: float, scale: float, cu: np.ndarray, cv: np.ndarray, width: int, height: int
) -> _RoadRaster:
    """Lanes painted as quadrilaterals (one per centreline segment, with round joins), then their edges as markings."""
    half_u, half_v = width / 2 / scale, height / 2 / scale
    u_min, u_max = float(cu.min() - half_u - 2 / scale), float(cu.max() + half_u + 2 / scale)
    v_min, v_max = float(cv.min() - half_v - 2 / scale), float(cv.max() + half_v + 2 / scale)
    n_cols = int(np.ceil((u_max - u_min) * scale)) + 2
    n_rows = int(np.ceil((v_max - v_min) * scale)) + 2
    img = np.empty((n_rows, n_cols, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    ca, sa = np.cos(ang), np.sin(ang)
    marks: list[tuple[np.ndarray, np.ndarray]] = []
    for lane in scene.roadway.lanes:  # drawing: once per lane, then once per segment within the raster
        x, y = lane.centerline[:, 0], lane.centerline[:, 1]
        # pixel coordinates (column, row) of the centreline and the half width in pixels
        col = (x * ca + y * sa - u_min) * scale
        row = (v_max - (-x * sa + y * ca)) * scale
        pts = np.stack([col, row], axis=1)
        half = lane.width / 2 * scale
        d = np.diff(pts, axis=0)
        seg_len = np.hypot(d[:, 0], d[:, 1])
        ok = seg_len > 1e-9
        normal = np.zeros_like(d)
        normal[ok] = np.stack([-d[ok, 1], d[ok, 0]], axis=1) / seg_len[ok, None]
        left0, left1 = pts[:-1] + normal * half[:-1, None], pts[1:] + normal * half[1:, None]
        right0, right1 = pts[:-1] - normal * half[:-1, None], pts[1:] - normal * half[1:, None]
        for seg in np.flatnonzero(ok).tolist():
            _fill_polygon(img, np.stack([left0[seg], left1[seg], right1[seg], right0[seg]]), ROAD)
        for vertex in range(len(pts)):
            _fill_disc(img, pts[vertex], half[vertex], ROAD)
        marks.append((left0[ok], left1[ok]))
        marks.append((right0[ok], right1[ok]))
    thickness = max(1.2, 0.15 * scale)  # Units: px; at least about one pixel so lines stay unbroken
    for a, b in marks:
        for seg in range(len(a)):
            _draw_segment(img, a[seg], b[seg], thickness, MARKING)
    return _RoadRaster(img, u_min, v_max)


def _bbox(img: np.ndarray, pts: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Pixel centres (columns, rows as a meshgrid) of the bounding box of ``pts`` (n, 2), or None if off the image."""
    c0 = max(int(np.floor(pts[:, 0].min() - pad)), 0)
    c1 = min(int(np.ceil(pts[:, 0].max() + pad)) + 1, img.shape[1])
    r0 = max(int(np.floor(pts[:, 1].min() - pad)), 0)
    r1 = min(int(np.ceil(pts[:, 1].max() + pad)) + 1, img.shape[0])
    if c0 >= c1 or r0 >= r1:
        return None
    return np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)


def _fill_polygon(img: np.ndarray, pts: np.ndarray, colour: tuple[int, int, int]) -> None:
    """Fill a convex polygon (n, 2) of pixel coordinates, either orientation."""
    grid = _bbox(img, pts, 0.0)
    if grid is None:
        return
    cc, rr = grid
    edges = np.roll(pts, -1, axis=0) - pts
    cross = edges[:, 0, None, None] * (rr - pts[:, 1, None, None]) - edges[:, 1, None, None] * (cc - pts[:, 0, None, None])
    inside = (cross >= 0).all(axis=0) | (cross <= 0).all(axis=0)
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def _fill_disc(img: np.ndarray, centre: np.ndarray, radius: float, colour: tuple[int, int, int]) -> None:
    grid = _bbox(img, centre[None, :], radius)
    if grid is None:
        return
    cc, rr = grid
    inside = (cc - centre[0]) ** 2 + (rr - centre[1]) ** 2 <= radius**2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def _draw_segment(img: np.ndarray, a: np.ndarray, b: np.ndarray, thickness: float, colour: tuple[int, int, int]) -> None:
    """Pixels within ``thickness / 2`` of the segment a-b (pixel coordinates)."""
    grid = _bbox(img, np.stack([a, b]), thickness)
    if grid is None:
        return
    cc, rr = grid
    d = b - a
    u = np.clip(((cc - a[0]) * d[0] + (rr - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    dist = np.hypot(cc - a[0] - u * d[0], rr - a[1] - u * d[1])
    inside = dist <= thickness / 2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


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
    **render_kwargs: float | int | bool,
) -> Path:
    """:func:`render_rollout` then :func:`write_video`, at real time by default.

    :param df: rollout rows from ``evaluate``
    :param scenes: the recordings ``evaluate`` was given
    :param path: ``.gif`` or ``.mp4`` file
    :param rollout: which sampled instance
    :param sample: which simulation of it
    :param fps: frames per second (default: 1 / dt of the recording)
    :param render_kwargs: ``width``, ``height``, ``view_length``, ``show_ghosts``
    :return: the path
    """
    frames = render_rollout(df, scenes, rollout, sample, **render_kwargs)  # type: ignore[arg-type]
    k = int(_rollout_rows(df, rollout, sample)["scene_index"].iloc[0])
    return write_video(frames, path, fps if fps is not None else 1.0 / scenes[k].dt)
