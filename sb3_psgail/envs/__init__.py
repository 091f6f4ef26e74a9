"""Environments: the slot-per-vehicle VecEnv and the single-agent gymnasium env (``sb3_psgail/NGSIM-v0``)."""

import gymnasium as gym

from sb3_psgail.envs.ray_env import RayDrivingVecEnv, make_ray_vec_env
from sb3_psgail.envs.single_agent import NGSIMEnv
from sb3_psgail.envs.sharded import ShardedDrivingVecEnv, derive_worker_seeds
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv
from sb3_psgail.envs.vec_env import DrivingVecEnv

if "sb3_psgail/NGSIM-v0" not in gym.registry:
    gym.register(id="sb3_psgail/NGSIM-v0", entry_point="sb3_psgail.envs.single_agent:NGSIMEnv")

__all__ = [
    "DrivingVecEnv",
    "NGSIMEnv",
    "RayDrivingVecEnv",
    "ShardedDrivingVecEnv",
    "SubprocDrivingVecEnv",
    "derive_worker_seeds",
    "make_ray_vec_env",
]
