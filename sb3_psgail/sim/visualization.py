"""Deprecated alias of :mod:`sb3_psgail.visualization` (moved there in 0.1.0; this alias goes in the next release).

The simulator does not draw: the renderer now sits above it, in :mod:`sb3_psgail.visualization`. Every name this
module exported still resolves here, lazily through a module ``__getattr__`` (PEP 562) with a ``DeprecationWarning``,
so that the simulator package holds no import of the visualisation package.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

#: old public name -> the module that holds it now
_MOVED: dict[str, str] = {
    **dict.fromkeys(
        (
            "BACKGROUND", "ROAD", "MARKING", "LOGGED", "CONTROLLED", "COLLIDING", "OFFROAD", "GHOST", "TEXT", "LEGEND",
            "draw_text", "draw_legend", "fill_boxes", "vehicle_colour",
        ),
        "sb3_psgail.visualization.raster",
    ),
    **dict.fromkeys(("Boxes", "RoadRaster", "road_raster", "draw_frame"), "sb3_psgail.visualization.frame"),
    "render_state": "sb3_psgail.visualization.state_view",
}  # fmt: skip

__all__ = sorted(_MOVED)


def __getattr__(name: str) -> Any:
    target = _MOVED.get(name)
    if target is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"sb3_psgail.sim.visualization is deprecated and will be removed in the next release; "
        f"import {name} from sb3_psgail.visualization instead",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module(target), name)


def __dir__() -> list[str]:
    return sorted(_MOVED)
