"""RayDrivingVecEnv: the slots of a :class:`DrivingVecEnv` simulated by Ray actors, on one machine or a cluster.

It follows :class:`~sb3_psgail.envs.subproc.SubprocDrivingVecEnv`, so the two are interchangeable: the ``n_slots``
slots are split into ``n_workers`` contiguous shares (:func:`~sb3_psgail.envs.subproc.split_slots`), worker 0's
first; worker ``w`` is an actor owning a DrivingVecEnv over its share, seeded with
``derive_worker_seeds(seed, n_workers)[w]`` (children of ``np.random.SeedSequence(seed)``). Under a seed the env
therefore gives the observations, rewards and dones of the in-process DrivingVecEnvs built with those seeds,
concatenated in worker order, and with one worker those of one DrivingVecEnv with the derived seed.
``infos[i]["scene_index"]`` numbers the instances of the whole env, worker 0's first, as in
:meth:`controlled_per_instance`. An instance never spans workers, so it controls at most its worker's slots.

Per step, each actor gets its share of the actions and sends back its observations, rewards and dones as numpy
arrays, with its info dicts: one round trip per actor per step (:meth:`step_async` sends to all actors,
:meth:`step_wait` gathers). The scenes are put in the object store once and every actor reads the same copy.

An actor that dies, or does not answer within ``timeout_s``, is killed and replaced by a new one over the same
scenes, seeded with :func:`restart_seed`; its slots start fresh episodes. The step that finds out returns, for those
slots, ``dones=True``, reward 0, the last observation the env returned for the slot as ``terminal_observation``,
``TimeLimit.truncated=True`` (the episode was cut, not ended, so its value is bootstrapped) and
``actor_restarted=True``, with a warning. What is lost is the current episode of that actor's slots (and the action
of that step); the other actors' slots carry on untouched.

Ray is an optional dependency (the ``ray`` extra): importing this module does not import it, building the env does.
Ray runs its workers at niceness 15 by default; on a machine that others load, start Ray yourself with
``RAY_worker_niceness=0`` in the environment if the actors should compete on equal terms.
"""

from __future__ import annotations

import inspect
import logging
import os
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_psgail.extras import require
from sb3_psgail.envs.subproc import ShardedSlotsMixin, derive_worker_seeds, split_slots
from sb3_psgail.envs.vec_env import AgentsPerScene, DrivingVecEnv

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene
    from sb3_psgail.sim.simulator import SimState

logger = logging.getLogger(__name__)

#: Methods that concern the whole env: :meth:`RayDrivingVecEnv.env_method` runs this class's own version.
_OWN_METHODS = ("set_agents_per_scene", "controlled_per_instance", "seed", "render", "get_images")
#: Attributes answered by the driver, without a round trip (whole-env values, or settings all workers share).
_OWN_ATTRIBUTES = (
    "num_envs",
    "num_instances",
    "slots_per_worker",
    "n_workers",
    "worker_seeds",
    "worker_pids",
    "agents_per_scene",
    "max_agents_per_scene",
    "render_mode",
)
#: Arguments of DrivingVecEnv that the env sets per worker; every other one is passed on unchanged.
_PER_WORKER = ("self", "scenes", "n_slots", "agents_per_scene", "seed", "simulator")


def restart_seed(seed: int | None, n_workers: int, worker: int, n_restarts: int) -> int:
    """Seed of a worker's replacement after its ``n_restarts``-th restart (from 1): a child of the worker's own seed.

    A replacement thus re-samples its scenes from a stream that is reproducible under ``seed`` and differs from the
    one of the actor it replaces (so it does not replay the episodes that were cut).

    :param seed: the env's seed (None: fresh entropy)
    :param n_workers: number of workers
    :param worker: the worker being restarted
    :param n_restarts: restarts of that worker so far, this one included
    """
    if n_restarts < 1:
        raise ValueError(f"n_restarts counts from 1, got {n_restarts}")
    child = np.random.SeedSequence(seed).spawn(n_workers)[worker]
    return int(child.spawn(n_restarts)[n_restarts - 1].generate_state(1, dtype=np.uint32)[0])


def ensure_ray(num_cpus: int | None = None, address: str | None = None) -> bool:
    """Connect to Ray unless this process already is: a local Ray by default, a running cluster with ``address``.

    :param num_cpus: CPUs of a local Ray (None: all of the machine's); ignored for a cluster
    :param address: ``"auto"`` or ``"host:port"`` of a running cluster; None starts a local Ray
    :return: True if this call started (or connected) Ray, so that the caller owns the ``ray.shutdown()``
    """
    require("ray", "running the env in Ray actors")
    import ray

    if ray.is_initialized():
        return False
    # quiet: no dashboard, and only errors from Ray's own loggers in this process
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.ERROR}
    if address is None:
        ray.init(num_cpus=num_cpus, **options)
    else:
        if num_cpus is not None:
            warnings.warn(f"num_cpus={num_cpus} is ignored when joining the Ray cluster at {address!r}", stacklevel=2)
        ray.init(address=address, **options)
    return True


# ----------------------------------------------------------------------------------------------------------------------
class DrivingWorker:
    """The body of each Ray actor: one DrivingVecEnv over a worker's share of the slots (``ray.remote`` is applied at use)."""

    def __init__(self) -> None:
        self.env: DrivingVecEnv | None = None

    def build(
        self,
        scenes: Sequence[Scene],
        n_slots: int,
        agents_per_scene: AgentsPerScene,
        seed: int | None,
        env_kwargs: dict[str, Any],
        overrides: dict[str, Any],
    ) -> dict[str, Any]:
        """Build the env (apart from the constructor, so that a bad argument raises its own error, not a dead actor).

        :param scenes: the recordings (read from the object store, one copy per node)
        :param n_slots: slots of this worker
        :param agents_per_scene: vehicles per instance, or ``"all"``
        :param seed: this worker's seed
        :param env_kwargs: the other DrivingVecEnv arguments
        :param overrides: attributes set with ``set_attr`` since the env was made, set again
        :return: what the driver needs to know of the env
        """
        self.env = DrivingVecEnv(scenes, n_slots, agents_per_scene, seed=seed, **env_kwargs)
        for name, value in overrides.items():
            setattr(self.env, name, value)
        return {
            "observation_space": self.env.observation_space,
            "action_space": self.env.action_space,
            "render_mode": self.env.render_mode,
            "max_agents_per_scene": self.env.max_agents_per_scene,
            "pid": os.getpid(),
        }

    def _env(self) -> DrivingVecEnv:
        if self.env is None:
            raise RuntimeError("DrivingWorker.build() was not called")
        return self.env

    def reset(self) -> tuple[np.ndarray, list[dict[str, Any]], int]:
        """:return: first observations (n_slots, 66), reset infos, number of instances"""
        env = self._env()
        obs = env.reset()
        assert isinstance(obs, np.ndarray)
        return obs, env.reset_infos, env.num_instances

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]], np.ndarray]:
        """One step of this worker's slots.

        :param actions: (n_slots, 2) actions of this worker's slots
        :return: observations (n_slots, 66), rewards (n_slots,), dones (n_slots,), infos without their
            ``terminal_observation``, and the terminal observations of the done slots (n_done, 66), in slot order
        """
        env = self._env()
        env.step_async(actions)
        obs, rewards, dones, infos = env.step_wait()
        assert isinstance(obs, np.ndarray)
        # the terminal observations travel as one array rather than as one small array per info dict
        done_idx = np.flatnonzero(dones)
        term = np.stack([infos[i].pop("terminal_observation") for i in done_idx]) if len(done_idx) else obs[:0]
        return obs, rewards, dones, infos, term

    def seed(self, seed: int | None) -> list[int | None]:
        return list(self._env().seed(seed))

    def get_attr(self, name: str) -> Any:
        return getattr(self._env(), name)

    def set_attr(self, name: str, value: Any) -> None:
        setattr(self._env(), name, value)

    def call(self, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        return getattr(self._env(), name)(*args, **kwargs)

    def render(self, mode: str | None, instance: int) -> np.ndarray | None:
        return self._env().render(mode, instance=instance)


class _Lost:
    """Stands for the answer of an actor that died or did not answer in time."""

    __slots__ = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason


class _ActorGone(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _get_ready(ref: Any) -> Any:
    """``ray.get`` of a ready reference: an error raised in the actor is re-raised as itself, a dead actor as _ActorGone."""
    import ray
    from ray.exceptions import ObjectLostError, OwnerDiedError, RayActorError, RayTaskError, WorkerCrashedError

    try:
        return ray.get(ref, timeout=0)
    except RayTaskError as exc:
        if isinstance(exc.cause, Exception):
            raise exc.cause from exc  # the actor's own error (a ValueError stays a ValueError), its traceback chained
        raise
    except (RayActorError, WorkerCrashedError, ObjectLostError, OwnerDiedError) as exc:
        raise _ActorGone(type(exc).__name__) from exc


# ----------------------------------------------------------------------------------------------------------------------
class RayDrivingVecEnv(ShardedSlotsMixin, VecEnv):
    """A :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` whose slots are simulated by Ray actors (see the module docstring).

    How the VecEnv methods reach the actors is as in :class:`~sb3_psgail.envs.subproc.SubprocDrivingVecEnv`:
    :meth:`get_attr` answers whole-env attributes itself and otherwise, for each requested slot, with the attribute of
    the worker holding it; :meth:`set_attr` and :meth:`env_method` reach every worker whatever ``indices`` says (the
    settings of a DrivingVecEnv are shared by all its slots, and the workers must agree), and :meth:`env_method`
    returns, per requested slot, the result of its worker. Whole-env methods (``set_agents_per_scene``,
    ``controlled_per_instance``, ``seed``, ``render``) run this class's own version. Attributes set with
    :meth:`set_attr`, and ``agents_per_scene``, are set again in a restarted actor; the effects of other
    :meth:`env_method` calls are not.

    :param scenes: the recordings to sample from
    :param n_slots: number of env slots in total, fixed for the life of the env
    :param agents_per_scene: vehicles controlled per instance, or ``"all"``
    :param n_workers: number of Ray actors (at most ``n_slots``)
    :param seed: seed from which the workers' seeds are derived
    :param address: a running Ray cluster (``"auto"`` or ``"host:port"``); None starts a local Ray when this process
        is not connected to one. A Ray the env started (or joined) is shut down by :meth:`close`.
    :param num_cpus: CPUs of a local Ray started by the env (None: all)
    :param num_cpus_per_worker: CPUs Ray reserves for each actor; all the actors of an env must fit at once
    :param timeout_s: how long to wait for an actor's answer to a step or a call before it is deemed hung, killed and
        replaced. Units: s
    :param start_timeout_s: how long to wait for an actor to start and build its env. Units: s
    :param max_restarts: restarts allowed per worker over the env's life; one more raises a RuntimeError
    :param env_kwargs: every other :class:`DrivingVecEnv` argument (horizon, prime_steps, terminate_on_collision, ...);
        not ``simulator``, which each actor builds for itself
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        n_slots: int = 100,
        agents_per_scene: AgentsPerScene = 1,
        *,
        n_workers: int = 2,
        seed: int | None = None,
        address: str | None = None,
        num_cpus: int | None = None,
        num_cpus_per_worker: float = 1.0,
        timeout_s: float = 120.0,
        start_timeout_s: float = 300.0,
        max_restarts: int = 10,
        **env_kwargs: Any,
    ) -> None:
        if not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
            raise ValueError(f"n_slots must be an integer >= 1, got {n_slots!r}")
        if not isinstance(n_workers, (int, np.integer)) or not 1 <= n_workers <= n_slots:
            raise ValueError(f"n_workers must be an integer in 1..n_slots={n_slots}, got {n_workers!r}")
        if "simulator" in env_kwargs:
            raise ValueError("RayDrivingVecEnv builds a simulator in each actor; a simulator object cannot be passed")
        accepted = [p for p in inspect.signature(DrivingVecEnv).parameters if p not in _PER_WORKER]
        unknown = sorted(set(env_kwargs) - set(accepted))
        if unknown:
            raise TypeError(
                f"unknown DrivingVecEnv option(s) {', '.join(map(repr, unknown))}; accepted: {', '.join(accepted)}"
            )
        if len(scenes) == 0:
            raise ValueError("RayDrivingVecEnv needs at least one scene")
        if timeout_s <= 0 or start_timeout_s <= 0:
            raise ValueError(f"timeout_s ({timeout_s}) and start_timeout_s ({start_timeout_s}) must be > 0")
        if max_restarts < 0:
            raise ValueError(f"max_restarts must be >= 0, got {max_restarts}")
        self.scenes = tuple(scenes)
        self.n_workers = int(n_workers)
        self.slots_per_worker = tuple(split_slots(int(n_slots), self.n_workers))
        self._slot_start = np.concatenate([[0], np.cumsum(self.slots_per_worker)]).astype(np.int64)
        self._slot_worker = np.repeat(np.arange(self.n_workers), self.slots_per_worker)
        self._seed = seed
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        self.num_cpus_per_worker = float(num_cpus_per_worker)
        self.timeout_s = float(timeout_s)
        self.start_timeout_s = float(start_timeout_s)
        self.max_restarts = int(max_restarts)
        self._env_kwargs = dict(env_kwargs)
        self._agents_per_scene: AgentsPerScene = agents_per_scene
        self._overrides: dict[str, Any] = {}
        self._n_restarts = [0] * self.n_workers
        self._pending: list[Any] = []
        #: worker -> (first observations, number of instances) of a replacement whose slots no step has reported yet
        self._restarted: dict[int, tuple[np.ndarray, int]] = {}
        self._last_obs: np.ndarray | None = None
        self._actors: list[Any] = []
        self._closed = False
        self._owns_ray = False
        self._owns_ray = ensure_ray(num_cpus, address)
        import ray

        try:
            self._actor_class: Any = ray.remote(num_cpus=self.num_cpus_per_worker, max_restarts=0)(DrivingWorker)
            self._scenes_ref = ray.put(self.scenes)  # one copy in the object store, read by every actor
            self._actors = [self._actor_class.remote() for _ in range(self.n_workers)]
            refs = [self._build(w, self.worker_seeds[w]) for w in range(self.n_workers)]
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=self.start_timeout_s)
            if len(ready) < len(refs):
                raise RuntimeError(self._no_start_message(len(refs) - len(ready)))
            built = [_get_ready(ref) for ref in refs]
        except BaseException:
            self.close()
            raise
        self._pids = [int(b["pid"]) for b in built]
        self._max_agents_per_scene = int(built[0]["max_agents_per_scene"])
        self.render_mode = built[0]["render_mode"]
        super().__init__(int(n_slots), built[0]["observation_space"], built[0]["action_space"])
        self._warn_capped(agents_per_scene)

    # ------------------------------------------------------------------------------------------------------------------
    # the actors
    def _build(self, w: int, seed: int | None) -> Any:
        return self._actors[w].build.remote(
            self._scenes_ref, self.slots_per_worker[w], self._agents_per_scene, seed, self._env_kwargs, self._overrides
        )

    def _no_start_message(self, missing: int) -> str:
        import ray

        return (
            f"{missing} of {self.n_workers} Ray actors did not start within {self.start_timeout_s:.0f} s; each asks for "
            f"{self.num_cpus_per_worker} CPU and the cluster has {ray.available_resources().get('CPU', 0.0)} of "
            f"{ray.cluster_resources().get('CPU', 0.0)} CPUs free (close other envs, lower n_workers or "
            "num_cpus_per_worker, or raise start_timeout_s)"
        )

    def _wait_one(self, ref: Any, timeout: float, what: str) -> Any:
        import ray

        ready, _ = ray.wait([ref], timeout=timeout)
        if not ready:
            raise RuntimeError(f"a restarted Ray actor did not {what} within {timeout:.0f} s")
        return _get_ready(ref)

    def _restart(self, w: int, reason: str) -> None:
        """Replace worker ``w`` by a fresh, reset actor over the same scenes; its slots are reported done next step."""
        import ray

        self._n_restarts[w] += 1
        k = self._n_restarts[w]
        first, stop = int(self._slot_start[w]), int(self._slot_start[w + 1])
        if k > self.max_restarts:
            raise RuntimeError(
                f"Ray actor of worker {w} (slots {first}-{stop - 1}) {reason}, and it was already restarted "
                f"{self.max_restarts} times (max_restarts): giving up"
            )
        message = (
            f"Ray actor of worker {w} (slots {first}-{stop - 1}) {reason}; restarting it (restart {k} of at most "
            f"{self.max_restarts}) with freshly sampled scenes: its slots end their episode (dones=True, "
            "info 'actor_restarted')"
        )
        warnings.warn(message, RuntimeWarning, stacklevel=3)
        logger.warning(message)
        try:
            ray.kill(self._actors[w])
        except Exception:  # already gone
            pass
        self._actors[w] = self._actor_class.remote()
        built = self._wait_one(self._build(w, restart_seed(self._seed, self.n_workers, w, k)), self.start_timeout_s, "start")
        self._pids[w] = int(built["pid"])
        obs, _, n_instances = self._wait_one(self._actors[w].reset.remote(), self.timeout_s, "reset")
        self._restarted[w] = (np.array(obs, dtype=np.float32), int(n_instances))

    def _gather(self, refs: dict[int, Any], what: str) -> dict[int, Any]:
        """The answers of the workers in ``refs``; a worker that died or timed out maps to a :class:`_Lost`."""
        import ray

        if not refs:
            return {}
        ready, _ = ray.wait(list(refs.values()), num_returns=len(refs), timeout=self.timeout_s)
        done = set(ready)
        out: dict[int, Any] = {}
        for w, ref in refs.items():
            if ref not in done:
                out[w] = _Lost(f"did not answer {what} within {self.timeout_s:.0f} s (timeout_s)")
                continue
            try:
                out[w] = _get_ready(ref)
            except _ActorGone as exc:
                out[w] = _Lost(f"died during {what} ({exc.reason})")
        return out

    def _call(self, method: str, *args: Any, workers: Sequence[int] | range | None = None) -> dict[int, Any]:
        """Call an actor method on some workers (default all); one that died is replaced and asked again."""
        if self._closed:
            raise RuntimeError("the env is closed")
        workers = range(self.n_workers) if workers is None else workers
        answers = self._gather({w: getattr(self._actors[w], method).remote(*args) for w in workers}, method)
        for w, ans in list(answers.items()):
            if isinstance(ans, _Lost):
                self._restart(w, ans.reason)
                again = self._gather({w: getattr(self._actors[w], method).remote(*args)}, method)[w]
                if isinstance(again, _Lost):
                    raise RuntimeError(f"the restarted Ray actor of worker {w} {again.reason} as well")
                answers[w] = again
        return answers

    def _workers_of(self, indices: VecEnvIndices) -> list[int]:
        """Workers holding at least one of the requested slots, in order (the indices are validated)."""
        idx = np.fromiter(self._get_indices(indices), dtype=np.int64)
        if ((idx < 0) | (idx >= self.num_envs)).any():
            raise IndexError(f"slot indices must be in 0..{self.num_envs - 1}, got {idx.tolist()}")
        return np.unique(self._slot_worker[idx]).tolist()

    def _per_slot(self, indices: VecEnvIndices, per_worker: dict[int, Any]) -> list[Any]:
        return [per_worker[self._slot_worker[i]] for i in self._get_indices(indices)]

    # ------------------------------------------------------------------------------------------------------------------
    # VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every worker; return the first observations of all slots, (n_slots, 66) float32."""
        if self._pending:
            raise RuntimeError("a step is in flight: call step_wait() first")
        answers = self._call("reset")
        self._restarted.clear()  # the replacements were reset again with the others
        self.reset_infos = [info for w in range(self.n_workers) for info in answers[w][1]]
        obs = np.concatenate([answers[w][0] for w in range(self.n_workers)]).astype(np.float32, copy=False)
        self._last_obs = obs.copy()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._closed:
            raise RuntimeError("the env is closed")
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        if self._pending:
            raise RuntimeError("a step is in flight: call step_wait() first")
        # checked here, before any actor steps, so that a bad batch leaves every worker unstepped
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        # a replacement made outside a step has nothing to step: its slots are reported done by step_wait
        self._pending = [
            None
            if w in self._restarted
            else self._actors[w].step.remote(actions[self._slot_start[w] : self._slot_start[w + 1]])
            for w in range(self.n_workers)
        ]

    def step_wait(self) -> VecEnvStepReturn:
        if not self._pending:
            raise RuntimeError("call step_async() before step_wait()")
        assert self._last_obs is not None
        refs = {w: ref for w, ref in enumerate(self._pending) if ref is not None}
        self._pending = []
        answers = self._gather(refs, "step")
        for w, ans in answers.items():
            if isinstance(ans, _Lost):
                self._restart(w, ans.reason)
        obs_parts: list[np.ndarray] = []
        rew_parts: list[np.ndarray] = []
        done_parts: list[np.ndarray] = []
        term_parts: list[np.ndarray] = []
        infos: list[dict[str, Any]] = []
        offset = 0  # instances of the workers before this one: infos number the instances of the whole env
        for w in range(self.n_workers):
            first, stop = int(self._slot_start[w]), int(self._slot_start[w + 1])
            if w in self._restarted:
                fresh, n_instances = self._restarted.pop(w)
                obs_parts.append(fresh)
                rew_parts.append(np.zeros(stop - first, dtype=np.float32))
                done_parts.append(np.ones(stop - first, dtype=bool))
                term_parts.append(self._last_obs[first:stop])
                # cut from outside: a truncation, whose value is bootstrapped from the last observation
                infos += [{"actor_restarted": True, "TimeLimit.truncated": True} for _ in range(stop - first)]
                offset += n_instances
                continue
            obs, rewards, dones, worker_infos, term = answers[w]
            if offset:
                for info in worker_infos:
                    info["scene_index"] += offset
            # instances take contiguous runs of slots in order, so the last slot's instance is the worker's last
            offset = worker_infos[-1]["scene_index"] + 1
            obs_parts.append(obs)
            rew_parts.append(rewards)
            done_parts.append(dones)
            term_parts.append(term)
            infos += worker_infos
        # concatenating copies: the arrays handed on are writable even where Ray returned read-only views
        obs_all = np.concatenate(obs_parts).astype(np.float32, copy=False)
        rewards_all = np.concatenate(rew_parts).astype(np.float32, copy=False)
        dones_all = np.concatenate(done_parts).astype(bool, copy=False)
        if dones_all.any():
            terminal = np.concatenate(term_parts).astype(np.float32, copy=False)
            for row, i in enumerate(np.flatnonzero(dones_all).tolist()):
                infos[i]["terminal_observation"] = terminal[row]
        self._last_obs = obs_all.copy()
        return obs_all, rewards_all, dones_all, infos

    def close(self) -> None:
        """Kill the actors and, if this env started (or joined) Ray, shut it down; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._pending = []
        if not (self._actors or self._owns_ray):
            return
        import ray

        for handle in self._actors:
            try:
                ray.kill(handle)
            except Exception:  # already dead, or Ray already shut down
                pass
        self._actors = []
        if self._owns_ray and ray.is_initialized():
            ray.shutdown()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the worker env holding each requested slot (whole-env values are answered here)."""
        if attr_name in _OWN_ATTRIBUTES:
            value = getattr(self, attr_name)
            return [value for _ in self._get_indices(indices)]
        workers = self._workers_of(indices)
        return self._per_slot(indices, self._call("get_attr", attr_name, workers=workers))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of every worker env (the settings are shared by all slots; ``indices`` is only validated)."""
        self._workers_of(indices)
        self._call("set_attr", attr_name, value)
        if attr_name == "agents_per_scene":
            self._agents_per_scene = value
        else:
            self._overrides[attr_name] = value  # so that a restarted actor gets it too
        if attr_name == "render_mode":
            self.render_mode = value

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method on every worker env and return, per requested slot, the result of the worker holding it.

        Whole-env methods (``set_agents_per_scene``, ``controlled_per_instance``, ``seed``, ``render``) run this env's
        own version once instead, and its result is returned for each requested slot.
        """
        self._workers_of(indices)
        if method_name in _OWN_METHODS:
            result = getattr(self, method_name)(*method_args, **method_kwargs)
            return [result for _ in self._get_indices(indices)]
        return self._per_slot(indices, self._call("call", method_name, method_args, method_kwargs))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed every worker from ``seed``; the next :meth:`reset` starts the same sequence as a fresh env with it.

        :return: the seed of the worker of each slot
        """
        if self._pending:
            raise RuntimeError("a step is in flight: call step_wait() first")
        self._seed = seed
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        answers = self._gather({w: self._actors[w].seed.remote(s) for w, s in enumerate(self.worker_seeds)}, "seed")
        for w, ans in answers.items():
            if isinstance(ans, _Lost):
                # a replacement seeded from the new seed stands in for the reseeded worker (restart seeds aside)
                self._restart(w, ans.reason)
        self._restarted.clear()
        self._last_obs = None  # like DrivingVecEnv.seed: the next call must be reset()
        return [self.worker_seeds[w] for w in self._slot_worker]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render()]

    def render(self, mode: str | None = None, instance: int = 0, worker: int = 0) -> np.ndarray | None:  # type: ignore[override]
        """Top-down RGB frame of one instance of one worker (see :meth:`DrivingVecEnv.render`).

        :param mode: only ``"rgb_array"`` is supported
        :param instance: the instance, numbered within the worker
        :param worker: the worker (default 0)
        :return: (H, W, 3) uint8 image
        """
        w = self._check_worker(worker)
        return self._call("render", mode, instance, workers=[w])[w]

    # ------------------------------------------------------------------------------------------------------------------
    # DrivingVecEnv API

    @property
    def agents_per_scene(self) -> AgentsPerScene:
        """Vehicles each instance controls (the setting every worker holds)."""
        return self._agents_per_scene

    @property
    def max_agents_per_scene(self) -> int:
        """Most vehicles any recording has present over a whole window (before the cap at the workers' slots)."""
        return self._max_agents_per_scene

    def set_agents_per_scene(self, k: AgentsPerScene) -> None:
        """Change how many vehicles each instance controls, in every worker; takes effect at each one's next re-pack.

        :param k: vehicles per instance, or ``"all"``; more than a worker's slots is cut down to them (with a warning)
        """
        self._call("call", "set_agents_per_scene", (k,), {})
        self._agents_per_scene = k if k == "all" else int(k)
        self._warn_capped(k)

    def controlled_per_instance(self) -> list[int]:
        """How many vehicles each instance controls now, worker 0's instances first."""
        counts = self._call("call", "controlled_per_instance", (), {})
        return [n for w in range(self.n_workers) for n in counts[w]]

    @property
    def num_instances(self) -> int:
        return int(sum(self._call("get_attr", "num_instances").values()))

    def current_state(self, worker: int = 0) -> SimState:
        """The whole world of one worker now (a copy; its instances and slots are numbered within the worker).

        :param worker: the worker
        """
        w = self._check_worker(worker)
        return self._call("call", "current_state", (), {}, workers=[w])[w]

    # ------------------------------------------------------------------------------------------------------------------
    @property
    def actors(self) -> list[Any]:
        """The Ray actor handles, one per worker (e.g. to ``ray.kill`` one in a test)."""
        return list(self._actors)

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the workers' actors."""
        return list(self._pids)

    @property
    def n_restarts(self) -> list[int]:
        """How many times each worker has been restarted."""
        return list(self._n_restarts)

    @property
    def owns_ray(self) -> bool:
        """Whether this env started (or joined) Ray, and so shuts it down in :meth:`close`."""
        return self._owns_ray


def make_ray_vec_env(
    scenes: Sequence[Scene],
    n_slots: int = 100,
    n_workers: int = 2,
    address: str | None = None,
    **env_kwargs: Any,
) -> RayDrivingVecEnv:
    """The env of ``sb3-psgail train --ray [--ray-address ADDR] --num-workers N``.

    :param scenes: the recordings
    :param n_slots: env slots in total
    :param n_workers: Ray actors
    :param address: a running cluster, or None for a local Ray
    :param env_kwargs: the other :class:`RayDrivingVecEnv` arguments (``agents_per_scene``, ``seed``, ``num_cpus``,
        ``horizon``, ...)
    :return: the env; ``close()`` it when done
    """
    return RayDrivingVecEnv(scenes, n_slots, n_workers=n_workers, address=address, **env_kwargs)


__all__ = ["DrivingWorker", "RayDrivingVecEnv", "ensure_ray", "make_ray_vec_env", "restart_seed"]
