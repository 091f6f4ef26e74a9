"""A top-down frame of a traffic scene, with the ego in its own colour (``TrafficVecEnv.render()``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sb3_psgail.visualization.frame import Boxes, draw_frame, road_raster
from sb3_psgail.visualization.raster import COLLIDING, CONTROLLED, LOGGED, Colour, draw_legend, rotate

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState

#: colour of the ego
EGO: Colour = (60, 200, 90)
#: the legend of a traffic frame
TRAFFIC_LEGEND: tuple[tuple[str, Colour, bool], ...] = (
    ("ego", EGO, False),
    ("driven traffic", CONTROLLED, False),
    ("replayed", LOGGED, False),
    ("collision", COLLIDING, False),
)


def render_traffic(
    sim: Simulator,
    state: SimState,
    instance: int,
    ego: int,
    driven: np.ndarray,
    colliding: np.ndarray,
    width: int = 800,
    height: int = 300,
    view_length: float = 160.0,
    legend: bool = True,
) -> np.ndarray:
    """Draw one instance centred on its ego, the road rotated so that the ego points right.

    :param sim: the simulator
    :param state: the state
    :param instance: which instance
    :param ego: flat index of its ego
    :param driven: (num_vehicles,) bool, vehicles the traffic driver drives (blue); the others replay the log (grey)
    :param colliding: (num_vehicles,) bool, vehicles in contact (red)
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width
    :param legend: draw :data:`TRAFFIC_LEGEND`
    :return: (height, width, 3) uint8
    """
    if not 0 <= instance < state.num_instances:
        raise ValueError(f"instance must be in 0..{state.num_instances - 1}, got {instance}")
    rows = np.flatnonzero((state.inst == instance) & state.present)
    rows = rows[rows != ego]
    ang = float(state.heading[ego])
    scale = width / view_length
    cu, cv = rotate(float(state.x[ego]), float(state.y[ego]), np.cos(ang), np.sin(ang))
    scene = sim.scenes[state.specs[instance].scene]
    road = road_raster(scene.roadway, ang, scale, np.array([cu]), np.array([cv]), width, height)
    mine = np.concatenate([rows[driven[rows]], [ego]]).astype(np.int64)
    others = rows[~driven[rows]]

    def boxes(idx: np.ndarray) -> Boxes:
        return Boxes(state.x[idx], state.y[idx], state.heading[idx], state.length[idx], state.width[idx])

    colours_mine = [COLLIDING if colliding[j] else CONTROLLED for j in mine[:-1]]
    colours_mine.append(COLLIDING if colliding[ego] else EGO)
    img = draw_frame(
        road, (ang, float(cu), float(cv)), (width, height),
        boxes(others), [COLLIDING if colliding[j] else LOGGED for j in others],
        boxes(mine), colours_mine, time_s=float(state.t[instance]) * sim.dt, legend=False,
        scale_bar=True,
    )  # fmt: skip
    if legend:
        draw_legend(img, legend=TRAFFIC_LEGEND)
    return img
