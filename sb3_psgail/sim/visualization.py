"""Deprecated alias of :mod:`sb3_psgail.visualization` (moved there in 0.1.0; removed in 0.3).

The simulator does not draw: the renderer now sits above it, in :mod:`sb3_psgail.visualization`. Every name this
module exported still resolves here, looked up when asked for (so the simulator package holds no import of the
visualisation package), with a ``DeprecationWarning``.
"""

from sb3_psgail._deprecation import moved_module

#: the names this module exported
_OLD_NAMES = (
    "BACKGROUND", "ROAD", "MARKING", "LOGGED", "CONTROLLED", "COLLIDING", "OFFROAD", "GHOST", "TEXT", "LEGEND",
    "draw_text", "draw_legend", "fill_boxes", "vehicle_colour", "Boxes", "RoadRaster", "road_raster", "draw_frame",
    "render_state",
)  # fmt: skip
__all__ = sorted(_OLD_NAMES)

__getattr__, __dir__ = moved_module("sb3_psgail.sim.visualization", "sb3_psgail.visualization", names=_OLD_NAMES)
