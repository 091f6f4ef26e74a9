"""NGSIM, together: the loader of the raw files, their lane geometry, the file format's constants and a writer.

=============================================  =======================================================================
:mod:`~sb3_psgail.data.ngsim.reader`           :func:`load_ngsim`: a raw txt or portal CSV file into scenes (every
                                               decision it takes is listed there); its parts: ``rows`` (layout,
                                               columns, value checks) and ``tracks`` (recordings, tracks, smoothing)
:mod:`~sb3_psgail.data.ngsim.geometry`         the NGSIM.jl centreline / boundary files, or lanes estimated from
                                               ``Lane_ID`` (:func:`read_ngsim_geometry`, :func:`estimate_roadway`)
:mod:`~sb3_psgail.data.ngsim.constants`        :data:`FEET`, the 18 columns :data:`TXT_COLUMNS`, class codes
:mod:`~sb3_psgail.data.ngsim.writer`           :func:`write_ngsim_txt`: rows back into the raw txt layout
=============================================  =======================================================================
"""

from sb3_psgail.data.ngsim.constants import (
    CLASS_CAR,
    CLASS_MOTORCYCLE,
    CLASS_TRUCK,
    CSV_REQUIRED,
    FEET,
    INT_COLUMNS,
    NO_TIME_HEADWAY,
    TXT_COLUMNS,
)
from sb3_psgail.data.ngsim.geometry import (
    DEFAULT_LANE_WIDTH,
    build_roadway_from_centerlines,
    estimate_roadway,
    lateral_offsets,
    read_ngsim_boundaries,
    read_ngsim_centerlines,
    read_ngsim_geometry,
)
from sb3_psgail.data.ngsim.reader import (
    CHECK_SAMPLE,
    DIRECTION_CHECK_SPEED,
    MAX_MEDIAN_OFFSET,
    SPEED_DISAGREEMENT_WARN,
    geometry_files,
    load_ngsim,
)
from sb3_psgail.data.ngsim.rows import MAX_ID, PLAUSIBLE_ANY_SIZE_M, PLAUSIBLE_SIZE_M, Layout, Units, sniff_ngsim_layout
from sb3_psgail.data.ngsim.tracks import CHUNK_CELLS, MAX_STEP, REUSE_GAP_FRAMES, TRACK_ID_STRIDE
from sb3_psgail.data.ngsim.writer import write_ngsim_txt

__all__ = [
    "CHECK_SAMPLE",
    "CHUNK_CELLS",
    "CLASS_CAR",
    "CLASS_MOTORCYCLE",
    "CLASS_TRUCK",
    "CSV_REQUIRED",
    "DEFAULT_LANE_WIDTH",
    "DIRECTION_CHECK_SPEED",
    "FEET",
    "INT_COLUMNS",
    "MAX_ID",
    "MAX_MEDIAN_OFFSET",
    "MAX_STEP",
    "NO_TIME_HEADWAY",
    "PLAUSIBLE_ANY_SIZE_M",
    "PLAUSIBLE_SIZE_M",
    "REUSE_GAP_FRAMES",
    "SPEED_DISAGREEMENT_WARN",
    "TRACK_ID_STRIDE",
    "TXT_COLUMNS",
    "Layout",
    "Units",
    "build_roadway_from_centerlines",
    "estimate_roadway",
    "geometry_files",
    "lateral_offsets",
    "load_ngsim",
    "read_ngsim_boundaries",
    "read_ngsim_centerlines",
    "read_ngsim_geometry",
    "sniff_ngsim_layout",
    "write_ngsim_txt",
]
