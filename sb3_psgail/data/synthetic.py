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
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sb3_psgail.datatypes.roadway import Lane, Roadway

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene

#: Feet to metres (NGSIM files are in feet). Units: m/ft
FT = 0.3048
#: Frame period of NGSIM and of this generator (10 Hz). Units: s
FRAME_DT = 0.1
#: Bump when the simulation changes, so that cached files of an older generator are not reused.
GENERATOR_VERSION = 1
#: The 18 columns of the raw NGSIM ``trajectories-*.txt`` files, in file order.
NGSIM_COLUMNS = tuple(
    "Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length v_Width v_Class v_Vel v_Acc "
    "Lane_ID Preceding Following Space_Headway Time_Headway".split()
)
_INT_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "v_Class", "Lane_ID", "Preceding", "Following")
#: One printf format per column: 1 mm-ish for positions (ft, 3 decimals), 0.01 for sizes, speeds and headways.
_ROW_FORMAT = "%d %d %d %d %.3f %.3f %.3f %.3f %.2f %.2f %d %.2f %.2f %d %d %d %.2f %.2f\n"
#: NGSIM's Time_Headway where the follower is stopped (infinite headway). Units: s
NO_TIME_HEADWAY = 9999.99
#: NGSIM v_Class codes.
CLASS_CAR, CLASS_TRUCK = 2, 3
#: Peak of the second derivative of the minimum-jerk profile 10τ³ − 15τ⁴ + 6τ⁵ (reached at τ = 1/2 ± √3/6).
_QUINTIC_PEAK_CURVATURE = 10.0 / math.sqrt(3.0)
#: Vehicles seen in fewer frames than this are not written (one frame has no motion; the loader rejects it).
MIN_TRACK_FRAMES = 2
#: Below this speed a vehicle does not start a discretionary lane change. Units: m/s
_MIN_LANE_CHANGE_SPEED = 1.0


@dataclass(frozen=True)
class TruncNormal:
    """A normal distribution truncated to ``[low, high]`` (sampled by rejection, so no point mass at the bounds).

    :param mean: mean before truncation, within ``[low, high]``
    :param std: standard deviation before truncation, >= 0 (0 gives the constant ``mean``)
    :param low: smallest value drawn
    :param high: largest value drawn
    """

    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(float(x)) for x in (self.mean, self.std, self.low, self.high)):
            raise ValueError(f"{self}: all fields must be finite")
        if self.std < 0:
            raise ValueError(f"{self}: std must be >= 0")
        if not self.low <= self.mean <= self.high:
            raise ValueError(f"{self}: expected low <= mean <= high")
        if self.std > 0 and self.mass() < 1e-3:
            raise ValueError(f"{self}: [low, high] holds {self.mass():.2e} of the mass, too little to sample")

    def mass(self) -> float:
        """Probability of ``[low, high]`` under the untruncated normal."""
        if self.std == 0:
            return 1.0
        z = (np.array([self.low, self.high]) - self.mean) / (self.std * math.sqrt(2.0))
        return 0.5 * (math.erf(z[1]) - math.erf(z[0]))

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` values.

        :param rng: the random generator
        :param n: how many
        :return: (n,) float64 values in ``[low, high]``
        """
        if self.std == 0 or self.low == self.high:
            return np.full(n, float(self.mean))
        out = rng.normal(self.mean, self.std, n)
        bad = (out < self.low) | (out > self.high)
        while bad.any():  # a handful of rounds: the mass of [low, high] is >= 1e-3 and usually > 0.9
            out[bad] = rng.normal(self.mean, self.std, int(bad.sum()))
            bad = (out < self.low) | (out > self.high)
        return out


@dataclass(frozen=True)
class DriverDistribution:
    """The population of one vehicle class: IDM and MOBIL parameters and body size, each drawn per driver.

    The defaults are passenger cars; :meth:`truck` gives heavy vehicles.
    """

    desired_speed: TruncNormal = TruncNormal(30.0, 3.5, 22.0, 38.0)
    """IDM v0. Units: m/s"""
    time_headway: TruncNormal = TruncNormal(1.2, 0.25, 0.8, 2.0)
    """IDM T. Units: s"""
    max_accel: TruncNormal = TruncNormal(1.4, 0.3, 0.8, 2.2)
    """IDM a. Units: m/s²"""
    comfortable_decel: TruncNormal = TruncNormal(2.0, 0.4, 1.2, 3.0)
    """IDM b. Units: m/s²"""
    min_gap: TruncNormal = TruncNormal(2.0, 0.4, 1.0, 3.0)
    """IDM s0, the gap kept when stopped. Units: m"""
    accel_exponent: TruncNormal = TruncNormal(4.0, 0.0, 4.0, 4.0)
    """IDM δ (dimensionless; 4 is the usual value)."""
    politeness: TruncNormal = TruncNormal(0.3, 0.15, 0.0, 0.8)
    """MOBIL p: weight of the followers' acceleration changes (0 selfish, 1 altruistic)."""
    lane_change_duration: TruncNormal = TruncNormal(3.5, 0.3, 3.0, 4.0)
    """Duration of the sideways motion at highway speed. Units: s"""
    length: TruncNormal = TruncNormal(4.6, 0.45, 3.6, 5.8)
    """Body length. Units: m"""
    width: TruncNormal = TruncNormal(1.85, 0.1, 1.6, 2.1)
    """Body width. Units: m"""

    @classmethod
    def truck(cls) -> DriverDistribution:
        """Heavy vehicles: slower, longer headways, less agile, 7.5–19 m long and about 2.5 m wide."""
        return cls(
            desired_speed=TruncNormal(24.0, 1.5, 20.0, 27.0),
            time_headway=TruncNormal(1.6, 0.25, 1.2, 2.2),
            max_accel=TruncNormal(0.8, 0.15, 0.5, 1.2),
            comfortable_decel=TruncNormal(1.8, 0.3, 1.2, 2.5),
            min_gap=TruncNormal(2.5, 0.4, 1.5, 3.5),
            politeness=TruncNormal(0.5, 0.15, 0.1, 0.9),
            lane_change_duration=TruncNormal(3.8, 0.2, 3.3, 4.0),
            length=TruncNormal(13.0, 3.5, 7.5, 19.0),
            width=TruncNormal(2.5, 0.05, 2.4, 2.6),
        )

    def check(self, name: str, lane_width: float) -> None:
        """Raise a ValueError naming ``name`` where a parameter range is not physical.

        :param name: the config field holding this distribution (for the message)
        :param lane_width: lane width the vehicles must fit in. Units: m
        """
        for field_name in ("desired_speed", "time_headway", "max_accel", "comfortable_decel", "accel_exponent"):
            d = getattr(self, field_name)
            if d.low <= 0:
                raise ValueError(f"SyntheticConfig.{name}.{field_name} must be > 0, got low={d.low}")
        if self.min_gap.low < 0:
            raise ValueError(f"SyntheticConfig.{name}.min_gap must be >= 0 m, got low={self.min_gap.low}")
        if self.politeness.low < 0:
            raise ValueError(f"SyntheticConfig.{name}.politeness must be >= 0, got low={self.politeness.low}")
        if self.lane_change_duration.low <= 0:
            raise ValueError(
                f"SyntheticConfig.{name}.lane_change_duration must be > 0 s, got low={self.lane_change_duration.low}"
            )
        if self.length.low <= 0 or self.width.low <= 0:
            raise ValueError(f"SyntheticConfig.{name}: length and width must be > 0 m")
        if self.width.high >= lane_width:
            raise ValueError(
                f"SyntheticConfig.{name}.width must stay below lane_width={lane_width} m, got high={self.width.high}"
            )


#: The default heavy-vehicle population.
TRUCKS = DriverDistribution.truck()


@dataclass(frozen=True)
class SyntheticConfig:
    """Settings of the synthetic highway. Distances are along the road from the upstream end of the recorded section.

    Presets: :meth:`small` (20 s on three lanes, for tests) and :meth:`large` (a dense recording with more than 100
    vehicles present through a whole 20 s window).
    """

    n_lanes: int = 5
    """Main lanes (lane 1 leftmost); the ramp, if any, is lane ``n_lanes + 1``."""
    lane_width: float = 3.66
    """Units: m (12 ft, as on US-101 and I-80)"""
    road_length: float = 600.0
    """Length of the recorded section. Units: m"""
    duration: float = 60.0
    """Recorded time. Units: s"""
    warmup: float = 30.0
    """Simulated time before the recording starts, so that the traffic has settled. Units: s"""
    upstream_buffer: float = 100.0
    """Simulated road before the recorded section, where vehicles enter. Units: m"""
    downstream_buffer: float = 150.0
    """Simulated road after the recorded section, so that leaving vehicles see traffic ahead. Units: m"""
    inflow: float = 0.45
    """Demand per main lane (vehicles queue upstream when there is no room). Units: veh/s"""
    min_entry_headway: float = 1.0
    """Smallest time between two arrivals in one lane (arrivals are a shifted Poisson process). Units: s"""
    initial_density: float | None = None
    """Vehicles per main lane placed at the start of the warm-up; None derives it from inflow and desired speed.
    Units: veh/km"""
    truck_fraction: float = 0.06
    """Share of heavy vehicles."""
    car: DriverDistribution = DriverDistribution()
    """Population of passenger cars."""
    truck: DriverDistribution = TRUCKS
    """Population of heavy vehicles."""
    lane_change_threshold: float = 0.2
    """MOBIL Δa_th: the advantage a lane change must bring. Units: m/s²"""
    safe_decel: float = 4.0
    """MOBIL b_safe: the hardest braking a lane change may impose on the new follower (and the changer). Units: m/s²"""
    min_lane_change_gap: float = 2.0
    """Smallest bumper-to-bumper gap, ahead and behind, accepted in the target lane. Units: m"""
    lane_change_cooldown: float = 4.0
    """Time after a lane change ends before the next may start. Units: s"""
    max_lane_change_turn_rate: float = 0.12
    """Lane changes are lengthened at low speed so their peak turn rate stays below this. Units: rad/s"""
    max_lane_change_heading: float = 0.3
    """... and, at very low speed, so that the heading relative to the lane stays below this. Units: rad"""
    on_ramp: bool = False
    """Add a merge lane on the right that ends at ``ramp_end``."""
    ramp_inflow: float = 0.15
    """Demand on the ramp. Units: veh/s"""
    ramp_start: float = 50.0
    """Where ramp vehicles may start merging. Units: m"""
    ramp_end: float = 250.0
    """Where the ramp lane ends; a ramp vehicle's centre must have left it before. Units: m"""
    merge_courtesy: bool = True
    """Vehicles beside the ramp make room for ramp vehicles ahead, and ramp vehicles match the speed beside them,
    whenever that needs no more than comfortable braking."""
    merge_headway_factor: float = 0.5
    """A merging ramp vehicle and its new follower accept this fraction of their time headway T, then relax back
    (headway relaxation, as in Laval & Leclercq 2008 and Schakel et al. 2012's LMRS); 1 disables it."""
    relaxation_time: float = 10.0
    """Time for a reduced headway to relax back to T. Units: s"""
    ramp_stop_margin: float = 20.0
    """Ramp vehicles that found no gap stop this far before ``ramp_end``, leaving room to merge from rest. Units: m"""
    max_decel: float = 9.0
    """Physical braking limit applied to the IDM output. Units: m/s²"""
    substeps: int = 1
    """Simulation steps per 0.1 s frame."""
    position_noise: float = 0.0
    """Standard deviation of white noise added to the written Local_X/Local_Y (0: exact); Lane_ID, v_Vel and v_Acc
    stay those of the noise-free motion. Units: m"""
    start_time_ms: int = 1_118_846_980_000
    """Global_Time of the first recorded frame (13 digits). Units: ms since the epoch"""
    first_frame: int = 1
    """Frame_ID of the first recorded frame."""
    seed: int = 0
    """Seed of every random draw: the same config gives the same file, byte for byte (same platform)."""

    def __post_init__(self) -> None:  # noqa: C901 (one flat list of independent checks)
        def fail(name: str, expected: str, value: Any) -> None:
            raise ValueError(f"SyntheticConfig.{name} must be {expected}, got {value!r}")

        if isinstance(self.n_lanes, bool) or not isinstance(self.n_lanes, int | np.integer) or not 1 <= self.n_lanes <= 12:
            fail("n_lanes", "an int in [1, 12]", self.n_lanes)
        if not 2.0 <= self.lane_width <= 6.0:
            fail("lane_width", "in [2, 6] m", self.lane_width)
        for name in ("road_length", "duration"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                fail(name, "finite and > 0", getattr(self, name))
        for name in ("warmup", "upstream_buffer", "downstream_buffer", "lane_change_cooldown", "position_noise"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                fail(name, "finite and >= 0", getattr(self, name))
        if not self.min_entry_headway > 0:
            fail("min_entry_headway", "> 0 s", self.min_entry_headway)
        for name in ("inflow", "ramp_inflow"):
            q = getattr(self, name)
            if not 0 <= q < 1.0 / self.min_entry_headway:
                fail(name, f"in [0, 1 / min_entry_headway = {1.0 / self.min_entry_headway:.3g}) veh/s", q)
        if self.initial_density is not None and not 0 <= self.initial_density <= 150:
            fail("initial_density", "None or in [0, 150] veh/km", self.initial_density)
        if not 0 <= self.truck_fraction <= 1:
            fail("truck_fraction", "in [0, 1]", self.truck_fraction)
        for name in ("on_ramp", "merge_courtesy"):
            if not isinstance(getattr(self, name), bool):
                fail(name, "a bool", getattr(self, name))
        for name in ("car", "truck"):
            if not isinstance(getattr(self, name), DriverDistribution):
                fail(name, "a DriverDistribution", getattr(self, name))
            getattr(self, name).check(name, self.lane_width)
        for name in ("lane_change_threshold", "min_lane_change_gap"):
            if not getattr(self, name) >= 0:
                fail(name, ">= 0", getattr(self, name))
        if not 0 < self.merge_headway_factor <= 1:
            fail("merge_headway_factor", "in (0, 1]", self.merge_headway_factor)
        if not 0 < self.max_lane_change_heading < 1.0:
            fail("max_lane_change_heading", "in (0, 1) rad", self.max_lane_change_heading)
        for name in ("safe_decel", "max_lane_change_turn_rate", "max_decel", "relaxation_time"):
            if not getattr(self, name) > 0:
                fail(name, "> 0", getattr(self, name))
        if self.on_ramp:
            if not 0 <= self.ramp_start < self.ramp_end <= self.road_length:
                fail("ramp_start/ramp_end", f"0 <= ramp_start < ramp_end <= road_length={self.road_length}",
                     (self.ramp_start, self.ramp_end))  # fmt: skip
            if not 0 < self.ramp_stop_margin < self.ramp_end + self.upstream_buffer:
                fail("ramp_stop_margin", "> 0 m and shorter than the ramp", self.ramp_stop_margin)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int | np.integer) or not 1 <= self.substeps <= 20:
            fail("substeps", "an int in [1, 20]", self.substeps)
        if not (isinstance(self.start_time_ms, int | np.integer) and 10**12 <= self.start_time_ms < 10**13):
            fail("start_time_ms", "a 13-digit int (ms since the epoch)", self.start_time_ms)
        if not (isinstance(self.first_frame, int | np.integer) and self.first_frame >= 0):
            fail("first_frame", "an int >= 0", self.first_frame)
        if isinstance(self.seed, bool) or not (isinstance(self.seed, int | np.integer) and self.seed >= 0):
            fail("seed", "an int >= 0", self.seed)

    @classmethod
    def small(cls, **overrides: Any) -> SyntheticConfig:
        """Three lanes, 300 m, 20 s of moderate traffic: generates in well under a second, for tests.

        :param overrides: fields to change
        :return: the config
        """
        kw: dict[str, Any] = dict(n_lanes=3, road_length=300.0, duration=20.0, warmup=20.0, inflow=0.45,
                                  upstream_buffer=60.0, downstream_buffer=100.0)  # fmt: skip
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def large(cls, **overrides: Any) -> SyntheticConfig:
        """Dense five-lane traffic with an on-ramp over 1.2 km: more than 100 vehicles stay in view for 20 s.

        Speeds are those of a busy urban freeway (desired about 21 m/s for cars), so that vehicles stay in the
        recorded section long enough; the merge adds a bottleneck, as on US-101.

        :param overrides: fields to change
        :return: the config
        """
        car = DriverDistribution(desired_speed=TruncNormal(21.0, 3.0, 14.0, 29.0))
        truck = dataclasses.replace(DriverDistribution.truck(), desired_speed=TruncNormal(18.0, 1.5, 14.0, 22.0))
        kw: dict[str, Any] = dict(n_lanes=5, road_length=1200.0, duration=60.0, warmup=40.0, inflow=0.55, car=car,
                                  truck=truck, on_ramp=True, ramp_start=100.0, ramp_end=400.0, ramp_inflow=0.2)  # fmt: skip
        kw.update(overrides)
        return cls(**kw)

    @property
    def n_total_lanes(self) -> int:
        """Main lanes plus the ramp."""
        return self.n_lanes + int(self.on_ramp)

    def digest(self) -> str:
        """Short hash of the config and the generator version, to name cached files."""
        text = f"v{GENERATOR_VERSION}:{self!r}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------------------------------------------------
# simulation

#: Per-vehicle state: name -> dtype. Rows are vehicles currently on the simulated road, in no particular order.
_STATE = {
    "vid": np.int64,
    "cls": np.int64,
    "length": np.float64,  # Units: m
    "width": np.float64,  # Units: m
    "v0": np.float64,  # Units: m/s
    "T": np.float64,  # Units: s
    "a": np.float64,  # Units: m/s²
    "b": np.float64,  # Units: m/s²
    "sqrt_ab": np.float64,  # Units: m/s²
    "s0": np.float64,  # Units: m
    "delta": np.float64,
    "p": np.float64,
    "lc_time": np.float64,  # Units: s
    "s": np.float64,  # front bumper along the road. Units: m
    "v": np.float64,  # longitudinal speed. Units: m/s
    "d": np.float64,  # front-centre lateral position from the left road edge, growing right. Units: m
    "vd": np.float64,  # lateral speed, growing right. Units: m/s
    "lane": np.int64,  # lane driven in, or changed into (0 = leftmost)
    "src": np.int64,  # lane being left during a lane change, -1 otherwise
    "tau": np.float64,  # lane-change progress in [0, 1]
    "cooldown": np.float64,  # Units: s
    "speed_prev": np.float64,  # speed at the previous frame. Units: m/s
    "t_scale": np.float64,  # fraction of T currently accepted (headway relaxation after a merge)
}
#: State field -> DriverDistribution field it is drawn from.
_DRIVER_FIELDS = dict(
    v0="desired_speed", T="time_headway", a="max_accel", b="comfortable_decel", s0="min_gap", delta="accel_exponent",
    p="politeness", lc_time="lane_change_duration", length="length", width="width",
)  # fmt: skip


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile p(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivative, for τ in [0, 1]."""
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class _Traffic:
    """The simulation state and its step; internal to :func:`simulate_traffic`."""

    def __init__(self, config: SyntheticConfig) -> None:
        c = self.c = config
        sim_seq, noise_seq = np.random.SeedSequence(c.seed).spawn(2)
        self.rng = np.random.default_rng(sim_seq)
        self.noise_rng = np.random.default_rng(noise_seq)
        self.ramp = c.n_lanes if c.on_ramp else -1
        self.s_min = -c.upstream_buffer  # Units: m
        self.s_max = c.road_length + c.downstream_buffer  # Units: m
        self.stop_line = c.ramp_end - c.ramp_stop_margin  # Units: m
        self.dt = FRAME_DT / c.substeps  # Units: s
        # lane-change progress rate bound: peak lateral accel W p''max rate² over v is the turn rate. Units: m·s/rad
        self.turn_k = _QUINTIC_PEAK_CURVATURE * c.lane_width / c.max_lane_change_turn_rate
        # heading bound: peak lateral speed 1.875 W rate over v is tan(heading). Units: 1/m
        self.heading_k = math.tan(c.max_lane_change_heading) / (1.875 * c.lane_width)
        self.delta4 = {float(d.accel_exponent.low) for d in (c.car, c.truck)} == {4.0} and all(
            d.accel_exponent.high == 4.0 for d in (c.car, c.truck)
        )
        self.key_stride = 10.0 * (self.s_max - self.s_min + 1.0)  # lanes are sorted as lane * stride + s
        self.st: dict[str, np.ndarray] = {k: np.zeros(0, dtype=t) for k, t in _STATE.items()}
        self.next_id = 1
        self._make_demand()
        self._place_initial()
        self.rows: list[tuple[np.ndarray, ...]] = []

    # -- drivers --------------------------------------------------------------------------------------------------
    def _draw(self, n: int) -> dict[str, np.ndarray]:
        """Draw ``n`` drivers (class, IDM/MOBIL parameters, size), each field (n,)."""
        truck = self.rng.random(n) < self.c.truck_fraction
        car_draw = {k: getattr(self.c.car, f).sample(self.rng, n) for k, f in _DRIVER_FIELDS.items()}
        truck_draw = {k: getattr(self.c.truck, f).sample(self.rng, n) for k, f in _DRIVER_FIELDS.items()}
        out = {k: np.where(truck, truck_draw[k], car_draw[k]) for k in _DRIVER_FIELDS}
        out["cls"] = np.where(truck, CLASS_TRUCK, CLASS_CAR)
        out["sqrt_ab"] = np.sqrt(out["a"] * out["b"])
        return out

    def _append(self, drivers: dict[str, np.ndarray], s: np.ndarray, v: np.ndarray, lane: np.ndarray) -> None:
        """Add vehicles to the road at front position ``s`` with speed ``v``, centred in ``lane``."""
        n = len(s)
        new = dict(drivers)
        new.update(
            vid=np.arange(self.next_id, self.next_id + n),
            s=s,
            v=v,
            d=(lane + 0.5) * self.c.lane_width,
            vd=np.zeros(n),
            lane=lane,
            src=np.full(n, -1),
            tau=np.zeros(n),
            cooldown=np.zeros(n),
            speed_prev=v,
            t_scale=np.ones(n),
        )
        self.next_id += n
        for k, t in _STATE.items():
            self.st[k] = np.concatenate([self.st[k], np.asarray(new[k], dtype=t)])

    def _make_demand(self) -> None:
        """Arrival times and drivers of every entry lane, drawn up front so that demand does not depend on traffic."""
        c = self.c
        lanes = list(range(c.n_lanes)) + ([self.ramp] if c.on_ramp else [])
        rates = [c.inflow] * c.n_lanes + ([c.ramp_inflow] if c.on_ramp else [])
        t_end = c.duration + FRAME_DT
        times, lane_of = [], []
        for lane, q in zip(lanes, rates, strict=True):  # setup, once per lane
            if q <= 0:
                continue
            n = int((c.warmup + t_end) * q * 1.5) + 10
            t = -c.warmup + np.cumsum(c.min_entry_headway + self.rng.exponential(1.0 / q - c.min_entry_headway, n))
            while t[-1] < t_end:
                more = c.min_entry_headway + self.rng.exponential(1.0 / q - c.min_entry_headway, n)
                t = np.concatenate([t, t[-1] + np.cumsum(more)])
            t = t[t < t_end]
            times.append(t)
            lane_of.append(np.full(len(t), lane))
        n_lanes_total = c.n_total_lanes
        self.q_time = np.concatenate(times) if times else np.zeros(0)
        q_lane = np.concatenate(lane_of) if lane_of else np.zeros(0, dtype=np.int64)
        order = np.lexsort((self.q_time, q_lane))
        self.q_time, q_lane = self.q_time[order], q_lane[order]
        self.q_drivers = self._draw(len(self.q_time))
        self.q_start = np.searchsorted(q_lane, np.arange(n_lanes_total))
        self.q_end = np.searchsorted(q_lane, np.arange(n_lanes_total), side="right")
        self.q_next = self.q_start.copy()

    def _place_initial(self) -> None:
        """Fill the main lanes at the start of the warm-up at a uniform density, each vehicle at a safe gap."""
        c = self.c
        mean_v0 = (1 - c.truck_fraction) * c.car.desired_speed.mean + c.truck_fraction * c.truck.desired_speed.mean
        density = c.initial_density / 1000.0 if c.initial_density is not None else c.inflow / mean_v0  # Units: veh/m
        if density <= 0:
            return
        span = self.s_max - self.s_min
        per_lane = int(span * density) + 1
        n = per_lane * c.n_lanes
        drv = self._draw(n)
        lane = np.repeat(np.arange(c.n_lanes), per_lane)
        v = np.minimum(drv["v0"], 0.9 * mean_v0)
        # front of each vehicle behind the previous one of its lane: at least the leader's length plus the IDM gap
        lead_len = np.roll(drv["length"], 1)
        step = np.maximum(self.rng.uniform(0.7, 1.3, n) / density, lead_len + drv["s0"] + drv["T"] * v)
        step[np.arange(c.n_lanes) * per_lane] = self.rng.uniform(0.0, 1.0 / density, c.n_lanes)
        s = self.s_max - (np.cumsum(step.reshape(c.n_lanes, per_lane), axis=1)).ravel()
        keep = s - drv["length"] >= self.s_min
        self._append({k: a[keep] for k, a in drv.items()}, s[keep], v[keep], lane[keep])

    # -- lanes ----------------------------------------------------------------------------------------------------
    def _occupancy(self) -> tuple[np.ndarray, np.ndarray]:
        """Every (lane, vehicle) pair where the vehicle's body is, sorted by lane then position.

        A changing vehicle is listed in its target lane from the start and in its source lane while its body still
        overlaps it, so followers in both lanes see it.

        :return: ``(lane, vehicle)``, each (num_entries,) int64
        """
        st = self.st
        changing = st["src"] >= 0
        src_centre = (st["src"] + 0.5) * self.c.lane_width
        overlap = changing & (np.abs(st["d"] - src_centre) < 0.5 * (self.c.lane_width + st["width"]))
        veh = np.concatenate([np.arange(len(st["s"])), np.flatnonzero(overlap)])
        lane = np.concatenate([st["lane"], st["src"][overlap]])
        order = np.lexsort((st["s"][veh], lane))
        return lane[order], veh[order]

    def _idm(self, i: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, t_scale: np.ndarray | None = None) -> np.ndarray:
        """IDM acceleration of vehicles ``i`` behind a leader at bumper gap ``gap`` (inf: free road) moving at ``v_lead``.

        ``t_scale`` overrides the vehicles' current headway fraction (used to judge a merge at the relaxed headway).
        """
        st = self.st
        v = st["v"][i]
        T = st["T"][i] * (st["t_scale"][i] if t_scale is None else t_scale)
        s_star = st["s0"][i] + np.maximum(0.0, v * T + v * (v - v_lead) / (2.0 * st["sqrt_ab"][i]))
        r = v / st["v0"][i]
        if self.delta4:  # plain products: bit-identical on every CPU, unlike a SIMD pow
            r2 = r * r
            free = 1.0 - r2 * r2
        else:
            free = 1.0 - r ** st["delta"][i]
        inter = s_star / np.maximum(gap, 0.01)
        return st["a"][i] * (free - inter * inter)

    def _accelerations(self, el: np.ndarray, ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """IDM accelerations per occupancy entry and per vehicle (the most restrictive of its lanes).

        :return: ``(acc_entry, acc)``: (num_entries,) and (num_vehicles,). Units: m/s²
        """
        st = self.st
        lead = np.full(len(ev), -1)
        same = el[1:] == el[:-1]
        lead[:-1] = np.where(same, ev[1:], -1)
        has = lead >= 0
        li = np.where(has, lead, 0)
        gap = np.where(has, st["s"][li] - st["length"][li] - st["s"][ev], np.inf)
        acc_e = self._idm(ev, gap, np.where(has, st["v"][li], st["v"][ev]))
        if self.ramp >= 0:
            # ramp vehicles that have not started merging brake for the stop line before the end of the ramp
            waiting = (el == self.ramp) & (st["lane"][ev] == self.ramp)
            if waiting.any():
                w = np.flatnonzero(waiting)
                acc_e[w] = np.minimum(acc_e[w], self._idm(ev[w], self.stop_line - st["s"][ev[w]], np.zeros(len(w))))
            if self.c.merge_courtesy:
                self._merge_cooperation(el, ev, acc_e)
        acc = np.full(len(st["s"]), np.inf)
        np.minimum.at(acc, ev, acc_e)
        return acc_e, np.maximum(acc, -self.c.max_decel)

    def _merge_cooperation(self, el: np.ndarray, ev: np.ndarray, acc_e: np.ndarray) -> None:
        """Ramp vehicles in the merge zone and the lane beside them adapt to each other (updates ``acc_e`` in place).

        Each vehicle beside the ramp also follows the next waiting ramp vehicle ahead (courtesy), and each waiting
        ramp vehicle also follows the next vehicle ahead beside it (matching the target lane's speed), both only
        when it costs no more than the driver's comfortable deceleration. Without this a ramp vehicle would reach the
        stop line faster or slower than the main lane and, in dense traffic, wait there for a gap of about 100 m.
        """
        st = self.st
        waiting = np.flatnonzero((el == self.ramp) & (st["lane"][ev] == self.ramp) & (st["s"][ev] >= self.c.ramp_start))
        beside = np.flatnonzero(el == self.ramp - 1)
        if waiting.size == 0 or beside.size == 0:
            return
        for followers, leaders in ((beside, waiting), (waiting, beside)):  # the two directions
            lead_veh = ev[leaders]  # sorted by position, as the entries are
            k = np.searchsorted(st["s"][lead_veh], st["s"][ev[followers]], side="right")
            has = k < len(lead_veh)
            e, ahead = followers[has], lead_veh[k[has]]
            me = ev[e]
            a_c = self._idm(me, st["s"][ahead] - st["length"][ahead] - st["s"][me], st["v"][ahead])
            ok = a_c >= -st["b"][me]
            acc_e[e[ok]] = np.minimum(acc_e[e[ok]], a_c[ok])

    def _lane_changes(self, el: np.ndarray, ev: np.ndarray, acc_e: np.ndarray, acc: np.ndarray, side: int) -> None:
        """MOBIL: start the lane changes towards ``side`` (-1 left, +1 right) that are safe and worth it.

        One side per step, alternating, so two vehicles never move into the same gap from opposite sides at once.
        """
        c, st = self.c, self.st
        n = len(st["s"])
        s, v, lane = st["s"], st["v"], st["lane"]
        target = lane + side
        free = (st["src"] < 0) & (st["cooldown"] <= 0)
        cand = free & (lane != self.ramp) & (target >= 0) & (target < c.n_lanes) & (v >= _MIN_LANE_CHANGE_SPEED)
        mandatory = np.zeros(n, dtype=bool)
        if self.ramp >= 0 and side < 0:
            # a ramp vehicle may start merging only if its centre will have crossed into the main lane by ramp_end
            v_eff = np.maximum(v, 4.0)
            reach = 1.3 * 0.5 * np.maximum(v_eff * st["lc_time"], np.sqrt(v_eff * self.turn_k)) + 5.0
            mandatory = free & (lane == self.ramp) & (s >= c.ramp_start) & (s + reach <= c.ramp_end)
        i = np.flatnonzero(cand | mandatory)
        if i.size == 0:
            return
        num = len(el)
        key = el * self.key_stride + s[ev]
        tl = target[i]
        # neighbours in the target lane: first entry ahead (new leader) and the one behind it (new follower)
        k = np.searchsorted(key, tl * self.key_stride + s[i])
        k_cl = np.minimum(k, num - 1)
        has_nl = (k < num) & (el[k_cl] == tl)
        nl = np.where(has_nl, ev[k_cl], 0)
        f_cl = np.maximum(k - 1, 0)
        has_nf = (k > 0) & (el[f_cl] == tl)
        nf = np.where(has_nf, ev[f_cl], 0)
        gap_front = np.where(has_nl, s[nl] - st["length"][nl] - s[i], np.inf)
        gap_back = np.where(has_nf, s[i] - st["length"][i] - s[nf], np.inf)
        # merges are judged at the relaxed headway their drivers accept; discretionary changes at the current one
        mand_i = mandatory[i]
        relaxed = c.merge_headway_factor
        a_c_new = self._idm(i, gap_front, np.where(has_nl, v[nl], v[i]), np.where(mand_i, relaxed, st["t_scale"][i]))
        a_n_new = self._idm(nf, gap_back, v[i], np.where(mand_i, np.minimum(relaxed, st["t_scale"][nf]), st["t_scale"][nf]))
        # the old follower and old leader, around the candidate's own entry in its lane
        own = el == lane[ev]
        pos = np.zeros(n, dtype=np.int64)
        pos[ev[own]] = np.flatnonzero(own)
        p = pos[i]
        o_cl = np.maximum(p - 1, 0)
        has_o = (p > 0) & (el[o_cl] == lane[i])
        ov = ev[o_cl]
        l_cl = np.minimum(p + 1, num - 1)
        has_ol = (p + 1 < num) & (el[l_cl] == lane[i])
        ol = ev[l_cl]
        gap_o = np.where(has_ol, s[ol] - st["length"][ol] - s[ov], np.inf)
        a_o_new = self._idm(ov, gap_o, np.where(has_ol, v[ol], v[ov]))
        gain_n = np.where(has_nf, a_n_new - acc_e[f_cl], 0.0)
        gain_o = np.where(has_o, a_o_new - acc_e[o_cl], 0.0)
        incentive = a_c_new - acc[i] + st["p"][i] * (gain_n + gain_o)
        safe = (
            (gap_front >= c.min_lane_change_gap)
            & (gap_back >= c.min_lane_change_gap)
            & (a_c_new >= -c.safe_decel)
            & (~has_nf | (a_n_new >= -c.safe_decel))
        )
        ok = safe & (mand_i | (incentive > c.lane_change_threshold))
        go = i[ok]
        st["src"][go] = lane[go]
        st["lane"][go] = target[go]
        st["tau"][go] = 0.0
        merged = ok & mand_i
        st["t_scale"][i[merged]] = relaxed
        nf_m = nf[merged & has_nf]
        st["t_scale"][nf_m] = np.minimum(st["t_scale"][nf_m], relaxed)

    # -- time -----------------------------------------------------------------------------------------------------
    def _insert(self, el: np.ndarray, ev: np.ndarray, t: float) -> None:
        """Let the next queued vehicle of each entry lane in at the upstream end when its gap allows it."""
        st = self.st
        if len(self.q_time) == 0:
            return
        lanes = np.flatnonzero((self.q_next < self.q_end) & (self.q_time[np.minimum(self.q_next, len(self.q_time) - 1)] <= t))
        if lanes.size == 0:
            return
        q = self.q_next[lanes]
        drv = {k: a[q] for k, a in self.q_drivers.items()}
        # last vehicle of each lane: the first occupancy entry of that lane
        gap = np.full(len(lanes), np.inf)  # Units: m
        v_last = np.full(len(lanes), np.inf)  # Units: m/s
        if len(el):
            first = np.minimum(np.searchsorted(el, lanes), len(el) - 1)
            has = el[first] == lanes
            last = ev[first[has]]
            gap[has] = st["s"][last] - st["length"][last] - self.s_min
            v_last[has] = st["v"][last]
        # enter at the equilibrium gap for following the last vehicle at its speed, and no faster than 1 m/s above it
        ok = gap >= drv["s0"] + drv["T"] * np.minimum(v_last, drv["v0"])
        v_in = np.minimum(drv["v0"], np.minimum(v_last + 1.0, (gap - drv["s0"]) / drv["T"]))
        if not ok.any():
            return
        self.q_next[lanes[ok]] += 1
        self._append({k: a[ok] for k, a in drv.items()}, np.full(int(ok.sum()), self.s_min), v_in[ok], lanes[ok])

    def step(self, t: float, parity: int) -> None:
        """Advance the traffic by one simulation step ``self.dt`` from time ``t``."""
        c, st, dt = self.c, self.st, self.dt
        self._insert(*self._occupancy(), t)
        el, ev = self._occupancy()
        acc_e, acc = self._accelerations(el, ev)
        self._lane_changes(el, ev, acc_e, acc, -1 if parity % 2 == 0 else 1)
        # longitudinal: ballistic update that stops at v = 0 instead of reversing
        v = st["v"]
        v_new = v + acc * dt
        stops = v_new < 0
        ds = np.where(stops, -0.5 * v * v / np.where(stops, acc, -1.0), v * dt + 0.5 * acc * dt * dt)
        st["s"] = st["s"] + ds
        st["v"] = np.maximum(v_new, 0.0)
        # lateral: minimum-jerk progress, slowed at low speed to bound the turn rate
        ch = np.flatnonzero(st["src"] >= 0)
        if ch.size:
            tau = np.minimum(st["tau"][ch] + self._lc_rate(ch, v[ch]) * dt, 1.0)
            rate = self._lc_rate(ch, st["v"][ch])
            prof, dprof = _quintic(tau)
            span = (st["lane"][ch] - st["src"][ch]) * c.lane_width
            st["tau"][ch] = tau
            st["d"][ch] = (st["src"][ch] + 0.5) * c.lane_width + span * prof
            st["vd"][ch] = span * dprof * rate
            done = ch[tau >= 1.0]
            st["src"][done] = -1
            st["d"][done] = (st["lane"][done] + 0.5) * c.lane_width
            st["vd"][done] = 0.0
            st["cooldown"][done] = c.lane_change_cooldown
        st["cooldown"] = st["cooldown"] - dt
        st["t_scale"] = np.minimum(1.0, st["t_scale"] + dt * (1.0 - c.merge_headway_factor) / c.relaxation_time)
        gone = st["s"] - st["length"] > self.s_max
        if gone.any():
            for k in st:
                st[k] = st[k][~gone]

    def _lc_rate(self, i: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Lane-change progress rate dτ/dt of vehicles ``i`` at speed ``v``: 1 / duration, bounded at low speed by the
        turn rate and heading limits. Units: 1/s"""
        return np.minimum(1.0 / self.st["lc_time"][i], np.minimum(np.sqrt(v / self.turn_k), v * self.heading_k))

    def record(self, frame: int | None) -> None:
        """Update each vehicle's frame-to-frame acceleration and, if ``frame`` is given, store the recorded rows."""
        st = self.st
        speed = np.sqrt(st["v"] ** 2 + st["vd"] ** 2)  # Units: m/s
        acc = (speed - st["speed_prev"]) / FRAME_DT  # one-step backward difference, as in NGSIM. Units: m/s²
        st["speed_prev"] = speed
        if frame is None:
            return
        m = (st["s"] >= 0.0) & (st["s"] <= self.c.road_length)
        lane_id = np.clip(np.floor(st["d"][m] / self.c.lane_width).astype(np.int64), 0, self.c.n_total_lanes - 1) + 1
        self.rows.append(
            (st["vid"][m], np.full(int(m.sum()), frame), st["s"][m], st["d"][m], speed[m], acc[m], lane_id,
             st["length"][m], st["width"][m], st["cls"][m])
        )  # fmt: skip


def simulate_traffic(config: SyntheticConfig) -> pd.DataFrame:
    """Run the simulation and return the recorded section in NGSIM columns and units.

    :param config: the settings
    :return: one row per vehicle and frame, columns :data:`NGSIM_COLUMNS` (feet, ft/s, ft/s², ms), sorted by
        Vehicle_ID then Frame_ID
    """
    sim = _Traffic(config)
    n_warm = round(config.warmup / FRAME_DT)
    n_rec = round(config.duration / FRAME_DT)
    for f in range(n_warm + n_rec):
        sim.record(config.first_frame + f - n_warm if f >= n_warm else None)
        for sub in range(config.substeps):
            k = f * config.substeps + sub
            sim.step(-config.warmup + k * sim.dt, k)
    return _to_ngsim_frame(sim, config)


def _to_ngsim_frame(sim: _Traffic, config: SyntheticConfig) -> pd.DataFrame:
    """Assemble the recorded rows, add noise, neighbours and headways, and convert to NGSIM units."""
    cols = [np.concatenate(parts) for parts in zip(*sim.rows, strict=True)]
    if len(cols[0]) == 0:  # nobody in view (a road empty on purpose)
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c in _INT_COLUMNS else np.float64) for c in NGSIM_COLUMNS})
    # a vehicle seen in a single frame (at the first or last frame, or crossing a boundary) carries no motion
    _, inverse, counts = np.unique(cols[0], return_inverse=True, return_counts=True)
    keep = counts[inverse] >= MIN_TRACK_FRAMES
    vid, frame, s, d, speed, acc, lane_id, length, width, cls = (a[keep] for a in cols)
    vid, frame, lane_id, cls = (a.astype(np.int64) for a in (vid, frame, lane_id, cls))
    if config.position_noise > 0:
        s = s + sim.noise_rng.normal(0.0, config.position_noise, len(s))
        d = d + sim.noise_rng.normal(0.0, config.position_noise, len(d))
    local_x, local_y = d / FT, s / FT  # Units: ft
    vel = speed / FT  # Units: ft/s
    # neighbours: within one frame and one lane, the next vehicle ahead precedes
    order = np.lexsort((local_y, lane_id, frame))
    same = (frame[order][1:] == frame[order][:-1]) & (lane_id[order][1:] == lane_id[order][:-1])
    preceding = np.zeros(len(vid), dtype=np.int64)
    following = np.zeros(len(vid), dtype=np.int64)
    space = np.zeros(len(vid))
    preceding[order[:-1][same]] = vid[order[1:][same]]
    following[order[1:][same]] = vid[order[:-1][same]]
    space[order[:-1][same]] = local_y[order[1:][same]] - local_y[order[:-1][same]]  # front to front. Units: ft
    has_lead = preceding > 0
    moving = vel > 1e-6
    time_headway = np.where(has_lead, np.where(moving, space / np.where(moving, vel, 1.0), NO_TIME_HEADWAY), 0.0)
    _, inverse, counts = np.unique(vid, return_inverse=True, return_counts=True)
    df = pd.DataFrame(
        {
            "Vehicle_ID": vid,
            "Frame_ID": frame,
            "Total_Frames": counts[inverse].astype(np.int64),
            "Global_Time": config.start_time_ms + (frame - config.first_frame) * round(FRAME_DT * 1000),
            "Local_X": local_x,
            "Local_Y": local_y,
            "Global_X": local_y,
            "Global_Y": -local_x,
            "v_Length": length / FT,
            "v_Width": width / FT,
            "v_Class": cls,
            "v_Vel": vel,
            "v_Acc": acc / FT,
            "Lane_ID": lane_id,
            "Preceding": preceding,
            "Following": following,
            "Space_Headway": space,
            "Time_Headway": time_headway,
        }
    )
    return df.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable").reset_index(drop=True)


# ----------------------------------------------------------------------------------------------------------------------
# files and scenes


def write_ngsim_txt(df: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write a frame in the raw NGSIM ``trajectories-*.txt`` layout: 18 space-separated columns, no header.

    The file appears atomically (written to a temporary file beside it, then renamed).

    :param df: rows with at least the columns :data:`NGSIM_COLUMNS` (extra columns are not written)
    :param path: the file to write
    :return: the path written
    :raises ValueError: if a column is missing, or an integer column holds non-integral or non-finite values
    """
    path = Path(path)
    missing = [c for c in NGSIM_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: cannot write NGSIM rows, missing columns {missing}")
    arrays = []
    for name in NGSIM_COLUMNS:
        a = df[name].to_numpy()
        if name in _INT_COLUMNS:
            f = a.astype(np.float64)
            if not (np.isfinite(f).all() and (f == np.round(f)).all()):
                bad = int(np.flatnonzero(~(np.isfinite(f) & (f == np.round(f))))[0])
                raise ValueError(f"{path}: column {name} must hold integers, row {bad} has {a[bad]!r}")
            arrays.append(a.astype(np.int64).tolist())
        else:
            f = a.astype(np.float64)
            if not np.isfinite(f).all():
                bad = int(np.flatnonzero(~np.isfinite(f))[0])
                raise ValueError(f"{path}: column {name} must be finite, row {bad} has {a[bad]!r}")
            arrays.append((f + 0.0).tolist())  # + 0.0 turns -0.0 into 0.0
    text = "".join(_ROW_FORMAT % row for row in zip(*arrays, strict=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def generate_ngsim_file(path: str | os.PathLike[str], config: SyntheticConfig | None = None) -> Path:
    """Simulate ``config`` and write it as an NGSIM raw trajectories file.

    :param path: the file to write
    :param config: the settings (default :class:`SyntheticConfig`)
    :return: the path written
    """
    return write_ngsim_txt(simulate_traffic(config if config is not None else SyntheticConfig()), path)


def synthetic_roadway(config: SyntheticConfig) -> Roadway:
    """The exact lane geometry of the recorded section, in the loader's frame (x = Local_Y, y = -Local_X, metres).

    :param config: the settings
    :return: straight lanes ``"1"`` … ``"n_lanes"`` from left to right, plus the ramp up to ``ramp_end``
    """
    w = config.lane_width
    lanes = []
    for k in range(config.n_total_lanes):
        end = config.ramp_end if k == config.n_lanes else config.road_length
        y = -(k + 0.5) * w
        lanes.append(
            Lane(
                centerline=np.array([[0.0, y], [end, y]]),
                width=np.full(2, w),
                left=k - 1,
                right=k + 1 if k + 1 < config.n_total_lanes else -1,
                lane_id=str(k + 1),
            )
        )
    return Roadway(tuple(lanes), name=f"synthetic-{config.digest()}")


def synthetic_scenes(
    config: SyntheticConfig | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    loader_kwargs: dict[str, Any] | None = None,
    **overrides: Any,
) -> list[Scene]:
    """Generate a synthetic recording and load it through the NGSIM loader, like a real file.

    With ``cache_dir``, the file is kept there under a name derived from the config
    (``trajectories-synthetic-<digest>.txt``) and reused on later calls; without, it is written to a temporary
    directory that is removed once loaded.

    :param config: the settings (default :class:`SyntheticConfig`)
    :param cache_dir: folder to keep the generated file in
    :param loader_kwargs: passed on to :func:`sb3_psgail.data.ngsim.load_ngsim` (``geometry``, ``smoothing_time``,
        ``max_frames_per_scene``)
    :param overrides: fields of ``config`` to replace, e.g. ``seed=3``
    :return: the scenes of the recording
    """
    from sb3_psgail.data.ngsim import load_ngsim  # written alongside; imported late so this module stands alone

    config = config if config is not None else SyntheticConfig()
    if overrides:
        config = dataclasses.replace(config, **overrides)
    kwargs = dict(loader_kwargs or {})
    name = f"trajectories-synthetic-{config.digest()}.txt"
    if cache_dir is not None:
        path = Path(cache_dir) / name
        if not path.exists():
            generate_ngsim_file(path, config)
        return load_ngsim(path, **kwargs)
    with tempfile.TemporaryDirectory(prefix="sb3_psgail_synthetic_") as tmp:
        path = generate_ngsim_file(Path(tmp) / name, config)
        return load_ngsim(path, **kwargs)
