"""Top-down rendering of a simulator state to an RGB array (numpy only, no plotting library)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState

#: Colours (RGB) of the drawing.
BACKGROUND = (30, 30, 30)
ROAD = (70, 70, 70)
MARKING = (200, 200, 200)
LOGGED = (160, 160, 160)
CONTROLLED = (40, 120, 230)
COLLIDING = (230, 40, 40)


def render_state(
    sim: Simulator,
    state: SimState,
    instance: int = 0,
    width: int = 800,
    height: int = 300,
    view_length: float | None = None,
) -> np.ndarray:
    """Draw one instance: road surface, lane markings, logged vehicles grey, controlled blue, colliding red.

    The view is centred on the controlled vehicles (or all vehicles) of the instance and rotated so that the mean
    heading of the road points right.

    :param sim: the simulator (for the roadway)
    :param state: the state to draw
    :param instance: which instance
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width (default: fit the vehicles, within 120-250 m)
    :return: (height, width, 3) uint8 image
    """
    if not 0 <= instance < state.num_instances:
        raise ValueError(f"instance must be in 0..{state.num_instances - 1}, got {instance}")
    rows = np.flatnonzero((state.inst == instance) & state.present)
    ctrl = state.is_controlled[rows]
    focus = rows[ctrl] if ctrl.any() else rows
    cx, cy = float(np.mean(state.x[focus])), float(np.mean(state.y[focus]))
    ang = float(np.arctan2(np.mean(np.sin(state.heading[focus])), np.mean(np.cos(state.heading[focus]))))
    if view_length is None:
        span = np.hypot(state.x[rows] - cx, state.y[rows] - cy).max() * 2 + 20 if len(rows) else 120.0
        view_length = float(np.clip(span, 120.0, 250.0))
    scale = width / view_length  # px per m
    # world coordinates of every pixel centre
    u = (np.arange(width) - width / 2 + 0.5) / scale
    v = (height / 2 - np.arange(height) - 0.5) / scale
    uu, vv = np.meshgrid(u, v)
    ca, sa = np.cos(ang), np.sin(ang)
    wx = cx + uu * ca - vv * sa
    wy = cy + uu * sa + vv * ca
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    road = sim.scene_road[state.specs[instance].scene]
    # surface from the projection grid alone (cheap off the road), lane markings only for pixels on it
    px, py = wx.ravel(), wy.ravel()
    on = sim.roads.on_road(np.full(px.shape, road), px, py)
    idx = np.flatnonzero(on)
    fr = sim.roads.project(np.full(idx.shape, road), px[idx], py[idx])
    flat = img.reshape(-1, 3)
    flat[idx] = ROAD
    marking = np.abs(np.abs(fr.t) - fr.width / 2) < 0.12 + 0.5 / scale
    flat[idx[marking]] = MARKING
    colliding = np.zeros(state.num_vehicles, dtype=bool)
    colliding[state.controlled] = sim.observe(state).is_colliding
    for j in rows:  # drawing: one mask per visible vehicle of one instance
        dx, dy = wx - state.x[j], wy - state.y[j]
        c, s = np.cos(state.heading[j]), np.sin(state.heading[j])
        inside = (np.abs(dx * c + dy * s) <= state.length[j] / 2) & (np.abs(-dx * s + dy * c) <= state.width[j] / 2)
        colour = COLLIDING if colliding[j] else CONTROLLED if state.is_controlled[j] else LOGGED
        img[inside] = colour
    return img
