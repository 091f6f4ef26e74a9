"""Real-data loaders (NGSIM raw, CommonRoad XML, synthetic) producing :class:`Scene` objects."""

from sb3_psgail.data.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.scene import Scene

__all__ = ["ColumnError", "DataError", "FrameError", "GeometryError", "Scene"]
