"""Traffic for an autonomous vehicle: one ego per scene driven by the user, every other vehicle by a traffic driver.

- :class:`TrafficEnv` (``gymnasium.make("sb3_psgail/Traffic-v0", data=..., traffic=...)``): one ego;
- :class:`TrafficVecEnv`: several egos (scenes) in one process, whose traffic goes through one batched call, for
  ``PPO("MlpPolicy", env)``;
- :mod:`~sb3_psgail.traffic.drivers`: replay, IDM + MOBIL, constant velocity, or a trained model (one batched forward
  pass per step, a GRU state per vehicle);
- :mod:`~sb3_psgail.traffic.ego_observation`: the ego's kinematics table.

It sits above the evaluation package (its drivers come from there) and below the CLI.
"""

from sb3_psgail.traffic.drivers import (
    TRAFFIC_DRIVERS,
    ConstantVelocityTraffic,
    IDMTraffic,
    LearnedTraffic,
    ReplayTraffic,
    TrafficDriver,
    load_policy,
    make_traffic,
)
from sb3_psgail.traffic.ego import EGO_NAMES, Ego
from sb3_psgail.traffic.ego_observation import KINEMATICS_COLUMNS, KinematicsConfig, kinematics_table
from sb3_psgail.traffic.env import TrafficEnv
from sb3_psgail.traffic.vec_env import AT_FAULT_KINDS, COLLISION_KINDS, TrafficReward, TrafficVecEnv

__all__ = [
    "AT_FAULT_KINDS",
    "COLLISION_KINDS",
    "EGO_NAMES",
    "KINEMATICS_COLUMNS",
    "TRAFFIC_DRIVERS",
    "ConstantVelocityTraffic",
    "Ego",
    "IDMTraffic",
    "KinematicsConfig",
    "LearnedTraffic",
    "ReplayTraffic",
    "TrafficDriver",
    "TrafficEnv",
    "TrafficReward",
    "TrafficVecEnv",
    "kinematics_table",
    "load_policy",
    "make_traffic",
]
