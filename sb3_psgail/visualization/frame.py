"""One top-down frame of a road and its vehicles, shared by the state view (``env.render()``) and the rollout view.

:func:`road_raster` draws the lanes once over the whole area a view sweeps; :func:`draw_frame` crops it around the view
centre and draws the vehicles as oriented boxes (replayed, then the logged "ghosts" of the controlled vehicles, then
the controlled ones), the time and the legend. :func:`replayed_colours` colours a replayed vehicle red where a
colliding controlled vehicle overlaps it, for both views.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sb3_psgail.sim.features import boxes_overlap
from sb3_psgail.visualization.raster import (
    COLLIDING,
    GHOST,
    LOGGED,
    MARKING,
    ROAD,
    Colour,
    PixelTransform,
    canvas,
    draw_legend,
    draw_segment,
    draw_scale_bar,
    draw_text,
    printable,
    fill_boxes,
    fill_ribbon,
    rotate,
)

if TYPE_CHECKING:
    from sb3_psgail.datatypes.roadway import Roadway


class Boxes(NamedTuple):
    """Oriented vehicle boxes in world coordinates; all fields (n,)."""

    x: np.ndarray
    """Units: m"""
    y: np.ndarray
    """Units: m"""
    heading: np.ndarray
    """Units: rad"""
    length: np.ndarray
    """Units: m"""
    width: np.ndarray
    """Units: m"""


class RoadRaster:
    """The road drawn once over the whole area the view sweeps, in the rotated frame.

    :param image: (rows, cols, 3) uint8 raster
    :param u_min: rotated u at its left edge. Units: m
    :param v_max: rotated v at its top edge. Units: m
    :param scale: Units: px per m
    """

    def __init__(self, image: np.ndarray, u_min: float, v_max: float, scale: float) -> None:
        self.image = image
        self.u_min = u_min
        self.v_max = v_max
        self.scale = scale


def road_raster(
    roadway: Roadway, ang: float, scale: float, cu: np.ndarray, cv: np.ndarray, width: int, height: int
) -> RoadRaster:
    """The road under every view centre ``(cu[t], cv[t])`` (rotated frame), drawn once.

    Lanes are painted as ribbons (:func:`~sb3_psgail.visualization.raster.fill_ribbon`), then all their edges as
    markings, so a marking is never covered by the next lane.

    :param roadway: the lanes
    :param ang: view angle (the direction that points right). Units: rad
    :param scale: px per m
    :param cu: (num_frames,) view centres along the rotated x axis. Units: m
    :param cv: (num_frames,) view centres along the rotated y axis. Units: m
    :param width: frame width. Units: px
    :param height: frame height. Units: px
    :return: the raster, to be cropped per frame by :func:`draw_frame`
    """
    half_u, half_v = width / 2 / scale, height / 2 / scale
    u_min, u_max = float(cu.min() - half_u - 2 / scale), float(cu.max() + half_u + 2 / scale)
    v_min, v_max = float(cv.min() - half_v - 2 / scale), float(cv.max() + half_v + 2 / scale)
    n_cols = int(np.ceil((u_max - u_min) * scale)) + 2
    n_rows = int(np.ceil((v_max - v_min) * scale)) + 2
    img = canvas(n_rows, n_cols)
    to_px = PixelTransform(np.cos(ang), np.sin(ang), u_min, v_max, scale)
    marks: list[tuple[np.ndarray, np.ndarray]] = []
    for lane in roadway.lanes:  # drawing: once per lane
        col, row = to_px.to_pixels(lane.centerline[:, 0], lane.centerline[:, 1])
        marks.extend(fill_ribbon(img, np.stack([col, row], axis=1), lane.width / 2 * scale, ROAD))
    thickness = max(1.2, 0.15 * scale)  # Units: px; at least about one pixel so lines stay unbroken
    for a, b in marks:
        for seg in range(len(a)):
            draw_segment(img, a[seg], b[seg], thickness, MARKING)
    return RoadRaster(img, u_min, v_max, scale)


def replayed_colours(controlled: Boxes, colliding: np.ndarray, replayed: Boxes) -> list[Colour]:
    """Colours of the replayed vehicles: red where a colliding controlled vehicle overlaps one, grey otherwise.

    :param controlled: the controlled vehicles
    :param colliding: (len(controlled),) bool, their collision flags
    :param replayed: the replayed vehicles
    :return: one RGB per replayed vehicle
    """
    hit = np.zeros(len(replayed.x), dtype=bool)
    if colliding.any() and len(replayed.x):
        a = np.flatnonzero(colliding)
        overlap = boxes_overlap(
            controlled.x[a, None], controlled.y[a, None], controlled.heading[a, None],
            controlled.length[a, None], controlled.width[a, None],
            replayed.x[None, :], replayed.y[None, :], replayed.heading[None, :],
            replayed.length[None, :], replayed.width[None, :],
        )  # fmt: skip
        hit = np.asarray(overlap.any(axis=0), dtype=bool)
    return [COLLIDING if h else LOGGED for h in hit]


def draw_frame(
    road: RoadRaster,
    view: tuple[float, float, float],
    size: tuple[int, int],
    replayed: Boxes,
    replayed_colours: Sequence[Colour],
    controlled: Boxes,
    controlled_colours: Sequence[Colour],
    ghosts: Boxes | None = None,
    time_s: float | None = None,
    legend: bool = True,
    title: str | None = None,
    scale_bar: bool = False,
) -> np.ndarray:
    """One frame: the road cropped around the view centre, replayed vehicles, ghosts, controlled vehicles, legend.

    :param road: the raster from :func:`road_raster` (built with the same angle and scale)
    :param view: ``(angle, cu, cv)``: view angle (rad) and view centre in the rotated frame (m)
    :param size: ``(width, height)`` in px
    :param replayed: vehicles that replay the log
    :param replayed_colours: one colour per replayed vehicle
    :param controlled: the controlled vehicles
    :param controlled_colours: one colour per controlled vehicle
    :param ghosts: logged boxes of the controlled vehicles, drawn as outlines (None: none)
    :param time_s: time since the start, written in the top-left corner (None: not written). Units: s
    :param legend: draw :data:`~sb3_psgail.visualization.raster.LEGEND` along the bottom
    :param title: written after the time (the method and the scene; characters :func:`draw_text` lacks become ``-``)
    :param scale_bar: draw a scale bar in the top-right corner (off by default: the plain frame, as ``env.render()``
        draws it; the videos turn it on with the title)
    :return: (height, width, 3) uint8 image
    """
    ang, cu, cv = view
    width, height = size
    scale = road.scale
    r_off = round((road.v_max - cv) * scale - height / 2)
    c_off = round((cu - road.u_min) * scale - width / 2)
    img = road.image[r_off : r_off + height, c_off : c_off + width].copy()
    if img.shape[:2] != (height, width) or r_off < 0 or c_off < 0:
        raise ValueError(f"view centre ({cu:.1f}, {cv:.1f}) m at size {size} lies outside the road raster")
    ca, sa = np.cos(ang), np.sin(ang)
    for boxes, colours, outline in (
        (replayed, replayed_colours, False),
        (ghosts, None, True),
        (controlled, controlled_colours, False),
    ):
        if boxes is None or len(boxes.x) == 0:
            continue
        u, v = rotate(boxes.x, boxes.y, ca, sa)  # view coordinates: metres from the image centre
        fill_boxes(
            img, u - cu, v - cv, boxes.heading - ang, boxes.length, boxes.width, scale,
            [GHOST] * len(u) if colours is None else colours, outline=outline,
        )  # fmt: skip
    overlays = bool(title) or scale_bar
    # the plain frame writes the time as it always did; with the overlays it is padded so the title does not shift
    clock = (f"t = {time_s:4.1f} s" if overlays else f"t = {time_s:.1f} s") if time_s is not None else ""
    head = " ".join(t for t in (clock, printable(title or "")) if t)
    if head:
        # as much of the title as fits beside the scale bar
        draw_text(img, head[: max((width - 170) // 12, 8)], 8, 8)
    if scale_bar:
        draw_scale_bar(img, scale, 8, max(width - 150, 8))
    if legend:
        draw_legend(img)
    return img
