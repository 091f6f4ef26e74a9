"""TrafficVecEnv: one ego per env slot, in traffic that a driver of the package (or a trained model) drives.

Each slot is one scene instance: a recording, a start frame and an ego vehicle that the user's policy drives. Every
other vehicle of the instance is *traffic*: it enters at its first logged frame, from its logged state, and from its
second frame on it is driven by the traffic driver (or replays the log, for ``traffic="replay"``) until its last
logged frame, when it leaves. A vehicle whose logged box would overlap a vehicle already there when it enters waits
for the first later frame where it does not (the log has it there; a simulated vehicle may not be where the log had
it). All instances live in one simulator state, so the traffic of every slot is observed in one feature call and
driven in one batched call (one forward pass of a learned model).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from sb3_psgail.datatypes.operations import group_table, wrap_angle
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.one_world import OneWorldVecEnvMixin
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.config import DynamicsConfig, MetricsConfig, ObservationConfig
from sb3_psgail.sim.features import FEATURE_INDEX, NUM_FEATURES, boxes_overlap, compute_features, find_leaders
from sb3_psgail.sim.simulator import InstanceSpec, Simulator, SimState
from sb3_psgail.traffic.drivers import make_traffic
from sb3_psgail.traffic.ego_observation import KINEMATICS_COLUMNS, KinematicsConfig, kinematics_table

EgoObservation = Literal["features", "kinematics"]
#: collision kinds of the ego, at the first step of a contact (``info["collision_kind"]``)
COLLISION_KINDS = ("rear_ended", "front", "side", "sideswiped")
#: the kinds that count as the ego's fault
AT_FAULT_KINDS = ("front", "side")


@dataclass(frozen=True)
class TrafficReward:
    """The ego's reward per step, for AV training:

    .. math::

        r = w_p \\frac{v \\cos\\phi}{v_{ref}} - w_c\\,[\\text{colliding}] - w_o\\,[\\text{offroad}]
            - w_{comfort} \\frac{(a / a_{max})^2 + (\\omega / \\omega_{max})^2}{2}

    where :math:`v \\cos\\phi` is the ego's speed along its lane after the step, :math:`a, \\omega` its applied
    acceleration and turn rate and :math:`a_{max}, \\omega_{max}` the largest magnitudes the dynamics allow.

    :param progress: :math:`w_p`, weight of the progress along the lane
    :param collision: :math:`w_c`, penalty of a step in contact with another vehicle
    :param offroad: :math:`w_o`, penalty of a step offroad (more than ``MetricsConfig.offroad_margin`` past an edge)
    :param comfort: :math:`w_{comfort}`, weight of the squared normalised action
    :param reference_speed: :math:`v_{ref}`. Units: m/s
    """

    progress: float = 1.0
    collision: float = 10.0
    offroad: float = 10.0
    comfort: float = 0.1
    reference_speed: float = 30.0

    def __post_init__(self) -> None:
        for name in ("progress", "collision", "offroad", "comfort"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"TrafficReward.{name} must be finite, got {value}")
        if not self.reference_speed > 0:
            raise ValueError(f"TrafficReward.reference_speed must be > 0 m/s, got {self.reference_speed}")


class TrafficVecEnv(OneWorldVecEnvMixin, VecEnv):
    """Egos driven by the user's policy (one per slot) among traffic driven by ``traffic``.

    An episode of a slot starts at a sampled window of a sampled recording (or at the first window of the vehicle
    ``ego``), with the ego at its logged state, and ends at the horizon (a truncation), or earlier when the ego
    collides or goes offroad and the env was built to end on it (a termination). Ended slots are reset at once and
    ``infos[i]["terminal_observation"]`` holds their last observation, as in SB3's ``DummyVecEnv``.

    **Collision kinds.** At the first step of a contact the ego is classified against the vehicle it overlaps (the
    nearest by centre, if several): in the ego's frame (x along its heading), with ``L`` and ``W`` the sums of the two
    vehicles' lengths and widths, the other vehicle's centre ``(dx, dy)`` lies beyond one face of the combined box:
    ``rear_ended`` when ``dx < 0`` and ``|dy| / W < |dx| / L`` (it struck the ego's rear: not the ego's fault),
    ``front`` when ``dx > 0`` and ``|dy| / W < dx / L`` (the ego ran into it: the follower is the one to keep its
    distance), else a side contact. A side contact is the fault of whoever closed the lateral gap: with each
    vehicle's lateral speed across its lane, ``v sin(phi)``, taken towards the other one, it is ``side`` (the
    ego's fault) when the ego's is at least the other's, else ``sideswiped`` (the other moved into the ego). ``front``
    and ``side`` count as the ego's fault (:data:`AT_FAULT_KINDS`).

    **Hard brakes caused by the ego.** A traffic vehicle's step is a hard brake when its speed falls by at least
    ``-MetricsConfig.hard_brake_accel * dt``; it is caused by the ego when the ego was its leader (the nearest vehicle
    ahead in its lane, within ``caused_brake_distance``) at the start of the step.

    :param scenes: the recordings
    :param traffic: what drives the other vehicles, anything :func:`~sb3_psgail.traffic.drivers.make_traffic` takes: a
        pretrained driver's name, a saved model's path, ``"replay"``, ``"idm"``, ``"constant_velocity"``, a model, a driver
    :param n_envs: slots (egos, each in its own scene instance)
    :param horizon: steps per episode; with ``ego`` set, at most the steps that the ego's log has after the start
    :param prime_steps: logged frames the ego must have before the start (at least 2)
    :param ego: ``"sampled"`` (a random vehicle present over a whole window) or a vehicle id of the recordings
    :param scene: with a vehicle id: the recording holding it (index or scene id), needed only if several hold it
    :param observation: ``"features"`` (the 66 features) or ``"kinematics"`` (see
        :mod:`~sb3_psgail.traffic.ego_observation`)
    :param kinematics: rows and scales of the kinematics table
    :param reward: the reward weights
    :param terminate_on_collision: end the episode when the ego collides
    :param terminate_on_offroad: end it when the ego goes offroad
    :param ego_follows_log: the ego replays its own log and the actions are ignored (the sanity check of a traffic
        model: how the traffic behaves around a vehicle that drives as recorded)
    :param deterministic_traffic: a learned traffic model acts by the mode of its distribution
    :param caused_brake_distance: reach of the leader search for the hard brakes caused by the ego. Units: m
    :param seed: seed of the sampling of recordings, windows and egos
    :param dynamics_config: action bounds and integration (its dt must match the scenes')
    :param observation_config: feature settings
    :param metrics_config: offroad and hard-brake thresholds
    :param simulator: an existing simulator over ``scenes`` to share
    :param render_mode: ``"rgb_array"`` (default) for :meth:`render`
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        traffic: Any = "idm",
        n_envs: int = 1,
        horizon: int = 100,
        prime_steps: int = 5,
        ego: Literal["sampled"] | int = "sampled",
        scene: int | str | None = None,
        observation: EgoObservation = "features",
        kinematics: KinematicsConfig | None = None,
        reward: TrafficReward | None = None,
        terminate_on_collision: bool = True,
        terminate_on_offroad: bool = True,
        ego_follows_log: bool = False,
        deterministic_traffic: bool = True,
        caused_brake_distance: float = 50.0,
        seed: int | None = None,
        dynamics_config: DynamicsConfig | None = None,
        observation_config: ObservationConfig | None = None,
        metrics_config: MetricsConfig | None = None,
        simulator: Simulator | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if not isinstance(prime_steps, (int, np.integer)) or prime_steps < 2:
            raise ValueError(
                f"prime_steps must be an integer >= 2 (the temporal features need two frames), got {prime_steps!r}"
            )
        if observation not in ("features", "kinematics"):
            raise ValueError(f"observation must be 'features' or 'kinematics', got {observation!r}")
        if not caused_brake_distance > 0:
            raise ValueError(f"caused_brake_distance must be > 0 m, got {caused_brake_distance}")
        if len(scenes) == 0:
            raise ValueError("TrafficVecEnv needs at least one scene")
        self.scenes = tuple(scenes)
        self.sim = simulator or Simulator(self.scenes, dynamics_config, observation_config, metrics_config)
        self.horizon = int(horizon)
        self.prime_steps = int(prime_steps)
        self.observation = observation
        self.kinematics = kinematics or KinematicsConfig()
        self.reward = reward or TrafficReward()
        self.terminate_on_collision = bool(terminate_on_collision)
        self.terminate_on_offroad = bool(terminate_on_offroad)
        self.ego_follows_log = bool(ego_follows_log)
        self.caused_brake_distance = float(caused_brake_distance)
        self.render_mode = render_mode
        self.traffic = make_traffic(traffic, deterministic=deterministic_traffic)
        self._fixed_spec = self._ego_spec(ego, scene) if ego != "sampled" else None
        if self._fixed_spec is None and self.sim.max_window_count(self.horizon, self.prime_steps) == 0:
            held = ", ".join(f"{s.scene_id} ({s.num_frames} frames)" for s in self.scenes)
            raise ValueError(
                f"no recording has a vehicle present for a whole window of {self.prime_steps} + {self.horizon} + 1 frames "
                f"(the recordings hold: {held}); use a shorter horizon or prime_steps"
            )
        if observation == "features":
            observation_space: gym.spaces.Box = gym.spaces.Box(-np.inf, np.inf, shape=(NUM_FEATURES,), dtype=np.float32)
        else:
            shape = (self.kinematics.n_vehicles, len(KINEMATICS_COLUMNS))
            observation_space = gym.spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(int(n_envs), observation_space, action_space)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._vehicle_ids = np.concatenate([s.vehicle_ids for s in self.scenes]).astype(np.int64)
        self._state: SimState | None = None
        self._actions: np.ndarray | None = None
        dc = self.sim.dynamics_config
        self._action_scale = (max(abs(b) for b in dc.accel_bounds), max(abs(b) for b in dc.turn_rate_bounds))

    # ------------------------------------------------------------------------------------------------------------------
    # episodes
    def _ego_spec(self, vehicle_id: Any, scene: int | str | None) -> InstanceSpec:
        """The instance of a given ego: its recording, its first window and the horizon its log allows."""
        if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, (int, np.integer)):
            raise ValueError(f"ego must be 'sampled' or an integer vehicle id, got {vehicle_id!r}")
        holders = [i for i, s in enumerate(self.scenes) if int(vehicle_id) in set(s.vehicle_ids.tolist())]
        if scene is not None:
            index = (
                scene
                if isinstance(scene, (int, np.integer))
                else next((i for i, s in enumerate(self.scenes) if s.scene_id == scene), None)
            )
            if index is None or not 0 <= int(index) < len(self.scenes):
                raise ValueError(f"scene {scene!r} is not among the recordings ({[s.scene_id for s in self.scenes]})")
            if int(index) not in holders:
                raise ValueError(f"vehicle id {vehicle_id} is not in recording {self.scenes[int(index)].scene_id!r}")
            holders = [int(index)]
        if not holders:
            raise ValueError(f"vehicle id {vehicle_id} is in none of the {len(self.scenes)} recordings")
        if len(holders) > 1:
            names = [self.scenes[i].scene_id for i in holders]
            raise ValueError(f"vehicle id {vehicle_id} is in several recordings ({names}): pass scene= to pick one")
        k = holders[0]
        rec = self.scenes[k]
        v = int(np.flatnonzero(rec.vehicle_ids == vehicle_id)[0])
        frames = np.flatnonzero(rec.present[v])
        first, last = int(frames[0]), int(frames[-1])
        start = max(first + self.prime_steps, 2)
        if not rec.present[v, first : last + 1].all():
            raise ValueError(f"vehicle id {vehicle_id} of {rec.scene_id!r} has gaps in its log; pick another ego")
        horizon = min(self.horizon, last - start, rec.num_frames - 1 - start)
        if horizon < 1:
            raise ValueError(
                f"vehicle id {vehicle_id} of {rec.scene_id!r} is logged over frames {first}..{last}: too short for "
                f"{self.prime_steps} priming frames and one step"
            )
        return InstanceSpec(scene=k, start=start, controlled=np.array([v], dtype=np.int64), horizon=int(horizon))

    def _sample_spec(self) -> InstanceSpec:
        """An instance with a random ego present over a whole window (uniform over windows, then over vehicles)."""
        if self._fixed_spec is not None:
            return self._fixed_spec
        windows = [np.flatnonzero(c >= 1) for c in self.sim.window_counts(self.horizon, self.prime_steps)]
        sizes = np.array([len(w) for w in windows])
        cum = np.cumsum(sizes)
        pick = int(self._rng.integers(cum[-1]))
        k = int(np.searchsorted(cum, pick, side="right"))
        start = int(windows[k][pick - (cum[k] - sizes[k])])
        cand = self.sim.window_candidates(k, start, self.horizon, self.prime_steps)
        ego = int(self._rng.choice(cand))
        return InstanceSpec(scene=k, start=start, controlled=np.array([ego], dtype=np.int64), horizon=self.horizon)

    def reset(self) -> VecEnvObs:
        """Start a new episode in every slot; returns the egos' first observations."""
        if self._seed is not None and self._state is None:
            self._rng = np.random.default_rng(self._seed)
        state, _ = self.sim.reset([self._sample_spec() for _ in range(self.num_envs)])
        self.traffic.reset(state.num_vehicles, self._rng)
        self._acted = np.zeros(state.num_vehicles, dtype=bool)
        self._was_colliding = np.zeros(self.num_envs, dtype=bool)
        self._set_state(state)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._ego_obs()

    def _set_state(self, state: SimState) -> None:
        """Take a new state and observe it: ego and traffic features in one call."""
        old = self._state
        self._state = state
        if old is None or old.specs is not state.specs or old.controlled is not state.controlled:  # a reset
            self._starts = np.array([s.start for s in state.specs], dtype=np.int64)
            ego = state.controlled  # one per instance, in instance order
            is_ego = np.zeros(state.num_vehicles, dtype=bool)
            is_ego[ego] = True
            self._ego, self._is_ego = ego, is_ego
        ego, is_ego = self._ego, self._is_ego
        self._traffic_idx = np.flatnonzero(state.present & ~is_ego)
        observed = np.concatenate([ego, self._traffic_idx])
        feats = compute_features(state.snapshot(), state.frenet, observed, self.sim.dt, self.sim.observation_config)
        f = FEATURE_INDEX
        margin = self.sim.metrics_config.offroad_margin
        self._features = feats
        self._colliding = feats[:, f["is_colliding"]] > 0.5
        self._offroad = (feats[:, f["distance_road_edge_left"]] < -margin) | (
            feats[:, f["distance_road_edge_right"]] < -margin
        )

    def _led_by_ego(self, state: SimState) -> np.ndarray:
        """(num_vehicles,) bool: the vehicles whose leader (nearest ahead in their lane, within
        ``caused_brake_distance``) is an ego, in ``state``."""
        leader, _ = find_leaders(state.inst, state.frenet.lane, state.frenet.s, state.present, self.caused_brake_distance)
        led = np.zeros(state.num_vehicles, dtype=bool)
        has = leader >= 0
        led[has] = self._is_ego[leader[has]]
        return led

    def _ego_obs(self) -> np.ndarray:
        assert self._state is not None
        if self.observation == "features":
            return self._features[: self.num_envs].astype(np.float32)
        return kinematics_table(self._state, self._ego, self.kinematics)

    # ------------------------------------------------------------------------------------------------------------------
    # stepping
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        st = self._state
        if st is None:
            raise RuntimeError("call reset() before step()")
        actions = self._actions
        if actions is None or actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {None if actions is None else actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        cfg = self.sim.dynamics_config
        ego_accel, ego_turn = dynamics.denormalize_action(actions, cfg)
        # ---- the traffic acts on what it observed at the end of the last step
        traffic = self._traffic_idx
        next_frame = self._starts[st.inst[traffic]] + st.t[st.inst[traffic]] + 1
        stays = self.sim.bank_present[st.log_row[traffic] + next_frame]
        if self.traffic.follows_log or len(traffic) == 0:
            moving_traffic = traffic[:0]
            t_accel = t_turn = np.zeros(0)
        else:
            entered = ~self._acted[traffic]
            t_actions = self.traffic.act(self._features[self.num_envs :], traffic, entered, st, self.sim)
            self._acted[traffic] = True
            t_accel, t_turn = dynamics.denormalize_action(t_actions[stays], cfg)
            moving_traffic = traffic[stays]
        if self.ego_follows_log:
            moving, accel, turn = moving_traffic, t_accel, t_turn
        else:
            moving = np.concatenate([self._ego, moving_traffic])
            accel, turn = np.concatenate([ego_accel, t_accel]), np.concatenate([ego_turn, t_turn])
        new = _advance(self.sim, st, moving, accel, turn)
        # ---- traffic metrics of the step (per instance): hard brakes, those the ego caused
        both = st.present & new.present & ~self._is_ego
        hard = both & ((new.speed - st.speed) <= self.sim.metrics_config.hard_brake_accel * self.sim.dt)
        n_inst = self.num_envs
        hard_brakes = np.bincount(st.inst[hard], minlength=n_inst)
        caused = np.zeros_like(hard_brakes)
        if hard.any():  # who follows an ego is needed only for the (rare) steps with a hard brake
            caused = np.bincount(st.inst[hard & self._led_by_ego(st)], minlength=n_inst)
        self._acted &= new.present  # a vehicle that left and comes back starts afresh
        self._set_state(new)
        # ---- the ego's outcome
        colliding = self._colliding[:n_inst]
        offroad = self._offroad[:n_inst]
        e = self._ego
        phi = wrap_angle(new.heading[e] - new.frenet.lane_heading[e])
        along = new.speed[e] * np.cos(phi)
        applied_accel = (new.speed[e] - st.speed[e]) / self.sim.dt
        w = self.reward
        comfort = ((ego_accel / self._action_scale[0]) ** 2 + (ego_turn / self._action_scale[1]) ** 2) / 2
        rewards = (
            w.progress * along / w.reference_speed
            - w.collision * colliding
            - w.offroad * offroad
            - w.comfort * (0.0 if self.ego_follows_log else comfort)
        ).astype(np.float32)
        onset = colliding & ~self._was_colliding
        kinds = self._collision_kinds(np.flatnonzero(onset))
        self._was_colliding = colliding.copy()
        t_inst = new.inst[self._traffic_idx]
        t_col = np.bincount(t_inst, self._colliding[n_inst:], minlength=n_inst)
        t_off = np.bincount(t_inst, self._offroad[n_inst:], minlength=n_inst)
        n_traffic = np.bincount(t_inst, minlength=n_inst)
        truncated = new.done
        terminated = np.zeros(n_inst, dtype=bool)
        if self.terminate_on_collision:
            terminated |= colliding
        if self.terminate_on_offroad:
            terminated |= offroad
        dones = truncated | terminated
        obs = self._ego_obs()
        vids = self._vehicle_ids[self.sim.scene_offset_vehicles[[s.scene for s in new.specs]] + new.vid[e]]
        infos: list[dict[str, Any]] = []
        for i in range(n_inst):  # one dict per slot (ego), as SB3 expects
            infos.append(
                {
                    "vehicle_id": int(vids[i]),
                    "scene_id": self.scenes[new.specs[i].scene].scene_id,
                    "step": int(new.t[i]),
                    "is_colliding": bool(colliding[i]),
                    "is_offroad": bool(offroad[i]),
                    "collision_kind": kinds.get(i),
                    "progress": float(along[i] * self.sim.dt),
                    "speed": float(new.speed[e[i]]),
                    "accel": float(applied_accel[i]),
                    "n_traffic": int(n_traffic[i]),
                    "traffic_colliding": int(t_col[i]),
                    "traffic_offroad": int(t_off[i]),
                    "traffic_hard_brakes": int(hard_brakes[i]),
                    "traffic_hard_brakes_caused": int(caused[i]),
                }
            )
        if dones.any():
            ended = np.flatnonzero(dones)
            for j in ended.tolist():
                infos[j]["terminal_observation"] = obs[j]
                infos[j]["TimeLimit.truncated"] = bool(truncated[j] and not terminated[j])
            self._reset_instances(ended)
            obs = self._ego_obs()
        return obs, rewards, dones, infos

    def _collision_kinds(self, slots: np.ndarray) -> dict[int, str]:
        """The kind of contact (:data:`COLLISION_KINDS`) of the egos of ``slots``, against the nearest overlapping vehicle."""
        if len(slots) == 0:
            return {}
        st = self._state
        assert st is not None
        e = self._ego[slots]
        table, _ = group_table(st.inst, st.present)
        members = table[st.inst[e]]
        m = np.where(members >= 0, members, 0)
        valid = (members >= 0) & (members != e[:, None])
        over = valid & boxes_overlap(
            st.x[e, None], st.y[e, None], st.heading[e, None], st.length[e, None], st.width[e, None],
            st.x[m], st.y[m], st.heading[m], st.length[m], st.width[m],
        )  # fmt: skip
        dx, dy = st.x[m] - st.x[e, None], st.y[m] - st.y[e, None]
        dist = np.where(over, np.hypot(dx, dy), np.inf)
        col = np.argmin(dist, axis=1)
        rows = np.arange(len(e))
        other = m[rows, col]
        c, s = np.cos(st.heading[e]), np.sin(st.heading[e])
        lon = dx[rows, col] * c + dy[rows, col] * s
        lat = -dx[rows, col] * s + dy[rows, col] * c
        big_l = st.length[e] + st.length[other]
        big_w = st.width[e] + st.width[other]
        beyond_end = np.abs(lat) / big_w < np.abs(lon) / big_l
        # lateral speeds across the lane, towards the other vehicle (its side of the ego in the lane frame at the ego)
        psi = st.frenet.lane_heading[e]
        side_of_other = np.sign(-dx[rows, col] * np.sin(psi) + dy[rows, col] * np.cos(psi))
        ego_towards = st.speed[e] * np.sin(st.phi[e]) * side_of_other
        other_towards = -st.speed[other] * np.sin(st.phi[other]) * side_of_other
        out = {}
        for i, slot in enumerate(slots):  # the few egos that start a contact this step
            if not np.isfinite(dist[i, col[i]]):
                out[int(slot)] = "side"  # contact flagged by the features with no overlapping box here: keep a kind
            elif beyond_end[i]:
                out[int(slot)] = "rear_ended" if lon[i] < 0 else "front"
            else:
                out[int(slot)] = "side" if ego_towards[i] >= other_towards[i] else "sideswiped"
        return out

    def _reset_instances(self, ended: np.ndarray) -> None:
        """Replace the ended instances by new ones; the traffic drivers' memory follows the vehicles that stay."""
        old = self._state
        assert old is not None
        specs = [self._sample_spec() for _ in ended]
        if len(ended) == self.num_envs:
            new, _ = self.sim.reset(specs)
            self.traffic.reset(new.num_vehicles, self._rng)
            self._acted = np.zeros(new.num_vehicles, dtype=bool)
        else:
            new = self.sim.reset_instances(old, ended.tolist(), specs)
            old_of_new = np.full(new.num_vehicles, -1, dtype=np.int64)
            fresh = set(ended.tolist())
            for k in range(self.num_envs):  # once per instance, at resets only
                if k not in fresh:
                    old_of_new[new.inst == k] = np.flatnonzero(old.inst == k)
            self.traffic.remap(old_of_new)
            kept = old_of_new >= 0
            acted = np.zeros(new.num_vehicles, dtype=bool)
            acted[kept] = self._acted[old_of_new[kept]]
            self._acted = acted
        self._was_colliding[ended] = False
        self._set_state(new)

    # ------------------------------------------------------------------------------------------------------------------
    # VecEnv plumbing
    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render(instance=i) for i in range(self.num_envs)]

    def render(self, mode: str | None = None, instance: int = 0) -> np.ndarray | None:  # type: ignore[override]
        """Top-down RGB frame of one slot: the ego green, driven traffic blue, replayed vehicles grey, contacts red.

        :param mode: only ``"rgb_array"``
        :param instance: which slot
        :return: (H, W, 3) uint8 image
        """
        from sb3_psgail.traffic.render import render_traffic

        mode = mode or self.render_mode or "rgb_array"
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r} is not supported; use 'rgb_array'")
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        colliding = np.zeros(self._state.num_vehicles, dtype=bool)
        observed = np.concatenate([self._ego, self._traffic_idx])
        colliding[observed] = self._colliding
        driven = np.zeros(self._state.num_vehicles, dtype=bool)
        if not self.traffic.follows_log:
            driven[self._traffic_idx] = True
        return render_traffic(self.sim, self._state, instance, self._ego[instance], driven, colliding)

    def current_state(self) -> SimState:
        """The whole world now (every vehicle of every slot's instance)."""
        if self._state is None:
            raise RuntimeError("call reset() before current_state()")
        return self._state

    @property
    def ego_vehicles(self) -> np.ndarray:
        """(n_envs,) flat indices of the egos, slot by slot."""
        return self._ego

    @property
    def traffic_vehicles(self) -> np.ndarray:
        """(n,) flat indices of the traffic vehicles present now (the ones the traffic driver acts on next)."""
        return self._traffic_idx


def _advance(sim: Simulator, state: SimState, moving: np.ndarray, accel: np.ndarray, turn: np.ndarray) -> SimState:
    """One frame: ``moving`` vehicles follow the dynamics, every other vehicle its log (entering as described above).

    :param sim: the simulator (log bank, roadways, dynamics)
    :param state: the current state
    :param moving: (n,) flat indices of the vehicles driven this step (each present now and in the log at the next frame)
    :param accel: (n,) accelerations. Units: m/s²
    :param turn: (n,) turn rates. Units: rad/s
    :return: the next state
    """
    new = sim.advance(state, moving, accel, turn)
    present = new.present
    # a vehicle entering where another one already is waits for a later frame
    entering = np.flatnonzero(present & ~state.present)
    if len(entering):
        x, y, heading = new.x, new.y, new.heading
        settled = present.copy()
        settled[entering] = False
        table, _ = group_table(state.inst, settled)
        members = table[state.inst[entering]] if len(table) else np.full((len(entering), 1), -1)
        m = np.where(members >= 0, members, 0)
        hit = (members >= 0) & boxes_overlap(
            x[entering, None], y[entering, None], heading[entering, None], state.length[entering, None],
            state.width[entering, None], x[m], y[m], heading[m], state.length[m], state.width[m],
        )  # fmt: skip
        present[entering[hit.any(axis=1)]] = False  # the new state's own array: nothing else holds it
    is_controlled = np.zeros(state.num_vehicles, dtype=bool)
    is_controlled[moving] = True
    object.__setattr__(new, "is_controlled", is_controlled)  # the new state's field, before anyone reads it
    return new
