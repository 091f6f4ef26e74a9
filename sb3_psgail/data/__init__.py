"""Real-data loaders (NGSIM raw, CommonRoad XML, synthetic) producing :class:`~sb3_psgail.datatypes.Scene` objects."""

from sb3_psgail.data.cache import clear_cache, default_cache_dir
from sb3_psgail.data.commonroad import load_commonroad
from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.ngsim.geometry import estimate_roadway, read_ngsim_geometry
from sb3_psgail.data.loading import (
    LoaderSpec,
    detect_format,
    load_scenes,
    register_loader,
    registered_formats,
    unregister_loader,
)
from sb3_psgail.data.ngsim import load_ngsim
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.data.synthetic import SyntheticConfig, generate_ngsim_file, synthetic_scenes

__all__ = [
    "ColumnError",
    "DataError",
    "FrameError",
    "GeometryError",
    "LoaderSpec",
    "Scene",
    "SyntheticConfig",
    "clear_cache",
    "default_cache_dir",
    "detect_format",
    "estimate_roadway",
    "generate_ngsim_file",
    "load_commonroad",
    "load_ngsim",
    "load_scenes",
    "read_ngsim_geometry",
    "register_loader",
    "registered_formats",
    "synthetic_scenes",
    "unregister_loader",
]
