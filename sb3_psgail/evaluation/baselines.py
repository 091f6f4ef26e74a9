"""The rule-based baselines, each a :class:`~sb3_psgail.evaluation.drivers.Driver`.

The protocol, :class:`~sb3_psgail.evaluation.drivers.PolicyDriver` and :func:`as_driver` live in
:mod:`sb3_psgail.evaluation.drivers` (re-exported here as before). Baselines:

- :class:`LoggedReplayDriver`: the oracle. The controlled vehicles follow the log exactly (``follows_log``), so the
  RMSE against the log is exactly 0 and the realism score is the ceiling.
- :class:`ConstantVelocityDriver`: zero acceleration and zero turn rate.
- :class:`IDMDriver`: the Intelligent Driver Model for the acceleration, MOBIL for lane changes and a lateral
  controller that steers toward the target lane's centre.
- :class:`RandomDriver`: uniform actions in [-1, 1], a floor for the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sb3_psgail.agents.idm import idm_acceleration, mobil_incentive, mobil_is_safe
from sb3_psgail.sim import dynamics
from sb3_psgail.datatypes.operations import group_table, wrap_angle
from sb3_psgail.evaluation.drivers import BaseDriver

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState


def _physical_to_normalized(accel: np.ndarray, turn_rate: np.ndarray, simulator: Simulator) -> np.ndarray:
    """Saturate physical actions at the model's bounds (as the simulator would) and map them to [-1, 1]."""
    a, w = dynamics.clip_action(accel, turn_rate, simulator.dynamics_config)
    return dynamics.normalize_action(a, w, simulator.dynamics_config)


class LoggedReplayDriver(BaseDriver):
    """The oracle: the controlled vehicles follow the log exactly.

    ``evaluate`` replays these vehicles from the log instead of integrating actions (an accel/turn-rate model cannot
    reproduce smoothed positions exactly), so every error against the log is exactly 0 and the emergent rates are
    the log's own (the paper's "expert" row). :meth:`act` still returns the log's own actions (inverse dynamics,
    normalised by the bounds but not clipped, so values outside [-1, 1] show actions the model cannot take), for use
    in other loops.
    """

    follows_log = True
    name = "logged_replay"

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        c = state.controlled
        idx = state.log_row[c] + state.frame[c]
        accel = (simulator.bank_speed[idx + 1] - simulator.bank_speed[idx]) / simulator.dt
        turn = wrap_angle(simulator.bank_heading[idx + 1] - simulator.bank_heading[idx]) / simulator.dt
        return dynamics.normalize_action(accel, turn, simulator.dynamics_config)


class ConstantVelocityDriver(BaseDriver):
    """Zero acceleration and zero turn rate: every controlled vehicle keeps its initial speed and heading."""

    name = "constant_velocity"

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        n = len(state.controlled)
        return _physical_to_normalized(np.zeros(n), np.zeros(n), simulator)


class RandomDriver(BaseDriver):
    """Actions drawn uniformly in [-1, 1] at every step (from the generator ``evaluate`` passes to :meth:`reset`)."""

    name = "random"

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(len(state.controlled), 2))


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model (Treiber, Hennecke & Helbing 2000) and MOBIL (Kesting, Treiber & Helbing 2007).

    The defaults suit dense US-101 traffic (the logged time gaps have a median of 1.6 s and a lower quartile of 1.1 s):
    a longer headway makes every follower brake at the first step.

    .. math::

        a = a_{max}\\left[1 - (v / v_0)^\\delta - (s^* / s)^2\\right], \\quad
        s^* = s_0 + vT + \\frac{v\\,\\Delta v}{2\\sqrt{a_{max} b}}

    MOBIL changes lane when :math:`\\tilde a_c - a_c + p\\,[(\\tilde a_n - a_n) + (\\tilde a_o - a_o)] > \\Delta a_{th}`
    and the new follower's acceleration stays above :math:`-b_{safe}` (c: the ego, n: the new follower, o: the old
    follower; a tilde marks the value after the change).

    :param desired_speed: :math:`v_0`; None uses each controlled vehicle's logged speed at the start. Units: m/s
    :param max_accel: :math:`a_{max}`. Units: m/s²
    :param comfortable_decel: :math:`b`. Units: m/s²
    :param time_headway: :math:`T`. Units: s
    :param min_gap: :math:`s_0`, bumper to bumper. Units: m
    :param delta: acceleration exponent :math:`\\delta`
    :param politeness: MOBIL :math:`p`
    :param change_threshold: MOBIL :math:`\\Delta a_{th}`. Units: m/s²
    :param safe_decel: MOBIL :math:`b_{safe}`. Units: m/s²
    :param lane_change_cooldown: least time between two lane-change decisions of a vehicle. Units: s
    :param lateral_gain: :math:`k_y`, desired lateral speed per metre of lateral error. Units: 1/s
    :param heading_gain: :math:`k_\\phi`, turn rate per radian of heading error. Units: 1/s
    :param max_relative_heading: bound on the desired heading relative to the lane. Units: rad
    """

    desired_speed: float | None = None
    max_accel: float = 1.0
    comfortable_decel: float = 1.5
    time_headway: float = 1.0
    min_gap: float = 2.0
    delta: float = 4.0
    politeness: float = 0.3
    change_threshold: float = 0.2
    safe_decel: float = 4.0
    lane_change_cooldown: float = 3.0
    lateral_gain: float = 0.5
    heading_gain: float = 2.0
    max_relative_heading: float = 0.2

    def __post_init__(self) -> None:
        for name in ("max_accel", "comfortable_decel", "time_headway", "delta", "safe_decel", "heading_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IDMParams.{name} must be > 0, got {getattr(self, name)}")
        if self.desired_speed is not None and not self.desired_speed > 0:
            raise ValueError(f"IDMParams.desired_speed must be > 0 m/s or None, got {self.desired_speed}")


class IDMDriver(BaseDriver):
    """IDM longitudinal control, MOBIL lane changes and a lateral controller toward the target lane centre.

    Neighbours are found in each ego's local road frame (along and across the lane heading at the ego), among the
    vehicles of its instance whose nearest lane is the lane in question; the lateral controller reads the Frenet
    offset ``t`` and relative heading ``phi`` from the state:

    .. math::

        \\phi^* = \\mathrm{clip}(-k_y (t - t^*) / v, \\pm\\phi_{max}), \\quad \\omega = k_\\phi(\\phi^* - \\phi) + \\kappa v

    where :math:`t^*` is the offset of the target lane's centre and :math:`\\kappa` the lane curvature (the
    feed-forward that follows a curved lane). With the default gains and before the turn-rate bound saturates, the
    lateral error is critically damped with a
    1 s time constant.

    :param params: model parameters
    :param mobil: allow lane changes (False: IDM with lane keeping only)
    """

    name = "idm"

    def __init__(self, params: IDMParams | None = None, mobil: bool = True) -> None:
        self.params = params or IDMParams()
        self.mobil = mobil
        if mobil:
            self.name = "idm_mobil"

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        super().reset(num_vehicles, rng)
        self._v0: np.ndarray | None = None
        self._target = np.full(num_vehicles, -1, dtype=np.int64)  # global lane index being changed to, -1: none
        self._since_change = np.full(num_vehicles, np.inf)  # Units: s
        self._neighbours: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------------------------------------
    def _idm(self, v: np.ndarray, v0: np.ndarray, gap: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """IDM acceleration (:func:`~sb3_psgail.agents.idm.idm_acceleration`); ``gap`` inf means a free road. Units: m/s²"""
        p = self.params
        return idm_acceleration(
            v, v0, gap, dv, max_accel=p.max_accel, comfortable_decel=p.comfortable_decel, time_headway=p.time_headway,
            min_gap=p.min_gap, delta=p.delta, gap_floor=0.1,
        )  # fmt: skip

    def _lane_neighbours(self, simulator: Simulator) -> tuple[np.ndarray, np.ndarray]:
        """(num_lanes,) global index of the left and right neighbour of every lane of the simulator, -1 if none."""
        if self._neighbours is None:
            roads = simulator.roads
            left = np.full(roads.num_lanes, -1, dtype=np.int64)
            right = np.full(roads.num_lanes, -1, dtype=np.int64)
            for r, road in enumerate(roads.roadways):  # once per episode, over the lanes
                off = int(roads.lane_offset[r])
                for i, lane in enumerate(road.lanes):
                    left[off + i] = off + lane.left if lane.left >= 0 else -1
                    right[off + i] = off + lane.right if lane.right >= 0 else -1
            self._neighbours = (left, right)
        return self._neighbours

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        p = self.params
        c = state.controlled
        n = len(c)
        if n != self.num_vehicles:
            raise ValueError(f"IDMDriver was reset for {self.num_vehicles} vehicles but the state controls {n}")
        v = state.speed[c]
        if self._v0 is None:
            self._v0 = np.full(n, p.desired_speed) if p.desired_speed is not None else np.maximum(v, 1.0)
        v0 = self._v0
        lane = state.frenet.lane[c]
        # ---- neighbours in each ego's local road frame: (n, M) over the members of its instance
        table, _ = group_table(state.inst, state.present)
        members = table[state.inst[c]]
        m = np.where(members >= 0, members, 0)
        valid = (members >= 0) & (members != c[:, None])
        psi = state.frenet.lane_heading[c]
        dx, dy = state.x[m] - state.x[c, None], state.y[m] - state.y[c, None]
        lon = dx * np.cos(psi)[:, None] + dy * np.sin(psi)[:, None]  # centre to centre along the road. Units: m
        half = state.length / 2
        mlane = state.frenet.lane[m]
        vm = state.speed[m]
        rows = np.arange(n)

        def nearest(in_lane: np.ndarray, ahead: bool) -> tuple[np.ndarray, np.ndarray]:
            """Column in ``m`` of the nearest vehicle ahead (or behind) among ``in_lane`` and its ``lon``, -1 / nan."""
            ok = valid & in_lane & ((lon > 0) if ahead else (lon <= 0))
            key = np.where(ok, np.abs(lon), np.inf)
            col = np.argmin(key, axis=1) if key.shape[1] else np.zeros(n, dtype=np.int64)
            found = np.isfinite(key[rows, col]) if key.shape[1] else np.zeros(n, dtype=bool)
            return np.where(found, col, -1), np.where(found, lon[rows, col] if key.shape[1] else np.nan, np.nan)

        def gap_speed(col: np.ndarray, lon_a: np.ndarray, len_a: np.ndarray, lon_b: np.ndarray) -> tuple[np.ndarray, ...]:
            """Bumper gap from a vehicle at ``lon_a`` (half length ``len_a``) to the vehicle ``col`` ahead at ``lon_b``."""
            has = col >= 0
            cc = np.where(has, col, 0)
            gap = np.where(has, lon_b - lon_a - len_a - half[m[rows, cc]], np.inf)
            return gap, np.where(has, vm[rows, cc], 0.0)

        same = mlane == lane[:, None]
        lead, lead_lon = nearest(same, ahead=True)
        gap, v_lead = gap_speed(lead, np.zeros(n), half[c], lead_lon)
        accel = self._idm(v, v0, gap, v - v_lead)
        # ---- MOBIL: decide a lane change where none is under way
        self._since_change += simulator.dt
        if self.mobil:
            left_of, right_of = self._lane_neighbours(simulator)
            old_f, old_f_lon = nearest(same, ahead=False)
            of = np.where(old_f >= 0, old_f, 0)
            v_o, h_o = vm[rows, of], half[m[rows, of]]
            gap_o_ego = -old_f_lon - h_o - half[c]
            a_o = np.where(old_f >= 0, self._idm(v_o, np.maximum(v_o, 1.0), gap_o_ego, v_o - v), 0.0)
            gap_o_lead, v_ol = gap_speed(lead, old_f_lon, h_o, lead_lon)
            a_o_new = np.where(old_f >= 0, self._idm(v_o, np.maximum(v_o, 1.0), gap_o_lead, v_o - v_ol), 0.0)
            best_gain = np.full(n, -np.inf)
            best_lane = np.full(n, -1, dtype=np.int64)
            for side in (left_of, right_of):  # two sides, each vectorised over the vehicles
                target = side[lane]
                in_target = (mlane == target[:, None]) & (target[:, None] >= 0)
                nl, nl_lon = nearest(in_target, ahead=True)
                nf, nf_lon = nearest(in_target, ahead=False)
                g_new, v_nl = gap_speed(nl, np.zeros(n), half[c], nl_lon)
                a_c_new = self._idm(v, v0, g_new, v - v_nl)
                f = np.where(nf >= 0, nf, 0)
                v_n, h_n = vm[rows, f], half[m[rows, f]]
                g_n_lead, _ = gap_speed(nl, nf_lon, h_n, nl_lon)
                a_n = np.where(nf >= 0, self._idm(v_n, np.maximum(v_n, 1.0), g_n_lead, v_n - v_nl), 0.0)
                g_n_ego = np.where(nf >= 0, -nf_lon - h_n - half[c], np.inf)
                a_n_new = np.where(nf >= 0, self._idm(v_n, np.maximum(v_n, 1.0), g_n_ego, v_n - v), 0.0)
                gain = mobil_incentive(a_c_new, accel, a_n_new - a_n, a_o_new - a_o, p.politeness)
                safe = mobil_is_safe(a_n_new, p.safe_decel) & (g_new > 0) & (g_n_ego > 0)
                ok = (target >= 0) & safe & (gain > p.change_threshold) & (gain > best_gain)
                best_gain = np.where(ok, gain, best_gain)
                best_lane = np.where(ok, target, best_lane)
            free = (self._target < 0) & (self._since_change >= p.lane_change_cooldown)
            start = free & (best_lane >= 0)
            self._target = np.where(start, best_lane, self._target)
            self._since_change = np.where(start, 0.0, self._since_change)
        # ---- lateral control toward the target lane centre
        t = np.asarray(state.frenet.t[c], dtype=np.float64)
        width = np.asarray(state.frenet.width[c], dtype=np.float64)
        offset = np.zeros(n)
        if self.mobil:
            left_of, right_of = self._lane_neighbours(simulator)
            tgt = self._target
            going = tgt >= 0
            arrived = going & (tgt == lane) & (np.abs(t) < 0.3)
            offset = np.where(going & (tgt == left_of[lane]), width, offset)
            offset = np.where(going & (tgt == right_of[lane]), -width, offset)
            # a target that is neither this lane nor a neighbour (the lane ended or merged) is dropped
            lost = going & (tgt != lane) & (tgt != left_of[lane]) & (tgt != right_of[lane])
            self._target = np.where(arrived | lost, -1, tgt)
        phi_star = np.clip(
            -p.lateral_gain * (t - offset) / np.maximum(v, 1.0), -p.max_relative_heading, p.max_relative_heading
        )
        turn = p.heading_gain * (phi_star - state.phi[c]) + np.asarray(state.frenet.curvature[c]) * v
        return _physical_to_normalized(accel, turn, simulator)


#: Built-in baselines by name.
BASELINES: dict[str, type[BaseDriver]] = {
    "logged_replay": LoggedReplayDriver,
    "constant_velocity": ConstantVelocityDriver,
    "idm_mobil": IDMDriver,
    "random": RandomDriver,
}


__all__ = [
    "BASELINES",
    "ConstantVelocityDriver",
    "IDMDriver",
    "IDMParams",
    "LoggedReplayDriver",
    "RandomDriver",
]
