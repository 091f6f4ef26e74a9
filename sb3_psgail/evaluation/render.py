"""Deprecated alias of :mod:`sb3_psgail.visualization.rollout_view` (moved in 0.1.0; this alias goes in the next
release).

Every name this module exported still resolves here, through a module ``__getattr__`` (PEP 562) with a
``DeprecationWarning``; import them from :mod:`sb3_psgail.visualization` (or ``render_rollout``,
``render_rollout_video`` and ``write_video`` from :mod:`sb3_psgail.evaluation`) instead.
"""

from __future__ import annotations

import warnings
from typing import Any

from sb3_psgail.visualization import frame as _frame
from sb3_psgail.visualization import raster as _raster
from sb3_psgail.visualization import rollout_view as _rollout_view

#: old public name -> the module that holds it now
_MOVED = {
    **{name: _raster for name in ("COLLIDING", "GHOST", "LOGGED", "TEXT", "draw_text", "vehicle_colour")},
    **{name: _frame for name in ("Boxes", "draw_frame", "road_raster")},
    **{name: _rollout_view for name in ("render_rollout", "render_rollout_video", "write_video")},
}

#: the ``__all__`` of the old module
_OLD_ALL = ("GHOST", "TEXT", "draw_text", "render_rollout", "render_rollout_video", "write_video")
__all__ = list(_OLD_ALL)


def __getattr__(name: str) -> Any:
    module = _MOVED.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"sb3_psgail.evaluation.render is deprecated and will be removed in the next release; "
        f"import {name} from sb3_psgail.visualization instead",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(module, name)


def __dir__() -> list[str]:
    return sorted(_MOVED)
