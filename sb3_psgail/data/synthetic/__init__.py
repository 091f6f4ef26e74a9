"""Synthetic highway traffic written as an NGSIM raw ``trajectories-*.txt`` file: the default data needing no download.

A seeded, deterministic microsimulation of a straight multi-lane highway. Every vehicle is a driver-vehicle unit with
its own parameters: the Intelligent Driver Model (IDM) drives it along its lane, MOBIL decides its lane changes, and an
optional on-ramp on the right ends at ``ramp_end``, so its vehicles must merge left before it. The result is written
in the 18-column whitespace layout of the raw NGSIM files (feet, ft/s, Global_Time in ms), so that it goes through the
same loader (:func:`sb3_psgail.data.ngsim.load_ngsim`) as the real recordings.

Models (facts, not code, taken from the literature):

- IDM (Treiber, Hennecke & Helbing 2000):

  .. math:: \\dot v = a\\left[1 - (v / v_0)^\\delta - (s^*(v, \\Delta v) / s)^2\\right], \\quad
            s^* = s_0 + \\max\\left(0, vT + \\frac{v \\Delta v}{2\\sqrt{ab}}\\right)

  with the gap :math:`s` (bumper to bumper) and the approach rate :math:`\\Delta v = v - v_{lead}`. Default
  parameter ranges follow the calibrated values reported by Treiber & Kesting (Traffic Flow Dynamics, 2013, ch. 11):
  cars T ≈ 0.8–2 s, a ≈ 1–2 m/s², b ≈ 1.5–3 m/s², s0 ≈ 1–3 m, δ = 4; trucks slower and less agile.
- MOBIL (Kesting, Treiber & Helbing 2007): change lane when the new follower is not forced to brake harder than
  ``safe_decel`` and :math:`\\tilde a_c - a_c + p(\\tilde a_n - a_n + \\tilde a_o - a_o) > \\Delta a_{th}`.
- Lane changes take time: the vehicle moves sideways along a quintic (minimum-jerk) profile over 3–4 s at highway
  speed, lengthened at low speed so that the peak turn rate stays under ``max_lane_change_turn_rate`` (the heading
  therefore changes smoothly). A changing vehicle occupies its target lane from the start and its source lane until
  its body has left it, and it follows the leaders of both: this is what keeps IDM traffic free of collisions.
- The on-ramp: its vehicles must merge (MOBIL's safety test only, no incentive) between ``ramp_start`` and a point
  from which their centre still crosses into the main lane before ``ramp_end``; those that found no gap brake for a
  stop line ``ramp_stop_margin`` before the end. In the merge zone the ramp vehicles and the lane beside them adapt
  to each other where that needs only comfortable braking, and a merging vehicle and its new follower accept a
  shortened headway that relaxes back over ``relaxation_time`` (headway relaxation). Without these, merging in
  dense traffic needs gaps of about 100 m and the ramp jams.

Positions in the file are those of the *front centre* of each vehicle, as in NGSIM (Local_Y is the front bumper;
Local_X its lateral position from the left road edge, growing to the right; lane 1 is the leftmost lane, the ramp is
lane ``n_lanes + 1``). Global_X = Local_Y and Global_Y = -Local_X: the road runs along +x in a right-handed frame,
the same frame the loader uses (x = Local_Y, y = -Local_X, in metres). ``position_noise`` (default 0) adds white
measurement noise to the written positions only.

=================================================  ===================================================================
:mod:`~sb3_psgail.data.synthetic.config`           :class:`SyntheticConfig` and the driver populations
:mod:`~sb3_psgail.data.synthetic.traffic`          the microsimulation (IDM and MOBIL from :mod:`sb3_psgail.agents.idm`)
:mod:`~sb3_psgail.data.synthetic.writer`           its recording as NGSIM rows (:func:`simulate_traffic`), files and
                                                   scenes (:func:`synthetic_scenes`)
=================================================  ===================================================================
"""

from sb3_psgail.data.ngsim.constants import CLASS_CAR, CLASS_TRUCK, NO_TIME_HEADWAY
from sb3_psgail.data.ngsim.constants import FEET as FT
from sb3_psgail.data.ngsim.constants import TXT_COLUMNS as NGSIM_COLUMNS
from sb3_psgail.data.ngsim.writer import write_ngsim_txt
from sb3_psgail.data.synthetic.config import (
    FRAME_DT,
    GENERATOR_VERSION,
    TRUCKS,
    DriverDistribution,
    SyntheticConfig,
    TruncNormal,
)
from sb3_psgail.data.synthetic.writer import (
    MIN_TRACK_FRAMES,
    generate_ngsim_file,
    simulate_traffic,
    synthetic_roadway,
    synthetic_scenes,
)

# FT and NGSIM_COLUMNS are the names this module used before the NGSIM constants got one home
# (sb3_psgail.data.ngsim.constants: FEET, TXT_COLUMNS); they are the same objects.
__all__ = [
    "CLASS_CAR",
    "CLASS_TRUCK",
    "FRAME_DT",
    "FT",
    "GENERATOR_VERSION",
    "MIN_TRACK_FRAMES",
    "NGSIM_COLUMNS",
    "NO_TIME_HEADWAY",
    "TRUCKS",
    "DriverDistribution",
    "SyntheticConfig",
    "TruncNormal",
    "generate_ngsim_file",
    "simulate_traffic",
    "synthetic_roadway",
    "synthetic_scenes",
    "write_ngsim_txt",
]
