"""Per-vehicle, per-step metrics over simulator states, registered by name (waymax ``metric_factory`` style).

A metric looks at some vehicles of a :class:`~sb3_psgail.sim.simulator.SimState` (usually the controlled ones, in slot
order) and returns a :class:`MetricResult` of one value and one validity flag per vehicle. The evaluation
(:mod:`sb3_psgail.evaluation`) runs them after every step, on the simulated vehicles and on the same vehicles in a
replay of the log, and writes one DataFrame column per metric name. They are registered in the one registry of
:mod:`sb3_psgail.sim.metric_registry` (``register_metric``), which also holds the rollout metrics of the evaluation;
:data:`STEP_METRICS` is its view of the step metrics.

Features that the observation (``NUM_FEATURES`` of them) already holds (collision, time to collision, road edges, turn
rates) are read from it, so a metric never disagrees with what the policy saw.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, ClassVar, Literal, NamedTuple

import numpy as np

from sb3_psgail.datatypes.operations import group_table
from sb3_psgail.sim.config import MetricsConfig
from sb3_psgail.sim.features import FEATURE_INDEX, boxes_overlap, compute_features, find_leaders
from sb3_psgail.sim.metric_registry import (
    MetricClassView,
    get_metric_class,
    register_metric,
)

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState, StepResult

#: Distance reported by :class:`DistanceToNearestObjectMetric` when no other vehicle is within it. Units: m
NEAREST_OBJECT_RANGE = 50.0


class MetricResult(NamedTuple):
    """Values of one metric for some vehicles."""

    value: np.ndarray
    """(num_vehicles,) float64 or bool values."""
    valid: np.ndarray
    """(num_vehicles,) bool; False where the value is undefined (e.g. a rate without history)."""


class VehicleObservation(NamedTuple):
    """What the metrics read about the observed vehicles besides the state."""

    vehicles: np.ndarray
    """(n,) flat vehicle indices into the state."""
    observation: np.ndarray
    """(n, NUM_FEATURES) features of those vehicles."""
    accel: np.ndarray
    """(n,) acceleration over the last step: the applied one for simulated vehicles, the log's for replayed ones.
    Units: m/s²"""

    @classmethod
    def from_step(cls, state: SimState, result: StepResult) -> VehicleObservation:
        """The controlled vehicles, from the simulator's own step result (no features recomputed)."""
        return cls(vehicles=state.controlled, observation=result.observation, accel=result.accel)


def observe_vehicles(sim: Simulator, state: SimState, vehicles: np.ndarray) -> VehicleObservation:
    """Features of any present vehicles (controlled or replayed), computed as the simulator computes them.

    Replayed vehicles have no applied action; their acceleration is the log's backward difference of speed (the
    ``accel`` feature), which is also what the dynamics give a controlled vehicle.

    :param sim: the simulator of ``state``
    :param state: the state
    :param vehicles: (n,) flat indices of present vehicles
    :return: their observation
    """
    vehicles = np.asarray(vehicles, dtype=np.int64)
    if len(vehicles) and not state.present[vehicles].all():
        raise ValueError(f"observe_vehicles: vehicle {int(vehicles[~state.present[vehicles]][0])} is not present")
    obs = compute_features(state.snapshot(), state.frenet, vehicles, sim.dt, sim.observation_config)
    return VehicleObservation(vehicles=vehicles, observation=obs, accel=obs[:, FEATURE_INDEX["accel"]].copy())


class StepMetric(abc.ABC):
    """A per-vehicle metric of one simulator state.

    :param config: thresholds (offroad margin, hard-brake acceleration)
    """

    #: registry key and DataFrame column name
    name: ClassVar[str]
    #: registry kind (see :class:`~sb3_psgail.sim.metric_registry.MetricEntry`)
    metric_kind: ClassVar[Literal["step"]] = "step"

    def __init__(self, config: MetricsConfig | None = None) -> None:
        self.config = config or MetricsConfig()

    @abc.abstractmethod
    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        """Values for the vehicles of ``obs``.

        :param sim: the simulator of ``state``
        :param state: the state after the step
        :param obs: the observed vehicles and their features
        :return: (n,) values and validity flags
        """


def _always(values: np.ndarray) -> MetricResult:
    return MetricResult(values, np.ones(len(values), dtype=bool))


class SpeedMetric(StepMetric):
    """Speed along the heading. Units: m/s"""

    name = "speed"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        return _always(state.speed[obs.vehicles].astype(np.float64))


class LaneOffsetMetric(StepMetric):
    """Lateral offset from the centre of the nearest lane (Frenet t, positive to the left). Units: m"""

    name = "lane_offset"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        return _always(np.asarray(state.frenet.t[obs.vehicles], dtype=np.float64))


class AccelerationMetric(StepMetric):
    """Longitudinal acceleration over the last step. Units: m/s²"""

    name = "accel"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        return MetricResult(np.asarray(obs.accel, dtype=np.float64), state.prev_valid[obs.vehicles, 0].copy())


class AngularSpeedMetric(StepMetric):
    """Global yaw rate over the last step (the ``turn_rate_global`` feature). Units: rad/s"""

    name = "angular_speed"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        valid = state.prev_valid[obs.vehicles, 0].copy()
        return MetricResult(obs.observation[:, FEATURE_INDEX["turn_rate_global"]].copy(), valid)


class AngularAccelerationMetric(StepMetric):
    """Change of the yaw rate over the last step (the ``angular_rate_global`` feature). Units: rad/s²"""

    name = "angular_accel"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        valid = state.prev_valid[obs.vehicles].all(axis=1)
        return MetricResult(obs.observation[:, FEATURE_INDEX["angular_rate_global"]].copy(), valid)


class CollisionMetric(StepMetric):
    """True where the vehicle's box overlaps another vehicle's box of its scene instance."""

    name = "is_colliding"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        return _always(obs.observation[:, FEATURE_INDEX["is_colliding"]] > 0.5)


class DistanceToRoadEdgeMetric(StepMetric):
    """Signed distance from the vehicle centre to the nearer road edge: positive on the road, negative past it.
    Units: m"""

    name = "distance_to_road_edge"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        f = FEATURE_INDEX
        left = obs.observation[:, f["distance_road_edge_left"]]
        right = obs.observation[:, f["distance_road_edge_right"]]
        return _always(np.minimum(left, right))


class OffroadMetric(StepMetric):
    """True where the vehicle centre is more than ``config.offroad_margin`` past a road edge."""

    name = "is_offroad"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        edge = DistanceToRoadEdgeMetric(self.config).compute(sim, state, obs).value
        return _always(edge < -self.config.offroad_margin)


class HardBrakeMetric(StepMetric):
    """True where the acceleration over the last step is at most ``config.hard_brake_accel`` (-3 m/s²)."""

    name = "hard_brake"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        accel = AccelerationMetric(self.config).compute(sim, state, obs)
        return MetricResult(accel.value <= self.config.hard_brake_accel, accel.valid)


class TimeToCollisionMetric(StepMetric):
    """Time to collision with the leader in the lane, censored at the observation's censor time (30 s) where there is
    no leader or it is not being closed on (the ``time_to_collision`` feature). Units: s"""

    name = "time_to_collision"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        return _always(obs.observation[:, FEATURE_INDEX["time_to_collision"]].copy())


class GapToLeaderMetric(StepMetric):
    """Bumper-to-bumper distance along the lane to the nearest vehicle ahead in the same lane of its instance (centre
    distance less both half lengths, at least 0), the leader the ``timegap`` and ``time_to_collision`` features see;
    undefined (NaN in the rollout table) where no leader is within the observation's ``leader_max_distance``.
    Units: m"""

    name = "gap_to_leader"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        ego = obs.vehicles
        fr = state.frenet
        # every vehicle's leader at once (one sort), then the observed vehicles' rows
        leader, ds = find_leaders(state.inst, fr.lane, fr.s, state.present, sim.observation_config.leader_max_distance)
        lead, has = leader[ego], leader[ego] >= 0
        lead_len = state.length[np.where(has, lead, 0)]
        gap = np.where(has, np.maximum(ds[ego] - (state.length[ego] + lead_len) / 2, 0.0), np.nan)
        return MetricResult(gap, has)


class LogDivergenceMetric(StepMetric):
    """Distance between the vehicle's position and its logged position at the same frame (waymax ``log_divergence``).
    Units: m"""

    name = "log_divergence"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        logged = sim.logged(state, obs.vehicles)
        d = np.hypot(state.x[obs.vehicles] - logged["x"], state.y[obs.vehicles] - logged["y"])
        return MetricResult(d, logged["present"].astype(bool))


class DistanceToNearestObjectMetric(StepMetric):
    """Distance between the vehicle's box and the nearest other box of its instance; 0 when they overlap, and
    :data:`NEAREST_OBJECT_RANGE` (50 m) when no box is within that distance. Units: m

    The distance between two disjoint convex polygons is reached at a vertex of one and an edge of the other, so the
    minimum over the 4 x 4 corner-edge pairs in both directions is exact; it is only evaluated for the few
    neighbours that bounds from the centre distance cannot rule out.
    """

    name = "distance_to_nearest_object"

    def compute(self, sim: Simulator, state: SimState, obs: VehicleObservation) -> MetricResult:
        ego = obs.vehicles
        out = np.full(len(ego), NEAREST_OBJECT_RANGE)
        if len(ego) == 0:
            return _always(out)
        table, _ = group_table(state.inst, state.present)
        members = table[state.inst[ego]]  # (E, M)
        m = np.where(members >= 0, members, 0)
        valid = (members >= 0) & (members != ego[:, None])
        half_diag = np.hypot(state.length, state.width) / 2
        half_w = state.width / 2
        centre = np.hypot(state.x[m] - state.x[ego, None], state.y[m] - state.y[ego, None])  # (E, M)
        # bounds on the box distance from the centre distance: it is at least the centre distance less both half
        # diagonals, and at most the centre distance less both half widths (the centre segment leaves each box no
        # sooner than that); only pairs whose lower bound beats the ego's best upper bound can be the nearest
        lower = np.where(valid, centre - half_diag[ego, None] - half_diag[m], np.inf)
        upper = np.where(valid, np.maximum(centre - half_w[ego, None] - half_w[m], 0.0), np.inf)
        best = np.minimum(upper.min(axis=1, initial=np.inf), NEAREST_OBJECT_RANGE)
        reach = valid & (lower <= best[:, None])
        pe, pc = np.nonzero(reach)
        if len(pe) == 0:
            return _always(out)
        a, b = ego[pe], m[pe, pc]
        dist = box_distance(state, a, b)
        np.minimum.at(out, pe, np.minimum(dist, NEAREST_OBJECT_RANGE))
        return _always(out)


def _corners(state: SimState, v: np.ndarray) -> np.ndarray:
    """(n, 4, 2) corners of the boxes of vehicles ``v``, counter-clockwise from front-left."""
    c, s = np.cos(state.heading[v]), np.sin(state.heading[v])
    hl, hw = state.length[v] / 2, state.width[v] / 2
    sign_l = np.array([1.0, -1.0, -1.0, 1.0])
    sign_w = np.array([1.0, 1.0, -1.0, -1.0])
    lon = sign_l[None, :] * hl[:, None]  # (n, 4)
    lat = sign_w[None, :] * hw[:, None]
    x = state.x[v, None] + lon * c[:, None] - lat * s[:, None]
    y = state.y[v, None] + lon * s[:, None] + lat * c[:, None]
    return np.stack([x, y], axis=-1)


def _corner_edge_distance(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Smallest distance from the 4 corners of ``p`` (n, 4, 2) to the 4 edges of ``q`` (n, 4, 2): (n,)."""
    a = q[:, None, :, :]  # (n, 1, 4, 2) edge starts
    d = (np.roll(q, -1, axis=1) - q)[:, None, :, :]  # (n, 1, 4, 2) edge vectors
    v = p[:, :, None, :] - a  # (n, 4 corners, 4 edges, 2)
    u = np.clip((v * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
    r = v - u[..., None] * d
    return np.sqrt((r * r).sum(-1)).min(axis=(1, 2))


def box_distance(state: SimState, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between the boxes of vehicles ``a`` and ``b`` (pairwise), 0 where they overlap.

    :param state: the state holding the boxes
    :param a: (n,) flat vehicle indices
    :param b: (n,) flat vehicle indices
    :return: (n,) distances. Units: m
    """
    ca, cb = _corners(state, a), _corners(state, b)
    dist = np.minimum(_corner_edge_distance(ca, cb), _corner_edge_distance(cb, ca))
    overlap = boxes_overlap(
        state.x[a], state.y[a], state.heading[a], state.length[a], state.width[a],
        state.x[b], state.y[b], state.heading[b], state.length[b], state.width[b],
    )  # fmt: skip
    return np.where(overlap, 0.0, dist)


for _cls in (
    SpeedMetric,
    LaneOffsetMetric,
    AccelerationMetric,
    AngularSpeedMetric,
    AngularAccelerationMetric,
    CollisionMetric,
    OffroadMetric,
    HardBrakeMetric,
    DistanceToNearestObjectMetric,
    TimeToCollisionMetric,
    DistanceToRoadEdgeMetric,
    GapToLeaderMetric,
):  # the columns of evaluate()'s DataFrame, in this order
    register_metric(_cls)
    register_metric(_cls)
del _cls
register_metric(LogDivergenceMetric, column=False)  # not a column (x, y and logged_x, logged_y hold it): by name only

#: Every per-step metric by name (the name is also the evaluation DataFrame column): a read-only view of the registry.
STEP_METRICS: MetricClassView = MetricClassView("step")


def make_step_metric(name: str, config: MetricsConfig | None = None) -> StepMetric:
    """The registered metric of that name.

    :param name: a key of :data:`STEP_METRICS`
    :param config: thresholds
    """
    cls: type[StepMetric] = get_metric_class(name, "step")
    return cls(config)


def compute_step_metrics(
    sim: Simulator, state: SimState, obs: VehicleObservation, names: tuple[str, ...] | None = None
) -> dict[str, MetricResult]:
    """Run several registered metrics on the same vehicles.

    :param sim: the simulator of ``state``
    :param state: the state
    :param obs: the observed vehicles
    :param names: metric names (default: all of :data:`STEP_METRICS`)
    :return: name -> result, each (n,)
    """
    return {n: make_step_metric(n, sim.metrics_config).compute(sim, state, obs) for n in names or tuple(STEP_METRICS)}


__all__ = [
    "NEAREST_OBJECT_RANGE",
    "STEP_METRICS",
    "AccelerationMetric",
    "AngularAccelerationMetric",
    "AngularSpeedMetric",
    "CollisionMetric",
    "DistanceToNearestObjectMetric",
    "DistanceToRoadEdgeMetric",
    "GapToLeaderMetric",
    "HardBrakeMetric",
    "LaneOffsetMetric",
    "LogDivergenceMetric",
    "MetricResult",
    "OffroadMetric",
    "SpeedMetric",
    "StepMetric",
    "TimeToCollisionMetric",
    "VehicleObservation",
    "box_distance",
    "compute_step_metrics",
    "make_step_metric",
    "observe_vehicles",
]
