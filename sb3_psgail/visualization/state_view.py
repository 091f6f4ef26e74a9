"""The state view: one instance of a simulator state as a top-down RGB frame, for ``DrivingVecEnv.render()``.

Drawn by :func:`~sb3_psgail.visualization.frame.draw_frame`, as every step of the rollout view is, so an env frame and a
video frame of the same state look the same.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sb3_psgail.visualization.frame import Boxes, draw_frame, replayed_colours, road_raster
from sb3_psgail.visualization.raster import rotate, vehicle_colour

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState


def render_state(
    sim: Simulator,
    state: SimState,
    instance: int = 0,
    width: int = 800,
    height: int = 300,
    view_length: float | None = None,
    legend: bool = True,
) -> np.ndarray:
    """Draw one instance of a simulator state.

    The view is centred on the controlled vehicles (or all vehicles) of the instance and rotated so that their mean
    heading points right. Controlled vehicles are blue, yellow while offroad, red in a collision, as is a replayed
    vehicle that a colliding one overlaps; the logged position of each controlled vehicle is an orange outline.

    :param sim: the simulator (for the recordings and their roadways)
    :param state: the state to draw
    :param instance: which instance
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width (default: fit the vehicles, within 120-250 m)
    :param legend: draw the colour legend
    :return: (height, width, 3) uint8 image
    """
    if not 0 <= instance < state.num_instances:
        raise ValueError(f"instance must be in 0..{state.num_instances - 1}, got {instance}")
    if width < 1 or height < 1:
        raise ValueError(f"width and height must be >= 1 px, got width={width}, height={height}")
    if view_length is not None and not view_length > 0:
        raise ValueError(f"view_length must be > 0 m, got {view_length}")
    rows = np.flatnonzero((state.inst == instance) & state.present)
    ctrl = state.is_controlled[rows]
    focus = rows[ctrl] if ctrl.any() else rows
    cx, cy = float(np.mean(state.x[focus])), float(np.mean(state.y[focus]))
    ang = float(np.arctan2(np.mean(np.sin(state.heading[focus])), np.mean(np.cos(state.heading[focus]))))
    if view_length is None:
        span = np.hypot(state.x[rows] - cx, state.y[rows] - cy).max() * 2 + 20 if len(rows) else 120.0
        view_length = float(np.clip(span, 120.0, 250.0))
    scale = width / view_length  # px per m
    cu, cv = rotate(cx, cy, np.cos(ang), np.sin(ang))  # view centre in the rotated frame
    spec = state.specs[instance]
    scene = sim.scenes[spec.scene]
    road = road_raster(scene.roadway, ang, scale, np.array([cu]), np.array([cv]), width, height)
    # flags of the controlled vehicles (state.controlled order), spread over all vehicles
    result = sim.observe(state)
    colliding = np.zeros(state.num_vehicles, dtype=bool)
    offroad = np.zeros(state.num_vehicles, dtype=bool)
    colliding[state.controlled] = result.is_colliding
    offroad[state.controlled] = result.is_offroad
    mine, others = rows[ctrl], rows[~ctrl]

    def boxes(idx: np.ndarray) -> Boxes:
        return Boxes(state.x[idx], state.y[idx], state.heading[idx], state.length[idx], state.width[idx])

    # the log at the same frame, for the controlled vehicles that the recording still shows there
    frame = spec.start + int(state.t[instance])
    vids = state.vid[mine]
    if frame < scene.num_frames:
        v = vids[scene.present[vids, frame]]
        ghosts = Boxes(scene.x[v, frame], scene.y[v, frame], scene.heading[v, frame], scene.length[v], scene.width[v])
    else:
        ghosts = None
    return draw_frame(
        road, (ang, float(cu), float(cv)), (width, height),
        boxes(others), replayed_colours(boxes(mine), colliding[mine], boxes(others)),
        boxes(mine), [vehicle_colour(bool(colliding[j]), bool(offroad[j])) for j in mine],
        ghosts=ghosts, time_s=float(state.t[instance]) * sim.dt, legend=legend,
    )  # fmt: skip
