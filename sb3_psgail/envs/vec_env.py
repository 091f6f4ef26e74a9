"""DrivingVecEnv: an SB3 VecEnv in which every controlled vehicle is one env slot.

A single SB3 policy acting on all slots is parameter sharing, with no change to SB3. The slots are filled by packing
scene instances side by side: 100 slots can be 100 single-agent scenes (GAIL), 10 scenes of 10 agents (early in the
PS-GAIL curriculum) or 1 scene of 100 agents. This is the only stateful layer: it holds the current
:class:`~sb3_psgail.sim.simulator.SimState` and asks the stateless simulator for the next one.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.infos import StepBatch
from sb3_psgail.envs.one_world import OneWorldVecEnvMixin
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.config import DynamicsConfig, MetricsConfig, ObservationConfig
from sb3_psgail.sim.features import NUM_FEATURES
from sb3_psgail.sim.simulator import InstanceSpec, Simulator, SimState, StepResult
from sb3_psgail.visualization.state_view import render_state

AgentsPerScene = int | Literal["all"]


class DrivingVecEnv(OneWorldVecEnvMixin, VecEnv):
    """Vectorised highway scenes with one env slot per controlled vehicle.

    Each episode of a scene instance starts at a sampled frame of a sampled recording; the controlled vehicles are
    sampled without replacement among those present over the whole window (``prime_steps`` frames before the start to
    ``horizon`` frames after it) and start from their logged state; every other vehicle replays the log. All slots of an
    instance end together at the horizon (a truncation: ``TimeLimit.truncated`` is set and the value is bootstrapped),
    or earlier when ``terminate_on_collision`` / ``terminate_on_offroad`` end it (a termination). Done instances are
    reset automatically and ``infos[i]["terminal_observation"]`` holds the last observation, as in SB3.

    Episode length following the data: with ``min_horizon`` set, an instance controlling ``k`` vehicles of scene ``s``
    lasts ``H_s(k) = min(horizon, R_s(k))`` steps, where ``R_s(k)`` is the longest window of that recording over which
    ``k`` (controllable) vehicles are present throughout; recordings with ``H_s(k) < min_horizon`` do not serve ``k``.
    Long recordings thus give ``horizon``-step episodes and short ones as long as they last, in one env. Each instance
    ends at its own horizon (a truncation, bootstrapped like the fixed horizon's) and is replaced alone by one of the
    same size. A recording with fewer than ``agents_per_scene`` vehicles present over a ``min_horizon`` window still
    serves, with as many as it has, so that a curriculum of 10 to 100 agents keeps the car-following pairs (one
    controllable vehicle) in the mix. With ``"all"`` an instance lasts ``H_s(1)`` steps and controls every vehicle
    present throughout it.

    Slot layout: instances are packed in order, each taking a contiguous run of slots. When every instance ends at the
    same step (the default, fixed-horizon case) all of them are re-packed, and a new ``agents_per_scene`` takes effect
    then; an instance that ends alone (early termination) is replaced by one controlling the same number of slots, so
    the other instances' slots, and the recurrent states tied to them, stay where they are.

    The environment reward is the negative sum of ``reward_weights`` times (collision, offroad, hard brake)
    indicators; GAIL replaces it with the discriminator's reward (see ``VecDiscriminatorReward``), and reward augmentation
    adds it back.

    :param scenes: the recordings to sample from
    :param n_slots: number of env slots (controlled vehicles in total), fixed for the life of the env
    :param agents_per_scene: vehicles controlled per instance, or ``"all"`` for all candidates of the window
    :param horizon: steps per episode (200 = 20 s in the paper)
    :param prime_steps: logged frames a controlled vehicle must have before the start (at least 2, for the temporal
        features)
    :param seed: seed of the sampling of recordings, start frames and vehicles
    :param terminate_on_collision: end an instance's episode when one of its controlled vehicles collides
    :param terminate_on_offroad: end it when one goes offroad
    :param reward_weights: weights of the (collision, offroad, hard brake) penalties of the environment reward
    :param dynamics_config: action bounds and integration (its dt must match the scenes')
    :param observation_config: feature settings
    :param metrics_config: offroad and hard-brake thresholds
    :param render_mode: ``"rgb_array"`` (default) for :meth:`render`
    :param simulator: an existing simulator over ``scenes`` to share (its log projections are reused)
    :param min_horizon: None (default): every episode lasts ``horizon`` steps and recordings too short for it are not
        used. An int in ``[1, horizon]``: each instance's horizon follows its recording (see above), and no episode is
        shorter than this
    :param controllable: per scene, a (num_vehicles,) bool mask of the vehicles that may be controlled, or None for
        all of them (None: every vehicle of every scene); the others always replay the log. E.g. only the follower of
        a car-following pair, whose leader's own leader is not in the recording
    :param scene_weights: per scene, a weight >= 0: its share of the controlled vehicles drawn (an instance of
        ``k_s`` vehicles is drawn with probability proportional to ``weight / k_s`` among the scenes that can serve
        the request; its start frame is then uniform). None: uniform over all (scene, start frame) windows, so long
        recordings are sampled in proportion to their length
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        n_slots: int = 100,
        agents_per_scene: AgentsPerScene = 1,
        horizon: int = 200,
        prime_steps: int = 5,
        seed: int | None = None,
        terminate_on_collision: bool = False,
        terminate_on_offroad: bool = False,
        reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
        dynamics_config: DynamicsConfig | None = None,
        observation_config: ObservationConfig | None = None,
        metrics_config: MetricsConfig | None = None,
        render_mode: str | None = "rgb_array",
        simulator: Simulator | None = None,
        min_horizon: int | None = None,
        controllable: Sequence[np.ndarray | None] | None = None,
        scene_weights: Sequence[float] | None = None,
    ) -> None:
        if not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
            raise ValueError(f"n_slots must be an integer >= 1, got {n_slots!r}")
        if not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if not isinstance(prime_steps, (int, np.integer)) or prime_steps < 2:
            raise ValueError(
                f"prime_steps must be an integer >= 2 (the temporal features need two frames), got {prime_steps!r}"
            )
        if len(scenes) == 0:
            raise ValueError("DrivingVecEnv needs at least one scene")
        self.scenes = tuple(scenes)
        self.sim = (
            simulator if simulator is not None else Simulator(self.scenes, dynamics_config, observation_config, metrics_config)
        )
        self.horizon = int(horizon)
        self.prime_steps = int(prime_steps)
        self.terminate_on_collision = terminate_on_collision
        self.terminate_on_offroad = terminate_on_offroad
        self.reward_weights = tuple(float(w) for w in reward_weights)
        if len(self.reward_weights) != 3 or not np.isfinite(self.reward_weights).all():
            raise ValueError(
                f"reward_weights must be three finite (collision, offroad, hard_brake) weights, got {reward_weights!r}"
            )
        self.render_mode = render_mode
        self.min_horizon = self._check_min_horizon(min_horizon)
        self._controllable = self._check_controllable(controllable)
        self._scene_weights = self._check_scene_weights(scene_weights)
        #: True where sampling follows the old fixed-horizon, all-vehicles, uniform-window rule exactly
        self._plain = self.min_horizon is None and controllable is None and scene_weights is None
        # per (vehicles asked for, exact): (vehicles, horizon and serving start frames of each scene)
        self._served: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = {}
        self._spans = [scene.present_span() for scene in self.scenes]
        self._candidate_counts = self._count_candidates()
        self._window_cache: tuple[list[np.ndarray], dict[int, tuple[list[np.ndarray], np.ndarray]]] = (
            self._candidate_counts,
            {},
        )
        self.agents_per_scene: AgentsPerScene = self._check_agents(agents_per_scene)
        observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(NUM_FEATURES,), dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(int(n_slots), observation_space, action_space)
        self._rng = np.random.default_rng(seed)
        self._seed = seed
        self._vehicle_ids = np.concatenate([s.vehicle_ids for s in self.scenes]).astype(np.int64)
        self._state: SimState | None = None
        self._last: StepResult | None = None
        self._actions: np.ndarray | None = None
        self._slot_instance = np.zeros(self.num_envs, dtype=np.int64)
        # the info columns that only a re-pack changes, and the specs and slot map they were built for
        self._slot_identity: tuple[tuple[InstanceSpec, ...], np.ndarray, dict[str, np.ndarray]] | None = None

    # ------------------------------------------------------------------------------------------------------------------
    # sampling of instances
    def _check_min_horizon(self, min_horizon: int | None) -> int | None:
        if min_horizon is None:
            return None
        if (
            isinstance(min_horizon, bool)
            or not isinstance(min_horizon, (int, np.integer))
            or not 1 <= min_horizon <= self.horizon
        ):
            raise ValueError(f"min_horizon must be None or an integer in [1, horizon={self.horizon}], got {min_horizon!r}")
        return int(min_horizon)

    def _check_controllable(self, controllable: Sequence[np.ndarray | None] | None) -> list[np.ndarray]:
        masks = []
        if controllable is not None and len(controllable) != len(self.scenes):
            raise ValueError(
                f"controllable must hold one mask (or None) per scene: {len(self.scenes)}, got {len(controllable)}"
            )
        for i, scene in enumerate(self.scenes):
            mask = None if controllable is None else controllable[i]
            if mask is None:
                masks.append(np.ones(scene.num_vehicles, dtype=bool))
                continue
            mask = np.asarray(mask)
            if mask.dtype != bool or mask.shape != (scene.num_vehicles,):
                raise ValueError(
                    f"controllable[{i}] (scene {scene.scene_id!r}) must be a bool array of shape ({scene.num_vehicles},), "
                    f"got dtype {mask.dtype} and shape {mask.shape}"
                )
            masks.append(mask.copy())
        return masks

    def _check_scene_weights(self, weights: Sequence[float] | None) -> np.ndarray | None:
        if weights is None:
            return None
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(self.scenes),) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise ValueError(
                f"scene_weights must be {len(self.scenes)} finite weights >= 0 (one per scene) with a positive sum, "
                f"got {weights!r}"
            )
        return w

    def _count_candidates(self) -> list[np.ndarray]:
        """For every scene, the number of vehicles present over the window of each start frame (0 if it does not fit).

        With ``min_horizon`` the window is the shortest episode's, ``min_horizon`` steps.
        """
        if self._plain:
            return list(self.sim.window_counts(self.horizon, self.prime_steps))
        shortest = self.horizon if self.min_horizon is None else self.min_horizon
        return [(self._reach(s) >= shortest).sum(axis=0) for s in range(len(self.scenes))]

    def _reach(self, s: int) -> np.ndarray:
        """(num_vehicles, num_frames): for a start frame, how many steps a controllable vehicle stays present after it.

        -1 where the vehicle is not controllable or not present over the ``prime_steps`` frames before the start.
        """
        first, last = self._spans[s]
        starts = np.arange(self.scenes[s].num_frames)
        reach = last[:, None] - starts[None, :]
        ok = self._controllable[s][:, None] & (first[:, None] <= starts[None, :] - self.prime_steps) & (reach >= 0)
        return np.where(ok, reach, -1)

    def _served_by(self, k: int, exact: bool = True) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """What each scene serves when ``k`` vehicles are asked for.

        :param k: vehicles asked for
        :param exact: True: only scenes that can serve ``k``; False (with ``min_horizon``): each scene serves
            ``min(k, most it has present over a min_horizon window)``
        :return: ``(vehicles, horizon, start frames)`` per scene; vehicles and horizon 0 where the scene serves none
        """
        key = (int(k), bool(exact))
        cached = self._served.get(key)
        if cached is not None:
            return cached
        counts = np.zeros(len(self.scenes), dtype=np.int64)
        horizons = np.zeros(len(self.scenes), dtype=np.int64)
        starts: list[np.ndarray] = []
        shortest = self.horizon if self.min_horizon is None else self.min_horizon
        for s in range(len(self.scenes)):  # once per recording and k
            most = int(self._candidate_counts[s].max(initial=0))
            k_s = k if exact or self.min_horizon is None else min(k, most)
            if k_s < 1 or most < k_s:
                starts.append(np.zeros(0, dtype=np.int64))
                continue
            reach = self._reach(s)
            # the k-th longest stay from each start frame: k vehicles can be controlled that long from there
            kth = -np.partition(-reach, k_s - 1, axis=0)[k_s - 1]
            h = min(self.horizon, int(kth.max(initial=-1)))
            if h < shortest:
                starts.append(np.zeros(0, dtype=np.int64))
                continue
            counts[s], horizons[s] = k_s, h
            starts.append(np.flatnonzero(kth >= h).astype(np.int64))
        self._served[key] = (counts, horizons, starts)
        return self._served[key]

    @property
    def observation_config(self) -> ObservationConfig:
        """The feature settings of the observations (the simulator's), which a model trained here is saved with."""
        return self.sim.observation_config

    @property
    def max_agents_per_scene(self) -> int:
        """Most vehicles any recording has present over a whole window."""
        return int(max(int(c.max()) for c in self._candidate_counts))

    def _check_agents(self, k: AgentsPerScene) -> AgentsPerScene:
        """Validate ``agents_per_scene`` against what the recordings can serve."""
        most = self.max_agents_per_scene
        if most == 0:
            held = ", ".join(f"{s.source or s.scene_id} ({s.num_frames} frames)" for s in self.scenes)
            raise ValueError(
                f"no recording has a vehicle present for a whole window of {self.prime_steps} + {self.horizon} + 1 frames; "
                f"the recordings hold: {held}. Use a shorter horizon or prime_steps."
            )
        if k == "all":
            return k
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"agents_per_scene must be an integer >= 1 or 'all', got {k!r}")
        if k > most:
            per_scene = ", ".join(
                f"{s.scene_id}: {int(c.max())}" for s, c in zip(self.scenes, self._candidate_counts, strict=True)
            )
            raise ValueError(
                f"agents_per_scene={k} but no recording has more than {most} vehicles present over a window of "
                f"{self.prime_steps} + {self.horizon} frames (most per recording: {per_scene})"
            )
        return int(k)

    def set_agents_per_scene(self, k: AgentsPerScene) -> None:
        """Change how many vehicles each instance controls; takes effect at the next re-pack of the instances.

        :param k: vehicles per instance, or ``"all"``
        """
        self.agents_per_scene = self._check_agents(k)

    def _sample_spec(self, want: int | None, exact: bool = True) -> InstanceSpec:
        """A random instance controlling ``want`` vehicles (None: all candidates of the window).

        :param want: vehicles to control
        :param exact: False lets a recording with fewer serve as many as it has (only with ``min_horizon``)
        """
        if not self._plain:
            return self._sample_spec_by_data(want, exact)
        need = 1 if want is None else want
        windows, ends = self._windows_for(need)
        if ends[-1] == 0:
            raise ValueError(f"no window of any recording has {need} vehicles present throughout")
        # uniform over all (recording, start frame) windows that can serve the request
        pick = int(self._rng.integers(ends[-1]))
        scene = int(np.searchsorted(ends, pick, side="right"))
        start = int(windows[scene][pick - (ends[scene] - len(windows[scene]))])
        cand = self.sim.window_candidates(scene, start, self.horizon, self.prime_steps)
        n = len(cand) if want is None else want
        chosen = np.sort(self._rng.choice(cand, size=n, replace=False))
        return InstanceSpec(scene=scene, start=start, controlled=chosen.astype(np.int64), horizon=self.horizon)

    def _sample_spec_by_data(self, want: int | None, exact: bool) -> InstanceSpec:
        """:meth:`_sample_spec` with per-scene horizons, controllable masks and scene weights."""
        need = 1 if want is None else want
        counts, horizons, starts = self._served_by(need, exact or want is None)
        sizes = np.array([len(w) for w in starts])
        if sizes.sum() == 0:
            raise ValueError(f"no window of any recording has {need} controllable vehicles present throughout")
        if self._scene_weights is None:  # uniform over all (recording, start frame) windows
            pick = int(self._rng.integers(sizes.sum()))
            scene = int(np.searchsorted(np.cumsum(sizes), pick, side="right"))
            start = int(starts[scene][pick - (np.cumsum(sizes)[scene] - sizes[scene])])
        else:
            # a weight is a share of the controlled vehicles: an instance of k_s vehicles is drawn 1 / k_s as often
            w = np.where(sizes > 0, self._scene_weights / np.maximum(counts, 1), 0.0)
            if w.sum() <= 0:
                raise ValueError(f"every recording that can serve {need} vehicles has scene weight 0")
            scene = int(self._rng.choice(len(w), p=w / w.sum()))
            start = int(starts[scene][self._rng.integers(sizes[scene])])
        h = int(horizons[scene])
        cand = self.sim.window_candidates(scene, start, h, self.prime_steps)
        cand = cand[self._controllable[scene][cand]]
        n = len(cand) if want is None else int(counts[scene])
        chosen = np.sort(self._rng.choice(cand, size=n, replace=False))
        return InstanceSpec(scene=scene, start=start, controlled=chosen.astype(np.int64), horizon=h)

    def horizons_for(self, k: int) -> np.ndarray:
        """Episode length of each scene's instances when ``k`` vehicles are asked for (0 where the scene serves none).

        With ``min_horizon`` a scene with fewer than ``k`` serves as many as it has, over their horizon.

        :param k: vehicles per instance
        :return: (num_scenes,) steps
        """
        if self._plain:
            return np.where([int(c.max(initial=0)) >= k for c in self._candidate_counts], self.horizon, 0).astype(np.int64)
        return self._served_by(int(k), self.min_horizon is None)[1].copy()

    def _windows_for(self, need: int) -> tuple[list[np.ndarray], np.ndarray]:
        """Per recording, the start frames whose window has ``need`` vehicles, and the running total of their counts.

        Built once per ``need`` (every re-pack asks the same few) for the candidate counts it was built from.
        """
        cache = self._window_cache
        if cache[0] is not self._candidate_counts:
            cache = self._window_cache = (self._candidate_counts, {})
        hit = cache[1].get(need)
        if hit is None:
            windows = [np.flatnonzero(c >= need) for c in self._candidate_counts]
            hit = cache[1][need] = (windows, np.cumsum([len(w) for w in windows]))
        return hit

    def _pack(self) -> list[InstanceSpec]:
        """Instances filling all slots: each controls ``agents_per_scene`` (or all its candidates), the last fewer."""
        specs: list[InstanceSpec] = []
        remaining = self.num_envs
        while remaining > 0:
            if self.agents_per_scene == "all":
                spec = self._sample_spec(None)
                if len(spec.controlled) > remaining:
                    keep = np.sort(self._rng.choice(spec.controlled, size=remaining, replace=False))
                    spec = spec._replace(controlled=keep)
            else:
                spec = self._sample_spec(min(int(self.agents_per_scene), remaining), exact=False)
            specs.append(spec)
            remaining -= len(spec.controlled)
        return specs

    def _update_slots(self) -> None:
        assert self._state is not None
        self._slot_instance = self._state.inst[self._state.controlled]
        # read-only: the "scene_index" info column is this array, so StepBatch.infos keeps it in the per-slot templates
        # (built once per re-pack) instead of setting it in every dict of every step
        self._slot_instance.flags.writeable = False

    # ------------------------------------------------------------------------------------------------------------------
    # VecEnv API
    def reset(self) -> VecEnvObs:
        """Re-pack all instances from fresh samples and return the first observations, (n_slots, NUM_FEATURES) float32."""
        if self._seed is not None and self._state is None:
            self._rng = np.random.default_rng(self._seed)
        self._state, self._last = self.sim.reset(self._pack())
        self._update_slots()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._last.observation.astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        return self.step_batch().unpack()

    def step_batch(self) -> StepBatch:
        """The step of :meth:`step_wait` with the infos still as columns (what the workers of a sharded env send).

        :return: the step; ``StepBatch.infos()`` gives the list of dicts of :meth:`step_wait`
        """
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = self._actions
        if actions is None or actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {None if actions is None else actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        accel, turn = dynamics.denormalize_action(actions, self.sim.dynamics_config)
        self._state, res = self.sim.step(self._state, accel, turn)
        self._last = res
        obs = res.observation.astype(np.float32)
        wc, wo, wh = self.reward_weights
        rewards = -(wc * res.is_colliding + wo * res.is_offroad + wh * res.hard_brake).astype(np.float32)
        columns = self._info_columns(res)
        num_instances = self._state.num_instances
        truncated = self._state.done
        terminated = np.zeros(num_instances, dtype=bool)
        if self.terminate_on_collision:
            terminated |= np.bincount(self._slot_instance, res.is_colliding, minlength=len(terminated)) > 0
        if self.terminate_on_offroad:
            terminated |= np.bincount(self._slot_instance, res.is_offroad, minlength=len(terminated)) > 0
        ended = truncated | terminated
        dones = ended[self._slot_instance]
        if dones.any():
            done_idx = np.flatnonzero(dones)
            terminal_obs, cut = obs[done_idx], (truncated & ~terminated)[self._slot_instance[done_idx]]
            obs = self._reset_ended(np.flatnonzero(ended))
        else:  # most steps: no slot ended
            terminal_obs, cut = np.empty((0, obs.shape[1]), dtype=np.float32), np.empty(0, dtype=bool)
        return StepBatch(obs, rewards, dones, columns, terminal_obs, cut, num_instances)

    def _reset_ended(self, ended: np.ndarray) -> np.ndarray:
        """Reset ended instances (re-pack all when all ended) and return the observations of every slot."""
        assert self._state is not None
        if len(ended) == self._state.num_instances:
            self._state, self._last = self.sim.reset(self._pack())
        else:
            counts = [len(self._state.specs[k].controlled) for k in ended]
            specs = [self._sample_spec(c) for c in counts]
            self._state = self.sim.reset_instances(self._state, ended.tolist(), specs)
            self._last = self.sim.observe(self._state)
        self._update_slots()
        return self._last.observation.astype(np.float32)

    def _info_columns(self, res: StepResult) -> dict[str, np.ndarray]:
        """Per-slot infos as columns: identity, metrics, and simulated against logged position, lane offset and speed.

        :return: info key -> (n_slots,) array, or (n_slots, 2) for the positions (a tuple per slot)
        """
        st = self._state
        assert st is not None
        c = st.controlled
        logged = self.sim.logged(st)
        inst = self._slot_instance
        identity = self._identity_columns(st)
        return {
            "vehicle_id": identity["vehicle_id"],
            "scene_id": identity["scene_id"],
            "scene_index": inst,
            "n_controlled": identity["n_controlled"],
            "step": st.t[inst],
            "is_colliding": res.is_colliding,
            "is_offroad": res.is_offroad,
            "hard_brake": res.hard_brake,
            "position": _pairs(st.x[c], st.y[c]),
            "logged_position": _pairs(logged["x"], logged["y"]),
            "lane_offset": st.frenet.t[c],
            "logged_lane_offset": logged["lane_offset"],
            "speed": st.speed[c],
            "logged_speed": logged["speed"],
            "accel": res.accel,
        }

    def _identity_columns(self, st: SimState) -> dict[str, np.ndarray]:
        """The info columns that only a re-pack changes: each slot's vehicle id, scene id and instance size.

        Built once per set of instances (kept while ``st.specs`` and the slot map are the same objects: a step keeps
        them, a reset builds new ones) and read-only, since every step's infos share them.
        """
        cached = self._slot_identity
        if cached is not None and cached[0] is st.specs and cached[1] is self._slot_instance:
            return cached[2]
        inst = self._slot_instance
        scene_of = np.array([s.scene for s in st.specs], dtype=np.int64)
        columns = {
            "vehicle_id": self._vehicle_ids[self.sim.scene_offset_vehicles[scene_of[inst]] + st.vid[st.controlled]],
            "scene_id": np.array([self.scenes[k].scene_id for k in scene_of])[inst],
            "n_controlled": np.bincount(inst, minlength=st.num_instances)[inst],
        }
        for column in columns.values():
            column.flags.writeable = False
        self._slot_identity = (st.specs, inst, columns)
        return columns

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render()]

    def render(self, mode: str | None = None, instance: int = 0) -> np.ndarray | None:  # type: ignore[override]
        """Top-down RGB frame of one instance: lanes, logged vehicles grey, controlled blue, colliding red.

        :param mode: only ``"rgb_array"`` is supported
        :param instance: which side-by-side instance to draw
        :return: (H, W, 3) uint8 image
        """
        mode = mode or self.render_mode or "rgb_array"
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r} is not supported; use 'rgb_array'")
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        return render_state(self.sim, self._state, instance)

    # ------------------------------------------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything that decides the env's next steps, for an exact resume of training (a checkpoint).

        The scenes are not included (they come from the recordings again); the rest is plain numpy data.

        :return: a picklable dict for :meth:`set_state`
        """
        return copy.deepcopy(
            {
                "rng": self._rng.bit_generator.state,
                "seed": self._seed,
                "state": self._state,
                "last": self._last,
                "slot_instance": self._slot_instance,
                "agents_per_scene": self.agents_per_scene,
                "reset_infos": self.reset_infos,
                "num_envs": self.num_envs,
                "scene_ids": [s.scene_id for s in self.scenes],
            }
        )

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned (on an env built over the same scenes with the same slots).

        :param state: the dict of :meth:`get_state`
        """
        scene_ids = [s.scene_id for s in self.scenes]
        if state["num_envs"] != self.num_envs or state["scene_ids"] != scene_ids:
            raise ValueError(
                f"env state of {state['num_envs']} slots over {len(state['scene_ids'])} scenes cannot be restored into an "
                f"env of {self.num_envs} slots over {len(scene_ids)} scenes (the recordings or n_slots changed)"
            )
        state = copy.deepcopy(state)
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = state["rng"]
        self._seed = state["seed"]
        self._state = state["state"]
        self._last = state["last"]
        self._slot_instance = state["slot_instance"]
        self.agents_per_scene = self._check_agents(state["agents_per_scene"])
        self.reset_infos = state["reset_infos"]

    def current_state(self) -> SimState:
        """The whole world now (every vehicle of every instance), for rendering and metrics."""
        if self._state is None:
            raise RuntimeError("call reset() before current_state()")
        return self._state

    def controlled_per_instance(self) -> list[int]:
        """How many vehicles each instance controls now."""
        if self._state is None:
            return []
        return [len(s.controlled) for s in self._state.specs]

    @property
    def num_instances(self) -> int:
        return 0 if self._state is None else self._state.num_instances


def _pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.stack([a, b], axis=1)`` of two (n,) float arrays, filled in place (a third of the time at n = 100)."""
    out = np.empty((len(a), 2), dtype=np.result_type(a, b))
    out[:, 0] = a
    out[:, 1] = b
    return out
