"""The scene simulator: logged vehicles replay the recording, controlled ones follow the accel/turn-rate model.

Many scene instances (a recording, a start frame and a set of controlled vehicles each) are simulated side by side in
flat arrays, so one step of every instance is one vectorised update. The :class:`Simulator` is stateless with respect
to episodes: :meth:`Simulator.reset` and :meth:`Simulator.step` take and return frozen :class:`SimState` values; only
the VecEnv keeps the current one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sb3_psgail.sim import dynamics, kernels
from sb3_psgail.sim.config import DynamicsConfig, MetricsConfig, ObservationConfig
from sb3_psgail.sim.features import FEATURE_INDEX, VehicleSnapshot, compute_features
from sb3_psgail.datatypes.operations import wrap_angle
from sb3_psgail.datatypes.roadway import Frenet, Roadway, RoadwayBatch

if TYPE_CHECKING:  # the simulator reads Scenes but must not import the data package at run time
    from sb3_psgail.datatypes.scene import Scene


class InstanceSpec(NamedTuple):
    """One scene instance to simulate."""

    scene: int
    """Index of the recording in :attr:`Simulator.scenes`."""
    start: int
    """Frame (column index) at which control starts; the state there is the logged one."""
    controlled: np.ndarray
    """(num_controlled,) vehicle indices of the scene, in slot order; each must be present over the whole window."""
    horizon: int
    """Number of steps until the instance ends."""


@dataclass(frozen=True)
class SimState:
    """All instances at one instant. Per-vehicle fields are (num_vehicles,) over the flat vehicles of all instances,
    ordered by instance; per-instance fields are (num_instances,)."""

    specs: tuple[InstanceSpec, ...]
    t: np.ndarray
    """(num_instances,) steps taken since each instance's start."""
    inst: np.ndarray
    """Instance of each vehicle."""
    vid: np.ndarray
    """Vehicle index within its scene."""
    log_row: np.ndarray
    """Offset of the vehicle's row in the simulator's flat log bank."""
    road: np.ndarray
    """Roadway index (into :attr:`Simulator.roads`)."""
    length: np.ndarray
    width: np.ndarray
    is_controlled: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    present: np.ndarray
    phi: np.ndarray
    """Heading relative to the lane (0 where absent). Units: rad"""
    prev_speed: np.ndarray
    """(num_vehicles, 2) values one and two steps before (and so on for heading, phi)."""
    prev_heading: np.ndarray
    prev_phi: np.ndarray
    prev_valid: np.ndarray
    frenet: Frenet
    controlled: np.ndarray
    """(num_controlled,) flat indices of the controlled vehicles, instance-major, in slot order."""

    @property
    def num_vehicles(self) -> int:
        return len(self.inst)

    @property
    def num_instances(self) -> int:
        return len(self.specs)

    @property
    def frame(self) -> np.ndarray:
        """(num_vehicles,) current frame (column index into the scene) of each vehicle's instance."""
        return (_spec_columns(self.specs)[0] + self.t)[self.inst]

    def snapshot(self) -> VehicleSnapshot:
        """Every vehicle now, as the feature extractor reads it (instances are the interaction groups)."""
        return VehicleSnapshot(
            x=self.x,
            y=self.y,
            heading=self.heading,
            speed=self.speed,
            length=self.length,
            width=self.width,
            present=self.present,
            group=self.inst,
            prev_speed=self.prev_speed,
            prev_heading=self.prev_heading,
            prev_phi=self.prev_phi,
            prev_valid=self.prev_valid,
        )

    @property
    def done(self) -> np.ndarray:
        """(num_instances,) True where the instance reached its horizon."""
        return self.t >= _spec_columns(self.specs)[1]


class StepResult(NamedTuple):
    """What one step gives the controlled vehicles, in slot order; all fields (num_controlled,) unless noted."""

    observation: np.ndarray
    """(num_controlled, NUM_FEATURES) features."""
    is_colliding: np.ndarray
    is_offroad: np.ndarray
    hard_brake: np.ndarray
    accel: np.ndarray
    """Applied acceleration. Units: m/s²"""


class Simulator:
    """Replays recordings and propagates controlled vehicles, for many scene instances at once.

    :param scenes: the recordings (read-only; their log Frenet frames are computed once here)
    :param dynamics_config: action bounds and integration
    :param observation_config: feature settings
    :param metrics_config: thresholds of offroad and hard-brake
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        dynamics_config: DynamicsConfig | None = None,
        observation_config: ObservationConfig | None = None,
        metrics_config: MetricsConfig | None = None,
    ) -> None:
        if len(scenes) == 0:
            raise ValueError("Simulator needs at least one scene")
        self.scenes = tuple(scenes)
        dts = {round(float(s.dt), 9) for s in self.scenes}
        if len(dts) != 1:
            raise ValueError(f"all scenes must share one dt, got {sorted(dts)} s")
        dt = dts.pop()
        self.dynamics_config = dynamics_config or DynamicsConfig(dt=dt)
        if abs(self.dynamics_config.dt - dt) > 1e-9:
            raise ValueError(f"dynamics dt {self.dynamics_config.dt} s differs from the scenes' dt {dt} s")
        self.observation_config = observation_config or ObservationConfig()
        self.metrics_config = metrics_config or MetricsConfig()
        # one packed roadway per distinct Roadway object
        road_index: dict[int, int] = {}
        roads: list[Roadway] = []
        self.scene_road = np.zeros(len(self.scenes), dtype=np.int64)
        for i, scene in enumerate(self.scenes):
            key = id(scene.roadway)
            if key not in road_index:
                road_index[key] = len(roads)
                roads.append(scene.roadway)
            self.scene_road[i] = road_index[key]
        self.roads = RoadwayBatch(roads)
        #: index of each scene's first vehicle when all scenes' vehicles are numbered in one sequence
        self.scene_offset_vehicles = np.concatenate([[0], np.cumsum([s.num_vehicles for s in self.scenes])[:-1]]).astype(
            np.int64
        )
        #: per-vehicle lengths and widths of all scenes in that numbering
        self._vehicle_length = np.concatenate([s.length for s in self.scenes]).astype(np.float64)
        self._vehicle_width = np.concatenate([s.width for s in self.scenes]).astype(np.float64)
        self._build_log_bank()

    @property
    def dt(self) -> float:
        return self.dynamics_config.dt

    def _build_log_bank(self) -> None:
        """Flatten every scene's arrays into one bank, with the log's Frenet frames precomputed.

        Row ``r`` of vehicle ``v`` of scene ``s`` starts at ``self.row_offset[s] + v * num_frames``; frame ``f`` is at
        ``row + f``. One gather then serves logged vehicles of all instances, whatever their recording.
        """
        sizes = [s.num_vehicles * s.num_frames for s in self.scenes]
        self.scene_offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        cat = np.concatenate
        self.bank_present = cat([s.present.ravel() for s in self.scenes])
        self.bank_x = cat([s.x.ravel() for s in self.scenes])
        self.bank_y = cat([s.y.ravel() for s in self.scenes])
        self.bank_heading = cat([s.heading.ravel() for s in self.scenes])
        self.bank_speed = cat([s.speed.ravel() for s in self.scenes])
        road = cat([np.full(n, self.scene_road[i]) for i, n in enumerate(sizes)])
        ok = self.bank_present
        fr = kernels.project(self.roads, road[ok], self.bank_x[ok], self.bank_y[ok])
        full = []
        for field in fr:
            a = np.zeros(len(ok), dtype=field.dtype)
            a[ok] = field
            full.append(a)
        self.bank_frenet = Frenet(*full)
        phi = np.zeros(len(ok))
        phi[ok] = wrap_angle(self.bank_heading[ok] - fr.lane_heading)
        self.bank_phi = phi
        self._window_counts: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}

    # --------------------------------------------------------------------------------------------------------------
    def window_counts(self, horizon: int, prime_steps: int) -> tuple[np.ndarray, ...]:
        """For every scene, how many vehicles span the window [start - prime_steps, start + horizon] of each start frame.

        A vehicle counts when its first logged frame is at or before the window's first frame and its last at or after
        the window's last (0 for starts whose window does not fit). The env, the evaluator and the CLI all ask this
        (computed once per ``(horizon, prime_steps)``; the arrays are read-only).

        :param horizon: steps per instance
        :param prime_steps: logged frames before the start
        :return: one (num_frames,) int array per scene
        """
        key = (int(horizon), int(prime_steps))
        cached = self._window_counts.get(key)
        if cached is None:
            counts = []
            for scene in self.scenes:  # once per recording
                first, last = scene.present_span()
                starts = np.arange(scene.num_frames)
                ok = (first[:, None] <= starts[None, :] - prime_steps) & (last[:, None] >= starts[None, :] + horizon)
                c = ok.sum(axis=0)
                c.flags.writeable = False
                counts.append(c)
            cached = self._window_counts[key] = tuple(counts)
        return cached

    def max_window_count(self, horizon: int, prime_steps: int) -> int:
        """Most vehicles any scene has spanning a whole window (see :meth:`window_counts`)."""
        return max(int(c.max(initial=0)) for c in self.window_counts(horizon, prime_steps))

    def window_candidates(self, scene: int, start: int, horizon: int, prime_steps: int) -> np.ndarray:
        """Vehicles present over the whole window [start - prime_steps, start + horizon] of a scene.

        :return: (num_candidates,) vehicle indices
        """
        s = self.scenes[scene]
        lo, hi = start - prime_steps, start + horizon
        if lo < 0 or hi >= s.num_frames:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(s.present[:, lo : hi + 1].all(axis=1))

    def reset(self, specs: Sequence[InstanceSpec]) -> tuple[SimState, StepResult]:
        """Start instances at their logged state.

        :param specs: the instances, in the order their controlled vehicles take the slots
        :return: the state and the controlled vehicles' observations
        """
        state = self._assemble(tuple(specs), None, [True] * len(specs))
        return state, self._observe(state, np.zeros(len(state.controlled)))

    def reset_instances(self, state: SimState, which: Sequence[int], specs: Sequence[InstanceSpec]) -> SimState:
        """Replace some instances by new ones, keeping the others as they are.

        :param state: the current state
        :param which: instance indices to replace
        :param specs: their new specs, same length as ``which``
        :return: the new state (observe it with :meth:`observe`)
        """
        new_specs = list(state.specs)
        fresh = [False] * len(new_specs)
        for k, spec in zip(which, specs, strict=True):
            new_specs[k] = spec
            fresh[k] = True
        return self._assemble(tuple(new_specs), state, fresh)

    def _assemble(self, specs: tuple[InstanceSpec, ...], old: SimState | None, fresh: list[bool]) -> SimState:
        """Flat state of all instances: fresh ones built from the log, the others copied from ``old``.

        Vectorised over instances: the fresh instances' rows are gathered from the bank in one pass per field, and each
        kept instance is a contiguous slice of ``old`` (its vehicles are ordered by instance).
        """
        n_inst = len(specs)
        t = np.zeros(n_inst, dtype=np.int64)
        fresh_idx = [k for k in range(n_inst) if fresh[k]]
        blocks = [self._fresh_rows(spec) for spec in (specs[k] for k in fresh_idx)]
        sizes = np.zeros(n_inst, dtype=np.int64)
        for k, (vid, _) in zip(fresh_idx, blocks, strict=True):
            sizes[k] = len(vid)
        bounds = None
        if len(fresh_idx) < n_inst:
            assert old is not None
            bounds = np.searchsorted(old.inst, np.arange(old.num_instances + 1))
            for k in range(n_inst):
                if not fresh[k]:
                    sizes[k] = bounds[k + 1] - bounds[k]
                    t[k] = old.t[k]
        # the fresh rows of all fresh instances, in instance order
        scene_of = np.array([specs[k].scene for k in fresh_idx], dtype=np.int64)
        counts = np.array([len(v) for v, _ in blocks], dtype=np.int64)
        vid_f = np.concatenate([v for v, _ in blocks]) if blocks else np.zeros(0, dtype=np.int64)
        row_f = np.concatenate([r for _, r in blocks]) if blocks else np.zeros(0, dtype=np.int64)
        at = row_f + np.repeat(np.array([specs[k].start for k in fresh_idx], dtype=np.int64), counts)
        prev_at = np.stack([at - 1, at - 2], axis=1)
        veh = np.repeat(self.scene_offset_vehicles[scene_of], counts) + vid_f
        new_fields: dict[str, np.ndarray] = {
            "inst": np.repeat(np.asarray(fresh_idx, dtype=np.int64), counts),
            "vid": vid_f,
            "log_row": row_f,
            "road": np.repeat(self.scene_road[scene_of], counts).astype(np.int64),
            "length": self._vehicle_length[veh],
            "width": self._vehicle_width[veh],
            "present": self.bank_present[at],
            "x": self.bank_x[at],
            "y": self.bank_y[at],
            "heading": self.bank_heading[at],
            "speed": self.bank_speed[at],
            "phi": self.bank_phi[at],
            "prev_speed": self.bank_speed[prev_at],
            "prev_heading": self.bank_heading[prev_at],
            "prev_phi": self.bank_phi[prev_at],
            "prev_valid": self.bank_present[prev_at],
        }
        new_frenet = [np.asarray(a[at], dtype=dt) for a, dt in zip(self.bank_frenet, _FRENET_DTYPES, strict=True)]
        if bounds is None:  # all fresh (a re-pack): the gathered rows are the state
            cat = new_fields
            frenet = Frenet(*new_frenet)
        else:
            assert old is not None
            # instance-ordered segments: a slice of the fresh rows or of the old state
            lo_f = np.concatenate([[0], np.cumsum(counts)])
            segments: list[tuple[bool, int, int]] = []
            j = 0
            for k in range(n_inst):
                if fresh[k]:
                    segments.append((True, int(lo_f[j]), int(lo_f[j + 1])))
                    j += 1
                else:
                    segments.append((False, int(bounds[k]), int(bounds[k + 1])))

            def merged(new: np.ndarray, kept: np.ndarray) -> np.ndarray:
                return np.concatenate([new[a:b] if is_new else kept[a:b] for is_new, a, b in segments])

            cat = {name: merged(new_fields[name], getattr(old, name)) for name in new_fields}
            frenet = Frenet(
                *(merged(n, np.asarray(o, dtype=dt)) for n, o, dt in zip(new_frenet, old.frenet, _FRENET_DTYPES, strict=True))
            )
        controlled = self._controlled_rows(specs, cat["inst"], cat["vid"], sizes)
        is_controlled = np.zeros(len(cat["inst"]), dtype=bool)
        is_controlled[controlled] = True
        cat["is_controlled"] = is_controlled
        return SimState(specs=specs, t=t, frenet=frenet, controlled=controlled, **cat)

    @staticmethod
    def _controlled_rows(specs: tuple[InstanceSpec, ...], inst: np.ndarray, vid: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """Flat rows of every instance's controlled vehicles, instance-major, in each spec's order."""
        ctrl = [np.asarray(spec.controlled, dtype=np.int64) for spec in specs]
        wanted_vid = np.concatenate(ctrl) if ctrl else np.zeros(0, dtype=np.int64)
        wanted_inst = np.repeat(np.arange(len(specs), dtype=np.int64), [len(c) for c in ctrl])
        # (instance, vehicle) as one key: sorted over the flat rows when each instance's vehicles are in id order
        span = int(max(int(vid.max(initial=0)), int(wanted_vid.max(initial=0)))) + 1
        keys = inst * span + vid
        if len(keys) > 1 and not bool(np.all(keys[1:] > keys[:-1])):  # not in id order: match instance by instance
            starts = np.concatenate([[0], np.cumsum(sizes)])
            return np.concatenate(
                [int(starts[k]) + _order_of(vid[starts[k] : starts[k + 1]], c) for k, c in enumerate(ctrl)]
            ).astype(np.int64)
        want = wanted_inst * span + wanted_vid
        pos = np.searchsorted(keys, want)
        if len(want) and (int(pos.max()) >= len(keys) or not np.array_equal(keys[pos], want)):
            raise ValueError("controlled vehicles are not among the instance's vehicles")
        return pos.astype(np.int64)

    def _fresh_rows(self, spec: InstanceSpec) -> tuple[np.ndarray, np.ndarray]:
        """Checked vehicles of one fresh instance (every one present at some frame of its window) and their bank rows.

        :return: ``(vid, row)``: vehicle indices in the scene, in id order, and the bank offset of each one's log row
        """
        scene = self.scenes[spec.scene]
        end = spec.start + spec.horizon
        if spec.start < 2 or end >= scene.num_frames:
            raise ValueError(
                f"instance of scene {scene.scene_id!r}: start {spec.start} and horizon {spec.horizon} need frames "
                f"[{spec.start - 2}, {end}] but the scene has 0..{scene.num_frames - 1}"
            )
        controlled = np.asarray(spec.controlled, dtype=np.int64)
        bad = controlled[(controlled < 0) | (controlled >= scene.num_vehicles)]
        if len(bad):
            raise ValueError(
                f"scene {scene.scene_id!r}: controlled vehicle index {int(bad[0])} is out of range 0..{scene.num_vehicles - 1}"
            )
        if len(np.unique(controlled)) != len(controlled):
            raise ValueError(f"scene {scene.scene_id!r}: a controlled vehicle is listed more than once in {controlled}")
        absent = ~scene.present[controlled, spec.start - 2 : end + 1].all(axis=1)
        if absent.any():
            raise ValueError(
                f"scene {scene.scene_id!r}: controlled vehicles must be present over frames {spec.start - 2}..{end}, "
                f"but vehicle index {int(controlled[absent][0])} (id {int(scene.vehicle_ids[controlled[absent][0]])}) is not"
            )
        vid = np.flatnonzero(scene.present[:, spec.start : end + 1].any(axis=1)).astype(np.int64)
        return vid, (self.scene_offset[spec.scene] + vid * scene.num_frames).astype(np.int64)

    # --------------------------------------------------------------------------------------------------------------
    def step(self, state: SimState, accel: np.ndarray, turn_rate: np.ndarray) -> tuple[SimState, StepResult]:
        """Advance every instance by one frame.

        :param state: the current state
        :param accel: (num_controlled,) accelerations in slot order, clipped to the bounds here. Units: m/s²
        :param turn_rate: (num_controlled,) turn rates in slot order, clipped to the bounds here. Units: rad/s
        :return: the new state and the controlled vehicles' observations and metrics
        """
        accel, turn_rate = dynamics.clip_action(
            np.asarray(accel, np.float64), np.asarray(turn_rate, np.float64), self.dynamics_config
        )
        new = self._advance(state, state.controlled, accel, turn_rate)
        return new, self._observe(new, accel)

    def advance(self, state: SimState, moving: np.ndarray, accel: np.ndarray, turn_rate: np.ndarray) -> SimState:
        """Advance every instance by one frame: ``moving`` vehicles follow the dynamics, every other one its log.

        :meth:`step` is this with ``moving = state.controlled``, followed by the observation; an env that drives
        another set of vehicles each step (the traffic of a traffic env) calls it directly. ``is_controlled`` is kept.

        :param state: the current state
        :param moving: (n,) flat indices of the vehicles driven this step (present now)
        :param accel: (n,) accelerations, clipped to the bounds here. Units: m/s²
        :param turn_rate: (n,) turn rates, clipped to the bounds here. Units: rad/s
        :return: the new state
        """
        accel, turn_rate = dynamics.clip_action(
            np.asarray(accel, np.float64), np.asarray(turn_rate, np.float64), self.dynamics_config
        )
        return self._advance(state, np.asarray(moving, dtype=np.int64), accel, turn_rate)

    def _advance(self, state: SimState, moving: np.ndarray, accel: np.ndarray, turn_rate: np.ndarray) -> SimState:
        """:meth:`advance` with the actions already clipped."""
        done = state.done
        if done.any():  # past the horizon the log gather would run into the next vehicle's row of the bank
            k = int(np.flatnonzero(done)[0])
            raise ValueError(f"instance {k} reached its horizon of {state.specs[k].horizon} steps: reset it before stepping")
        t = state.t + 1
        idx = state.log_row + (_spec_columns(state.specs)[0] + t)[state.inst]
        # logged vehicles replay the recording (fancy indexing copies)
        present = self.bank_present[idx]
        x = self.bank_x[idx]
        y = self.bank_y[idx]
        heading = self.bank_heading[idx]
        speed = self.bank_speed[idx]
        phi = self.bank_phi[idx]
        frenet = [a[idx] for a in self.bank_frenet]
        # the moving vehicles follow the dynamics and are projected onto the roadway
        c = moving
        if len(c):
            cfg = self.dynamics_config
            cx, cy, ch, cv = kernels.forward(state.x[c], state.y[c], state.heading[c], state.speed[c], accel, turn_rate, cfg)
            x[c], y[c], heading[c], speed[c], present[c] = cx, cy, ch, cv, True
            cf = kernels.project(self.roads, state.road[c], cx, cy)
            for arr, val in zip(frenet, cf, strict=True):
                arr[c] = val
            phi[c] = wrap_angle(ch - cf.lane_heading)
        return _evolve(
            state,
            t=t,
            x=x,
            y=y,
            heading=heading,
            speed=speed,
            present=present,
            phi=phi,
            prev_speed=_shifted(state.speed, state.prev_speed),
            prev_heading=_shifted(state.heading, state.prev_heading),
            prev_phi=_shifted(state.phi, state.prev_phi),
            prev_valid=_shifted(state.present, state.prev_valid),
            frenet=Frenet(*frenet),
        )

    def observe(self, state: SimState) -> StepResult:
        """Observations and metrics of the controlled vehicles at the current state (applied accel read as 0)."""
        return self._observe(state, np.zeros(len(state.controlled)))

    def _observe(self, state: SimState, accel: np.ndarray) -> StepResult:
        obs = compute_features(state.snapshot(), state.frenet, state.controlled, self.dt, self.observation_config)
        margin = self.metrics_config.offroad_margin
        f = FEATURE_INDEX
        offroad = (obs[:, f["distance_road_edge_left"]] < -margin) | (obs[:, f["distance_road_edge_right"]] < -margin)
        return StepResult(
            observation=obs,
            is_colliding=obs[:, f["is_colliding"]] > 0.5,
            is_offroad=offroad,
            hard_brake=accel <= self.metrics_config.hard_brake_accel,
            accel=accel,
        )

    def logged(self, state: SimState, vehicles: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The recording's values for flat vehicles at the current frame (default: the controlled ones).

        :return: dict of (len(vehicles),) arrays: x, y, heading, speed, present, lane_offset (Frenet t)
        """
        v = state.controlled if vehicles is None else np.asarray(vehicles)
        idx = state.log_row[v] + state.frame[v]
        return {
            "x": self.bank_x[idx],
            "y": self.bank_y[idx],
            "heading": self.bank_heading[idx],
            "speed": self.bank_speed[idx],
            "present": self.bank_present[idx],
            "lane_offset": self.bank_frenet.t[idx],
        }


#: dtypes of the Frenet fields in a state (the lane index, then the seven float fields)
_FRENET_DTYPES = (np.int64,) + (np.float64,) * 7

#: id of a specs tuple -> (the tuple, its starts, its horizons): a state's specs live as long as its instances, and
#: every step and info read these (the tuple is held, so its id cannot be reused while it is cached)
_SPEC_CACHE: dict[int, tuple[tuple[InstanceSpec, ...], np.ndarray, np.ndarray]] = {}


def _spec_columns(specs: tuple[InstanceSpec, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(starts, horizons)`` of the instances as read-only (num_instances,) int64 arrays, built once per specs tuple."""
    hit = _SPEC_CACHE.get(id(specs))
    if hit is not None and hit[0] is specs:
        return hit[1], hit[2]
    starts = np.array([s.start for s in specs], dtype=np.int64)
    horizons = np.array([s.horizon for s in specs], dtype=np.int64)
    starts.flags.writeable = horizons.flags.writeable = False
    if len(_SPEC_CACHE) >= 16:  # a few envs alternate at most (training, evaluation)
        _SPEC_CACHE.clear()
    _SPEC_CACHE[id(specs)] = (specs, starts, horizons)
    return starts, horizons


def _shifted(now: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """``np.stack([now, prev[:, 0]], axis=1)``: the (n, 2) history one step on, filled in place (cheaper at n ~ 1 000)."""
    out = np.empty((len(now), 2), dtype=np.result_type(now, prev))
    out[:, 0] = now
    out[:, 1] = prev[:, 0]
    return out


def _evolve(state: SimState, **changes: Any) -> SimState:
    """``dataclasses.replace(state, **changes)`` without re-running the frozen ``__init__`` (a step's fixed cost)."""
    new = object.__new__(SimState)
    new.__dict__.update(state.__dict__)
    new.__dict__.update(changes)
    return new


def _order_of(vids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Positions in ``vids`` of each id of ``wanted``, in ``wanted`` order (every id must be there)."""
    sorter = np.argsort(vids)
    pos = sorter[np.searchsorted(vids, wanted, sorter=sorter)]
    if not np.array_equal(vids[pos], wanted):
        raise ValueError("controlled vehicles are not among the instance's vehicles")
    return pos
