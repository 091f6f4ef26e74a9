"""Top-down pictures of the traffic: one renderer for ``DrivingVecEnv.render()`` and the rollout GIF/MP4 videos.

It sits above the simulator (it reads simulator states and recordings) and the simulator never imports it.

- :mod:`~sb3_psgail.visualization.raster`: numpy raster primitives (palette and legend, canvas, world-to-pixel
  transform, polygons, lane ribbons, oriented boxes, text);
- :mod:`~sb3_psgail.visualization.frame`: one frame of a road and its vehicles (:func:`road_raster`,
  :func:`draw_frame`), shared by both views;
- :mod:`~sb3_psgail.visualization.state_view`: :func:`render_state`, a simulator state for ``env.render()``;
- :mod:`~sb3_psgail.visualization.rollout_view`: :func:`render_rollout` and :func:`write_video`, a rollout of
  ``evaluate`` as frames and as a GIF (the ``viz`` extra) or MP4 (the ``video`` extra).

Colours: road dark grey with light lane markings; vehicles replaying the log grey; controlled vehicles blue, yellow
while offroad, red in a collision (a replayed vehicle they hit is red too); the logged position of each controlled
vehicle as an orange outline ("ghost"). Every frame carries a legend of these colours.
"""

from sb3_psgail.visualization.frame import Boxes, RoadRaster, draw_frame, replayed_colours, road_raster
from sb3_psgail.visualization.raster import (
    BACKGROUND,
    COLLIDING,
    CONTROLLED,
    GHOST,
    LEGEND,
    LOGGED,
    MARKING,
    OFFROAD,
    ROAD,
    TEXT,
    PixelTransform,
    canvas,
    draw_legend,
    draw_segment,
    draw_text,
    fill_boxes,
    fill_disc,
    fill_polygon,
    fill_ribbon,
    rotate,
    vehicle_colour,
)
from sb3_psgail.visualization.rollout_view import render_rollout, render_rollout_video, write_video
from sb3_psgail.visualization.state_view import render_state

__all__ = [
    "BACKGROUND",
    "COLLIDING",
    "CONTROLLED",
    "GHOST",
    "LEGEND",
    "LOGGED",
    "MARKING",
    "OFFROAD",
    "ROAD",
    "TEXT",
    "Boxes",
    "PixelTransform",
    "RoadRaster",
    "canvas",
    "draw_frame",
    "draw_legend",
    "draw_segment",
    "draw_text",
    "fill_boxes",
    "fill_disc",
    "fill_polygon",
    "fill_ribbon",
    "render_rollout",
    "render_rollout_video",
    "render_state",
    "replayed_colours",
    "road_raster",
    "rotate",
    "vehicle_colour",
    "write_video",
]
