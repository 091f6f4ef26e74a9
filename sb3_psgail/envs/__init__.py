"""Environments: the slot-per-vehicle VecEnv and the single-agent gymnasium env (``sb3_psgail/NGSIM-v0``).

The ids are registered by ``import sb3_psgail`` (see :mod:`sb3_psgail._registration`), which importing this package
also runs.
"""

from sb3_psgail.envs.ray_env import RayDrivingVecEnv, make_ray_vec_env
from sb3_psgail.envs.single_agent import NGSIMEnv
from sb3_psgail.envs.sharded import ShardedDrivingVecEnv, derive_worker_seeds
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv
from sb3_psgail.envs.vec_env import DrivingVecEnv

__all__ = [
    "DrivingVecEnv",
    "NGSIMEnv",
    "RayDrivingVecEnv",
    "ShardedDrivingVecEnv",
    "SubprocDrivingVecEnv",
    "derive_worker_seeds",
    "make_ray_vec_env",
]
