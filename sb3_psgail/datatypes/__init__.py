"""The floor every layer stands on: roadway geometry, the scene container, the data errors and small array operations.

It imports nothing else of sb3-psgail, so loaders (:mod:`sb3_psgail.data`) and the simulator (:mod:`sb3_psgail.sim`)
can share these types without importing each other.
"""

from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.datatypes.operations import group_table, wrap_angle
from sb3_psgail.datatypes.roadway import Frenet, Lane, Roadway, RoadwayBatch
from sb3_psgail.datatypes.scene import DEFAULT_DT, Scene

__all__ = [
    "DEFAULT_DT",
    "ColumnError",
    "DataError",
    "FrameError",
    "Frenet",
    "GeometryError",
    "Lane",
    "Roadway",
    "RoadwayBatch",
    "Scene",
    "group_table",
    "wrap_angle",
]
