"""Deprecated alias of :mod:`sb3_psgail.visualization` (moved there in 0.1.0; removed in 0.3).

Every name this module exported still resolves here, with a ``DeprecationWarning``; import them from
:mod:`sb3_psgail.visualization` (or ``render_rollout``, ``render_rollout_video`` and ``write_video`` from
:mod:`sb3_psgail.evaluation`) instead.
"""

from sb3_psgail._deprecation import moved_module

#: the ``__all__`` of the old module
_OLD_ALL = ("GHOST", "TEXT", "draw_text", "render_rollout", "render_rollout_video", "write_video")
__all__ = list(_OLD_ALL)

__getattr__, __dir__ = moved_module(
    "sb3_psgail.evaluation.render",
    "sb3_psgail.visualization",
    # the old module's other public names (it imported them from the renderer it drew with)
    names=(*_OLD_ALL, "COLLIDING", "LOGGED", "Boxes", "draw_frame", "road_raster", "vehicle_colour"),
)
