"""sb3-psgail: PS-GAIL and GAIL driver models for highway traffic simulation, built on Stable-Baselines3.

The algorithms and environments are loaded on first use (PEP 562), so ``import sb3_psgail.sim`` or
``import sb3_psgail.data`` needs neither torch nor Stable-Baselines3. The gymnasium ids (``sb3_psgail/NGSIM-v0``,
``sb3_psgail/Traffic-v0``) are registered on import, by their string entry points.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from sb3_psgail._registration import register_envs
from sb3_psgail._version import __version__

# string entry points only: gymnasium.make("sb3_psgail/NGSIM-v0") works after `import sb3_psgail`, without torch
register_envs()

# public name -> the module that defines it
_LAZY = {
    "FEATURE_NAMES": "sb3_psgail.sim.features",
    "GAIL": "sb3_psgail.adversarial",
    "PAPER_SCHEDULE": "sb3_psgail.common.callbacks",
    "PSGAIL": "sb3_psgail.adversarial",
    "RAIL": "sb3_psgail.adversarial",
    "CurriculumCallback": "sb3_psgail.common.callbacks",
    "DrivingVecEnv": "sb3_psgail.envs",
    "MlpGruPolicy": "sb3_psgail.trpo_recurrent",
    "NGSIMEnv": "sb3_psgail.envs",
    "TrafficEnv": "sb3_psgail.traffic",
    "TrafficVecEnv": "sb3_psgail.traffic",
    "RecurrentTRPO": "sb3_psgail.trpo_recurrent",
}

if TYPE_CHECKING:
    from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
    from sb3_psgail.common.callbacks import PAPER_SCHEDULE, CurriculumCallback
    from sb3_psgail.envs import DrivingVecEnv, NGSIMEnv
    from sb3_psgail.sim.features import FEATURE_NAMES
    from sb3_psgail.traffic import TrafficEnv, TrafficVecEnv
    from sb3_psgail.trpo_recurrent import MlpGruPolicy, RecurrentTRPO


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'sb3_psgail' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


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
    "TrafficEnv",
    "TrafficVecEnv",
    "__version__",
]
