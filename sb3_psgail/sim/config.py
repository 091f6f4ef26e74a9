"""Frozen settings of the simulator: dynamics bounds, observation and metric thresholds."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DynamicsConfig:
    """Accel/turn-rate model ("AccelTurnrate" of the original code).

    :param dt: simulation period. Units: s
    :param n_substeps: Euler sub-steps per period (4 in the original)
    :param accel_bounds: (low, high) longitudinal acceleration. Units: m/s²
    :param turn_rate_bounds: (low, high) global turn rate. Units: rad/s
    """

    dt: float = 0.1
    n_substeps: int = 4
    accel_bounds: tuple[float, float] = (-4.0, 4.0)
    turn_rate_bounds: tuple[float, float] = (-0.15, 0.15)

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0 s, got {self.dt}")
        if self.n_substeps < 1:
            raise ValueError(f"n_substeps must be >= 1, got {self.n_substeps}")
        for name in ("accel_bounds", "turn_rate_bounds"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high, got {(lo, hi)}")


@dataclass(frozen=True)
class ObservationConfig:
    """The paper's 66-feature observation.

    :param lidar_beams: number of beams over 2π; only 20, the layout of ``FEATURE_NAMES``
    :param lidar_range: maximum range; a beam with no hit reads this. Units: m
    :param censor_time: timegap and time-to-collision are censored at this value. Units: s
    :param leader_max_distance: how far ahead along the lane a leader is searched. Units: m
    :param out_of_lane_margin: out_of_lane is set when a marker distance is below minus this. Units: m
    :param timegap_flag_missing: the original code leaves ``timegap_is_avail`` at 0 even without a leader (it
        reads the censored 30 s instead); True sets the flag to 1 where there is no leader
    :param fore_fore_missing: (distance, relative speed, accel) written where there is no leader's leader
    """

    lidar_beams: int = 20
    lidar_range: float = 50.0
    censor_time: float = 30.0
    leader_max_distance: float = 250.0
    out_of_lane_margin: float = 1.0
    timegap_flag_missing: bool = False
    fore_fore_missing: tuple[float, float, float] = (100.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        # The feature layout (FEATURE_NAMES) has exactly 20 range and 20 range-rate columns; other counts would leave
        # columns unwritten or overrun the next block.
        if self.lidar_beams != 20:
            raise ValueError(
                f"lidar_beams must be 20 (the feature layout has 20 lidar range and 20 range-rate columns), "
                f"got {self.lidar_beams}"
            )
        for name in ("lidar_range", "censor_time", "leader_max_distance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class MetricsConfig:
    """Thresholds of the paper's emergent metrics.

    :param offroad_margin: a vehicle is offroad when more than this past a road edge. Units: m
    :param hard_brake_accel: a step is a hard brake when accel <= this. Units: m/s²
    """

    offroad_margin: float = 1.0
    hard_brake_accel: float = -3.0
