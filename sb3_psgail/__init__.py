"""sb3-psgail: PS-GAIL and GAIL driver models for highway traffic simulation, built on Stable-Baselines3."""

import os

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
from sb3_psgail.common.callbacks import PAPER_SCHEDULE, CurriculumCallback
from sb3_psgail.envs import DrivingVecEnv, NGSIMEnv
from sb3_psgail.sim.features import FEATURE_NAMES
from sb3_psgail.trpo_recurrent import MlpGruPolicy, RecurrentTRPO

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

__all__ = [
    "FEATURE_NAMES",
    "GAIL",
    "PAPER_SCHEDULE",
    "PSGAIL",
    "RAIL",
    "CurriculumCallback",
    "DrivingVecEnv",
    "MlpGruPolicy",
    "NGSIMEnv",
    "RecurrentTRPO",
    "__version__",
]
