"""Settings of the synthetic highway: the driver populations (:class:`DriverDistribution`) and :class:`SyntheticConfig`."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Frame period of NGSIM and of this generator (10 Hz). Units: s
FRAME_DT = 0.1
#: Bump when the simulation changes, so that cached files of an older generator are not reused.
GENERATOR_VERSION = 1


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
