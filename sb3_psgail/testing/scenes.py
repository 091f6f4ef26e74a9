"""Small hand-built scenes and NGSIM files for tests, benchmarks and documentation (no data files needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sb3_psgail.datatypes.scene import DEFAULT_DT, Scene
from sb3_psgail.datatypes.roadway import Lane, Roadway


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


def make_leader_follower_scene(
    num_frames: int = 260,
    gap: float = 30.0,
    speed: float = 10.0,
    follower_start: int = 0,
    follower_first: bool = False,
    scene_id: str = "pair",
) -> Scene:
    """A leader and its follower in the one lane of a straight road at a constant speed, like an I-80 pair file.

    :param num_frames: number of frames
    :param gap: distance between the two centres. Units: m
    :param speed: both vehicles' speed. Units: m/s
    :param follower_start: the follower's first frame (absent before; the leader is present throughout)
    :param follower_first: put the follower in row 0 (the leader in row 1) instead of row 1
    :param scene_id: the scene's id
    :return: the scene; vehicle ids 7 (row 0) and 9 (row 1), 4.5 m by 1.9 m
    """
    t = np.arange(num_frames) * DEFAULT_DT
    lead_x, foll_x = 50.0 + gap + speed * t, 50.0 + speed * t
    x = np.stack([foll_x, lead_x] if follower_first else [lead_x, foll_x])
    present = np.ones((2, num_frames), dtype=bool)
    present[0 if follower_first else 1, :follower_start] = False
    return Scene(
        scene_id=scene_id,
        dt=DEFAULT_DT,
        roadway=make_straight_roadway(1, road_length=float(x.max() + 100.0)),
        vehicle_ids=np.array([7, 9], dtype=np.int64),
        length=np.full(2, 4.5),
        width=np.full(2, 1.9),
        x=x,
        y=np.zeros((2, num_frames)),
        heading=np.zeros((2, num_frames)),
        speed=np.full((2, num_frames), float(speed)),
        present=present,
        source="make_leader_follower_scene",
    ).validate()


def write_random_ngsim_txt(path: Path, n_vehicles: int = 10, frames: int = 30, seed: int = 0) -> Path:
    """Write an 18-column NGSIM ``trajectories-*.txt`` (feet): vehicles in 5 lanes at 30-60 ft/s, entering at random
    frames, each track straight with 0.3 ft of position noise (for loader and cache tests and benchmarks).

    :param path: the file to write
    :param n_vehicles: vehicles
    :param frames: frames per vehicle (10 Hz)
    :param seed: seed of the draws
    :return: ``path``
    """
    rng = np.random.default_rng(seed)
    veh = np.repeat(np.arange(n_vehicles), frames)
    k = np.tile(np.arange(frames), n_vehicles)
    frame = rng.integers(1, 3 * frames, n_vehicles)[veh] + k
    speed = rng.uniform(30, 60, n_vehicles)[veh]
    lane = rng.integers(1, 6, n_vehicles)[veh]
    local_x = 6 + 12 * (lane - 1) + rng.normal(0, 0.3, len(k))
    local_y = speed * k * 0.1 + rng.normal(0, 0.3, len(k))
    z = np.zeros(len(k))
    df = pd.DataFrame(
        {
            "id": veh + 1, "frame": frame, "total": frames, "time": 1_118_846_980_000 + 100 * frame,
            "lx": local_x, "ly": local_y, "gx": local_y, "gy": local_x, "len": 15.0, "wid": 6.0, "cls": 2,
            "vel": speed, "acc": z, "lane": lane, "pre": 0, "fol": 0, "sh": z, "th": z,
        }
    )  # fmt: skip
    df.to_csv(path, sep=" ", header=False, index=False, float_format="%.3f")
    return path


__all__ = ["make_leader_follower_scene", "make_straight_road_scene", "make_straight_roadway", "write_random_ngsim_txt"]
