"""Real-data loaders (NGSIM raw, CommonRoad XML, synthetic) producing :class:`Scene` objects, and expert extraction."""

from sb3_psgail.data.cache import clear_cache, default_cache_dir
from sb3_psgail.data.commonroad import load_commonroad
from sb3_psgail.data.demonstrations import (
    Demonstration,
    extract_demonstrations,
    stack_demonstrations,
    to_imitation_trajectories,
)
from sb3_psgail.data.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.geometry import estimate_roadway, read_ngsim_geometry
from sb3_psgail.data.loading import detect_format, load_scenes
from sb3_psgail.data.ngsim import load_ngsim
from sb3_psgail.data.scene import Scene
from sb3_psgail.data.synthetic import SyntheticConfig, generate_ngsim_file, synthetic_scenes

__all__ = [
    "ColumnError",
    "DataError",
    "Demonstration",
    "FrameError",
    "GeometryError",
    "Scene",
    "SyntheticConfig",
    "clear_cache",
    "default_cache_dir",
    "detect_format",
    "estimate_roadway",
    "extract_demonstrations",
    "generate_ngsim_file",
    "load_commonroad",
    "load_ngsim",
    "load_scenes",
    "read_ngsim_geometry",
    "stack_demonstrations",
    "synthetic_scenes",
    "to_imitation_trajectories",
]
