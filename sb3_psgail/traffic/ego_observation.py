"""What the ego of a traffic env observes: the 66 features, or a highway-env-style kinematics table.

The kinematics table (highway-env's ``KinematicObservation``, https://highway-env.farama.org/observations/) has one
row per vehicle: the ego first, then the ``n_vehicles - 1`` nearest present vehicles of its scene by centre distance,
nearest first, zero rows (presence 0) where there are fewer. Columns are
``presence, x, y, vx, vy, cos_h, sin_h`` in the frame of the lane at the ego (x along the lane, y to its left):

- ego row: ``1, 0, t / y_scale, v cos(phi) / v_scale, v sin(phi) / v_scale, cos(phi), sin(phi)``, where ``t`` is the
  ego's lateral offset from its lane's centre and ``phi`` its heading relative to the lane;
- other rows: position and velocity relative to the ego's, and heading relative to the lane, scaled alike.

Scales: ``x / x_scale`` (default 100 m), ``y / y_scale`` (10 m), velocities ``/ v_scale`` (40 m/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sb3_psgail.datatypes.operations import group_table

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import SimState

#: columns of the kinematics table
KINEMATICS_COLUMNS = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h")


@dataclass(frozen=True)
class KinematicsConfig:
    """The kinematics table of the ego.

    :param n_vehicles: rows, the ego's included
    :param max_distance: vehicles farther than this from the ego (centre to centre) are not listed. Units: m
    :param x_scale: longitudinal positions are divided by this. Units: m
    :param y_scale: lateral positions are divided by this. Units: m
    :param v_scale: velocities are divided by this. Units: m/s
    """

    n_vehicles: int = 8
    max_distance: float = 100.0
    x_scale: float = 100.0
    y_scale: float = 10.0
    v_scale: float = 40.0

    def __post_init__(self) -> None:
        if self.n_vehicles < 1:
            raise ValueError(f"n_vehicles must be >= 1 (the ego's row), got {self.n_vehicles}")
        for name in ("max_distance", "x_scale", "y_scale", "v_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def kinematics_table(state: SimState, ego: np.ndarray, config: KinematicsConfig) -> np.ndarray:
    """The kinematics table of every ego at once.

    :param state: the current state
    :param ego: (num_egos,) flat indices of the egos, one per instance
    :param config: rows and scales
    :return: (num_egos, n_vehicles, 7) float32, columns :data:`KINEMATICS_COLUMNS`
    """
    n = len(ego)
    out = np.zeros((n, config.n_vehicles, len(KINEMATICS_COLUMNS)), dtype=np.float32)
    if n == 0:
        return out
    psi = np.asarray(state.frenet.lane_heading[ego], dtype=np.float64)
    c, s = np.cos(psi), np.sin(psi)
    ego_phi = state.heading[ego] - psi
    v = state.speed[ego]
    evx, evy = v * np.cos(ego_phi), v * np.sin(ego_phi)
    out[:, 0, 0] = 1.0
    out[:, 0, 2] = state.frenet.t[ego] / config.y_scale
    out[:, 0, 3] = evx / config.v_scale
    out[:, 0, 4] = evy / config.v_scale
    out[:, 0, 5] = np.cos(ego_phi)
    out[:, 0, 6] = np.sin(ego_phi)
    if config.n_vehicles == 1:
        return out
    # (egos, members of their instance): candidates, their offsets in the lane frame at the ego
    table, _ = group_table(state.inst, state.present)
    members = table[state.inst[ego]]
    m = np.where(members >= 0, members, 0)
    valid = (members >= 0) & (members != ego[:, None])
    dx, dy = state.x[m] - state.x[ego, None], state.y[m] - state.y[ego, None]
    dist = np.hypot(dx, dy)
    valid &= dist <= config.max_distance
    lon = dx * c[:, None] + dy * s[:, None]
    lat = -dx * s[:, None] + dy * c[:, None]
    rel_h = state.heading[m] - psi[:, None]
    vm = state.speed[m]
    dvx = vm * np.cos(rel_h) - evx[:, None]
    dvy = vm * np.sin(rel_h) - evy[:, None]
    k = min(config.n_vehicles - 1, members.shape[1])
    key = np.where(valid, dist, np.inf)
    order = np.argsort(key, axis=1, kind="stable")[:, :k]  # nearest first
    rows = np.arange(n)[:, None]
    ok = np.isfinite(key[rows, order])
    cols = (
        ok,
        lon[rows, order] / config.x_scale,
        lat[rows, order] / config.y_scale,
        dvx[rows, order] / config.v_scale,
        dvy[rows, order] / config.v_scale,
        np.cos(rel_h[rows, order]),
        np.sin(rel_h[rows, order]),
    )
    for j, col in enumerate(cols):
        out[:, 1 : 1 + k, j] = np.where(ok, col, 0.0)
    return out
