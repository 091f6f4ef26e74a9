"""NGSIM's file format in one place: units, the 18 columns of the raw ``trajectories-*.txt`` files, class codes.

Read by the loader (:mod:`sb3_psgail.data.ngsim.reader`), the geometry reader (:mod:`~sb3_psgail.data.ngsim.geometry`),
the writer (:mod:`~sb3_psgail.data.ngsim.writer`) and the synthetic generator (:mod:`sb3_psgail.data.synthetic`).
"""

from __future__ import annotations

#: International foot to metre (NGSIM positions, sizes and speeds are in feet and ft/s). Units: m/ft
FEET = 0.3048
#: The 18 columns of the original ``trajectories-*.txt`` files, in order.
TXT_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
#: Columns the loader uses (canonical spelling; the portal CSV writes ``v_length``).
CSV_REQUIRED = (
    "Vehicle_ID",
    "Frame_ID",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Vel",
    "Lane_ID",
)
#: Columns of :data:`TXT_COLUMNS` that hold integers (ids, counts, codes, the ms clock).
INT_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "v_Class", "Lane_ID", "Preceding", "Following")
#: NGSIM's Time_Headway where the follower is stopped (infinite headway). Units: s
NO_TIME_HEADWAY = 9999.99
#: NGSIM v_Class codes: 1 motorcycle, 2 auto, 3 truck.
CLASS_MOTORCYCLE, CLASS_CAR, CLASS_TRUCK = 1, 2, 3
