"""Small hand-built scenes for tests and documentation (no data files needed)."""

from __future__ import annotations

import numpy as np

from sb3_psgail.data.scene import DEFAULT_DT, Scene
from sb3_psgail.sim.roadway import Lane, Roadway


def make_straight_roadway(num_lanes: int = 3, lane_width: float = 3.7, road_length: float = 1000.0) -> Roadway:
    """Parallel straight lanes along +x; lane 0 is the rightmost, centred at y = 0.

    :param num_lanes: number of lanes
    :param lane_width: width of every lane. Units: m
    :param road_length: length of the road. Units: m
    """
    xs = np.linspace(0.0, road_length, max(2, int(road_length / 10) + 1))
    lanes = tuple(
        Lane(
            centerline=np.stack([xs, np.full_like(xs, i * lane_width)], axis=1),
            width=np.full(len(xs), lane_width),
            left=i + 1 if i + 1 < num_lanes else -1,
            right=i - 1,
            lane_id=str(i),
        )
        for i in range(num_lanes)
    )
    return Roadway(lanes, name=f"straight-{num_lanes}")


def make_straight_road_scene(
    num_vehicles: int = 10,
    num_frames: int = 100,
    rng: np.random.Generator | None = None,
    num_lanes: int = 3,
    dt: float = DEFAULT_DT,
) -> Scene:
    """Vehicles cruising with gentle random accelerations on a straight multi-lane road, all present throughout.

    Vehicles are spaced 25 m apart per lane so that they never overlap.

    :param num_vehicles: number of vehicles
    :param num_frames: number of frames
    :param rng: random generator (default seeded with 0)
    :param num_lanes: number of lanes
    :param dt: frame period. Units: s
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    lane = np.arange(num_vehicles) % num_lanes
    slot = np.arange(num_vehicles) // num_lanes
    v0 = rng.uniform(20.0, 24.0, num_vehicles)
    accel = rng.normal(0.0, 0.2, (num_vehicles, num_frames))
    speed = v0[:, None] + np.cumsum(accel, axis=1) * dt * 0.1
    x = 10.0 + 40.0 * slot[:, None] + np.cumsum(speed, axis=1) * dt - speed[:, :1] * dt
    y = np.repeat((lane * 3.7)[:, None], num_frames, axis=1).astype(np.float64)
    return Scene(
        scene_id="straight",
        dt=dt,
        roadway=make_straight_roadway(num_lanes, road_length=float(x.max() + 100.0)),
        vehicle_ids=np.arange(1, num_vehicles + 1, dtype=np.int64),
        length=np.full(num_vehicles, 4.5),
        width=np.full(num_vehicles, 1.9),
        x=x,
        y=y,
        heading=np.zeros((num_vehicles, num_frames)),
        speed=speed,
        present=np.ones((num_vehicles, num_frames), dtype=bool),
        source="make_straight_road_scene",
    ).validate()
