"""RayDrivingVecEnv: the slots of a :class:`DrivingVecEnv` simulated by Ray actors, on one machine or a cluster.

It shares the VecEnv API, the slot conventions and the worker commands of
:class:`~sb3_psgail.envs.subproc.SubprocDrivingVecEnv` (both are :class:`~sb3_psgail.envs.sharded.ShardedDrivingVecEnv`),
so the two are interchangeable: worker ``w`` is an actor owning a DrivingVecEnv over its share of the slots, seeded with
``derive_worker_seeds(seed, n_workers)[w]``, and under a seed the env gives what the in-process DrivingVecEnvs built
with those seeds give, concatenated in worker order (with one worker: one DrivingVecEnv with the derived seed).

Per step, each actor gets its share of the actions and sends back a :class:`~sb3_psgail.envs.infos.StepBatch`
(observations, rewards, dones, the info columns and the terminal observations, all numpy arrays): one round trip per
actor per step (:meth:`step_async` sends to all actors, :meth:`step_wait` gathers and builds the info dicts). The scenes
are put in the object store once and every actor reads the same copy.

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

import logging
import socket
import time
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_psgail.extras import require
from sb3_psgail.envs.infos import StepBatch
from sb3_psgail.envs.sharded import ShardedDrivingVecEnv, ShardWorker
from sb3_psgail.envs.vec_env import AgentsPerScene

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene

logger = logging.getLogger(__name__)

#: The body of each Ray actor (``ray.remote`` is applied at use): the worker side shared with the subprocess env.
DrivingWorker = ShardWorker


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


#: How long :func:`check_ray_address` tries to reach a cluster's address before giving up. Units: s
RAY_CONNECT_TIMEOUT_S = 10.0


class RayConnectionError(ConnectionError):
    """The Ray cluster at the address given cannot be reached."""


def check_ray_address(address: str, timeout_s: float | None = None) -> None:
    """Check that a ``host:port`` (or ``ray://host:port``) Ray address accepts TCP connections, retrying for
    ``timeout_s``: ``ray.init`` itself retries an unreachable address for minutes.

    ``"auto"`` and ``"local"`` are left to ``ray.init``, which fails at once when no cluster runs.

    :param address: the address given to ``ray.init``
    :param timeout_s: how long to keep trying (None: :data:`RAY_CONNECT_TIMEOUT_S`). Units: s
    :raises RayConnectionError: naming the address, when nothing answers there within ``timeout_s``
    :raises ValueError: for an address that is not ``host:port``
    """
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = hostport.rpartition(":")
    host = host.strip("[]")  # an IPv6 literal in brackets
    if not (sep and host and port_text.isdigit() and 0 < int(port_text) < 65536):
        raise ValueError(f"Ray address {address!r}: expected 'auto' or host:port (e.g. 10.0.0.5:6379)")
    timeout_s = RAY_CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host, int(port_text)), timeout=max(0.1, min(left, 2.0))):
                return
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
        if time.monotonic() >= deadline:
            raise RayConnectionError(
                f"cannot reach the Ray cluster at {address} ({reason}, tried for {timeout_s:g} s): is a Ray head "
                "running there ('ray start --head')?"
            )
        time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))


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
    if address is not None:
        check_ray_address(address)
    # quiet: no dashboard, and only errors from Ray's own loggers in this process
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.ERROR}
    if address is None:
        ray.init(num_cpus=num_cpus, **options)
    else:
        if num_cpus is not None:
            warnings.warn(f"num_cpus={num_cpus} is ignored when joining the Ray cluster at {address!r}", stacklevel=2)
        ray.init(address=address, **options)
    return True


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
class RayDrivingVecEnv(ShardedDrivingVecEnv):
    """A :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` whose slots are simulated by Ray actors (see the module docstring).

    The VecEnv methods behave as described in :mod:`sb3_psgail.envs.sharded` (the same as the subprocess env).
    Attributes set with :meth:`set_attr`, and ``agents_per_scene``, are set again in a restarted actor; the effects of
    other :meth:`env_method` calls are not.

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
        if "simulator" in env_kwargs:
            raise ValueError("RayDrivingVecEnv builds a simulator in each actor; a simulator object cannot be passed")
        if timeout_s <= 0 or start_timeout_s <= 0:
            raise ValueError(f"timeout_s ({timeout_s}) and start_timeout_s ({start_timeout_s}) must be > 0")
        if max_restarts < 0:
            raise ValueError(f"max_restarts must be >= 0, got {max_restarts}")
        self.num_cpus_per_worker = float(num_cpus_per_worker)
        self.timeout_s = float(timeout_s)
        self.start_timeout_s = float(start_timeout_s)
        self.max_restarts = int(max_restarts)
        self._address, self._num_cpus = address, num_cpus
        self._n_restarts = [0] * int(n_workers) if isinstance(n_workers, (int, np.integer)) else []
        self._pending: dict[int, Any] = {}
        self._pending_cmd: tuple[str, dict[int, tuple[Any, ...]]] = ("", {})
        #: worker -> (first observations, number of instances) of a replacement whose slots no step has reported yet
        self._restarted: dict[int, tuple[np.ndarray, int]] = {}
        self._last_obs: np.ndarray | None = None
        self._actors: list[Any] = []
        self._pids: list[int] = []
        self._owns_ray = False
        super().__init__(scenes, n_slots, agents_per_scene, n_workers=n_workers, seed=seed, env_kwargs=env_kwargs)

    # ------------------------------------------------------------------------------------------------------------------
    # the transport: one Ray actor per worker, replaced when it dies or hangs
    def _start(self) -> list[dict[str, Any]]:
        self._owns_ray = ensure_ray(self._num_cpus, self._address)
        import ray

        self._actor_class: Any = ray.remote(num_cpus=self.num_cpus_per_worker, max_restarts=0)(ShardWorker)
        self._scenes_ref = ray.put(self.scenes)  # one copy in the object store, read by every actor
        self._actors = [self._actor_class.remote() for _ in range(self.n_workers)]
        refs = [self._build(w, self.worker_seeds[w]) for w in range(self.n_workers)]
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=self.start_timeout_s)
        if len(ready) < len(refs):
            raise RuntimeError(self._no_start_message(len(refs) - len(ready)))
        built = [_get_ready(ref) for ref in refs]
        self._pids = [int(b["pid"]) for b in built]
        return built

    def _build(self, w: int, seed: int | None) -> Any:
        return self._actors[w].build.remote(self._scenes_ref, *self._build_args(w, seed))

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
        warnings.warn(message, RuntimeWarning, stacklevel=4)
        logger.warning(message)
        try:
            ray.kill(self._actors[w])
        except Exception:  # already gone
            pass
        self._actors[w] = self._actor_class.remote()
        built = self._wait_one(self._build(w, restart_seed(self._seed, self.n_workers, w, k)), self.start_timeout_s, "start")
        self._pids[w] = int(built["pid"])
        obs, n_instances = self._wait_one(self._actors[w].reset.remote(), self.timeout_s, "reset")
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

    def _submit(self, cmd: str, args: dict[int, tuple[Any, ...]]) -> None:
        # a replacement made outside a step has nothing to step: its slots are reported done by the step's answers
        skip = self._restarted if cmd == "step" else {}
        self._pending = {w: getattr(self._actors[w], cmd).remote(*a) for w, a in args.items() if w not in skip}
        self._pending_cmd = (cmd, args)

    def _collect(self) -> dict[int, Any]:
        """Answers by worker: a worker lost during a step is replaced and its slots reported done (a
        :meth:`_restarted_batch`); lost during another command, it is replaced and asked again."""
        (cmd, args), refs = self._pending_cmd, self._pending
        self._pending, self._pending_cmd = {}, ("", {})
        answers = self._gather(refs, cmd)
        for w, ans in list(answers.items()):
            if not isinstance(ans, _Lost):
                continue
            self._restart(w, ans.reason)
            if cmd != "step":
                again = self._gather({w: getattr(self._actors[w], cmd).remote(*args[w])}, cmd)[w]
                if isinstance(again, _Lost):
                    raise RuntimeError(f"the restarted Ray actor of worker {w} {again.reason} as well")
                answers[w] = again
        if cmd == "step":
            for w in list(self._restarted):
                answers[w] = self._restarted_batch(w)
        return answers

    def _restarted_batch(self, w: int) -> StepBatch:
        """The step of a replaced worker: its slots cut (a truncation: the value is bootstrapped) at the last obs."""
        assert self._last_obs is not None
        fresh, n_instances = self._restarted.pop(w)
        n = self.slots_per_worker[w]
        ones = np.ones(n, dtype=bool)
        last = self._last_obs[self._slot_start[w] : self._slot_start[w + 1]]
        return StepBatch(fresh, np.zeros(n, np.float32), ones, {"actor_restarted": ones}, last, ones, n_instances)

    def _shutdown(self) -> None:
        """Kill the actors and, if this env started (or joined) Ray, shut it down."""
        self._pending = {}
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

    # ------------------------------------------------------------------------------------------------------------------
    # the last observations, for the terminal observation of the slots of an actor that is replaced
    def reset(self) -> VecEnvObs:
        obs = super().reset()
        self._restarted.clear()  # the replacements were reset again with the others
        assert isinstance(obs, np.ndarray)
        self._last_obs = obs.copy()
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = super().step_wait()
        assert isinstance(obs, np.ndarray)
        self._last_obs = obs.copy()
        return obs, rewards, dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        out = super().seed(seed)
        self._restarted.clear()  # a replacement made here was seeded again: nothing to report before the reset
        return out

    # ------------------------------------------------------------------------------------------------------------------
    @property
    def actors(self) -> list[Any]:
        """The Ray actor handles, one per worker (e.g. to ``ray.kill`` one in a test)."""
        return list(self._actors)

    @property
    def worker_pids(self) -> list[int | None]:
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


__all__ = [
    "RAY_CONNECT_TIMEOUT_S",
    "DrivingWorker",
    "RayConnectionError",
    "RayDrivingVecEnv",
    "check_ray_address",
    "ensure_ray",
    "make_ray_vec_env",
    "restart_seed",
]
