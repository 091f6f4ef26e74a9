"""SubprocDrivingVecEnv: the slots of a :class:`DrivingVecEnv` spread over several worker processes.

Each worker runs its own :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` over a contiguous share of the slots, and the
parent presents them as one VecEnv with the same interface. Worker 0's slots come first, then worker 1's, and so on.
The recordings are pickled once and sent to every worker at start; after that only numpy batches of actions and
observations (plus the per-slot info dicts) travel, one round trip per worker per step, with all workers stepping in
parallel.

An instance never spans workers: its vehicles must share one simulator state to see each other. So the number of
vehicles an instance controls is capped at the slots of the worker it runs in (the smallest share sets the cap), and
the warning of :meth:`SubprocDrivingVecEnv.set_agents_per_scene` says when a request is cut down. With the same
``seed`` the env is reproducible, but it does not reproduce an in-process env of the same width: each worker samples
its own instances from its own seed (:func:`derive_worker_seeds`), so it equals the concatenation of in-process envs
built with those seeds.
"""

from __future__ import annotations

import inspect
import multiprocessing as mp
import pickle
import signal
import traceback
import warnings
import weakref
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.vec_env import AgentsPerScene, DrivingVecEnv
from sb3_psgail.sim.simulator import Simulator, SimState

#: Seconds :meth:`SubprocDrivingVecEnv.close` waits for a worker to exit before terminating it.
JOIN_TIMEOUT = 10.0

#: Methods that concern the whole env: :meth:`SubprocDrivingVecEnv.env_method` runs the parent's own version (which
#: reaches every worker consistently) instead of calling each worker's.
_OWN_METHODS = ("set_agents_per_scene", "controlled_per_instance", "seed", "render", "get_images")
#: Attributes whose per-worker value would mislead (a worker's count, not the env's): get_attr answers them itself.
_OWN_ATTRIBUTES = ("num_envs", "num_instances", "slots_per_worker", "n_workers")
#: Arguments of DrivingVecEnv that the parent sets per worker; every other one is passed on unchanged.
_PER_WORKER = ("self", "scenes", "n_slots", "agents_per_scene", "seed", "simulator")


class WorkerError(RuntimeError):
    """The traceback of an exception raised inside a worker (attached as the cause of the re-raised exception)."""


def derive_worker_seeds(seed: int | None, n_workers: int) -> list[int]:
    """Independent sampling seeds for the workers, derived from one seed with :class:`numpy.random.SeedSequence`.

    :param seed: the env's seed; None draws fresh entropy (the derived seeds are then random but still distinct)
    :param n_workers: number of workers
    :return: (n_workers,) seeds, worker 0's first
    """
    children = np.random.SeedSequence(seed).spawn(n_workers)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def split_slots(n_slots: int, n_workers: int) -> list[int]:
    """Slots of each worker: as even as possible, the first ``n_slots % n_workers`` workers one more.

    :return: (n_workers,) slot counts summing to ``n_slots``
    """
    base, extra = divmod(n_slots, n_workers)
    return [base + (1 if w < extra else 0) for w in range(n_workers)]


def _portable(exc: BaseException) -> tuple[BaseException, str]:
    """The exception and its traceback text, replaced by a RuntimeError if it cannot cross the pipe."""
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    try:
        pickle.loads(pickle.dumps(exc))  # custom exceptions may pickle but not unpickle
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}"), text
    return exc, text


def _worker(remote: Connection, parent_remote: Connection) -> None:
    """Body of a worker process: build the env from the start message, then serve commands until ``close``."""
    # Ctrl-C reaches the whole process group: the parent decides (it saves a checkpoint, then closes the workers)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent_remote.close()
    try:
        scenes, simulator = pickle.loads(remote.recv_bytes())
        n_slots, agents_per_scene, seed, kwargs = remote.recv()
        env = DrivingVecEnv(scenes, n_slots, agents_per_scene, seed=seed, simulator=simulator, **kwargs)
        remote.send(("ok", (env.observation_space, env.action_space, env.render_mode)))
    except Exception as exc:
        remote.send(("error", _portable(exc)))
        remote.close()
        return
    except KeyboardInterrupt:
        return
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):  # the parent is gone or interrupted: nothing left to serve
            break
        try:
            if cmd == "step":
                out: Any = env.step(data)
            elif cmd == "reset":
                out = (env.reset(), env.reset_infos)
            elif cmd == "seed":
                out = env.seed(data)
            elif cmd == "get_attr":
                out = getattr(env, data)
            elif cmd == "set_attr":
                out = setattr(env, data[0], data[1])  # type: ignore[func-returns-value]
            elif cmd == "env_method":
                out = getattr(env, data[0])(*data[1], **data[2])
            elif cmd == "render":
                out = env.render(*data)
            elif cmd == "current_state":
                out = env.current_state()
            elif cmd == "close":
                env.close()
                remote.send(("ok", None))
                break
            else:
                raise NotImplementedError(f"unknown worker command {cmd!r}")
            remote.send(("ok", out))
        except KeyboardInterrupt:
            break
        except Exception as exc:
            remote.send(("error", _portable(exc)))
    remote.close()


def _shutdown(remotes: Sequence[Connection], processes: Sequence[Any], timeout: float) -> None:
    """Ask every worker to exit, wait for it (terminating stragglers), and close the pipes; safe to call twice."""
    for remote in remotes:
        try:
            remote.send(("close", None))
        except (OSError, ValueError):  # already closed, or the worker is gone
            pass
    for process in processes:
        process.join(timeout)
        if process.is_alive():
            process.terminate()
            process.join(timeout)
    for remote in remotes:
        remote.close()


class ShardedSlotsMixin:
    """What the multi-worker envs share: every worker owns a contiguous share of the slots and its own instances."""

    n_workers: int
    slots_per_worker: Sequence[int]

    @property
    def max_agents_per_scene(self) -> int:
        raise NotImplementedError

    def _check_worker(self, worker: int) -> int:
        if not isinstance(worker, (int, np.integer)) or not 0 <= worker < self.n_workers:
            raise ValueError(f"worker must be in 0..{self.n_workers - 1}, got {worker!r}")
        return int(worker)

    def _warn_capped(self, k: AgentsPerScene) -> None:
        cap = min(self.slots_per_worker)
        most = self.max_agents_per_scene if k == "all" else int(k)
        if most > cap:
            warnings.warn(
                f"agents_per_scene={k!r} asks for up to {most} vehicles per instance, but an instance never spans "
                f"workers: with {self.n_workers} workers of {list(self.slots_per_worker)} slots, instances control at "
                f"most {cap} vehicles",
                stacklevel=3,
            )


class SubprocDrivingVecEnv(ShardedSlotsMixin, VecEnv):
    """A :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` whose slots run in several worker processes.

    Worker ``w`` runs a DrivingVecEnv over ``slots_per_worker[w]`` slots (:func:`split_slots`), seeded with
    ``derive_worker_seeds(seed, n_workers)[w]``; slot order is worker 0's slots, then worker 1's, and so on. The
    workers step in parallel, so this pays off when a step costs more than the pickling of its results (large
    instances, many slots); on a machine with fewer free cores than workers it is slower than in-process.

    An instance never spans workers, so it controls at most as many vehicles as its worker has slots; a larger
    ``agents_per_scene`` is cut down to that (with a warning). ``infos[i]["scene_index"]`` numbers the instances of
    the whole env, worker 0's first, in the order of :meth:`controlled_per_instance`.

    How the VecEnv methods reach the workers: :meth:`get_attr` answers each requested slot with the attribute of the
    worker that holds it; :meth:`set_attr` and :meth:`env_method` change the settings of every worker whatever
    ``indices`` says (a DrivingVecEnv's settings are shared by all its slots, and the workers must agree), and
    :meth:`env_method` returns, for each requested slot, the result of its worker. Methods that concern the whole env
    (``set_agents_per_scene``, ``controlled_per_instance``, ``seed``, ``render``) run this class's own version.

    Workers are started with ``start_method`` (``"forkserver"`` where available, else ``"spawn"``; both need the
    calling script to guard its entry point with ``if __name__ == "__main__":``). They exit in :meth:`close`, when the
    env is garbage collected, or at interpreter exit.

    :param scenes: the recordings to sample from (sent once to every worker)
    :param n_slots: number of env slots in total, fixed for the life of the env
    :param agents_per_scene: vehicles controlled per instance, or ``"all"``
    :param n_workers: number of worker processes (at most ``n_slots``)
    :param seed: seed from which the workers' seeds are derived
    :param start_method: multiprocessing start method (``"forkserver"``, ``"spawn"`` or ``"fork"``)
    :param simulator: a simulator over ``scenes`` to send to the workers instead of letting each build its own
        (saves each worker the projection of the logs, at the price of pickling it)
    :param env_kwargs: every other :class:`DrivingVecEnv` argument (horizon, prime_steps, terminate_on_collision, ...)
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        n_slots: int = 100,
        agents_per_scene: AgentsPerScene = 1,
        *,
        n_workers: int = 2,
        seed: int | None = None,
        start_method: str | None = None,
        simulator: Simulator | None = None,
        **env_kwargs: Any,
    ) -> None:
        if not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
            raise ValueError(f"n_slots must be an integer >= 1, got {n_slots!r}")
        if not isinstance(n_workers, (int, np.integer)) or not 1 <= n_workers <= n_slots:
            raise ValueError(f"n_workers must be an integer in 1..n_slots={n_slots}, got {n_workers!r}")
        accepted = [p for p in inspect.signature(DrivingVecEnv).parameters if p not in _PER_WORKER]
        unknown = sorted(set(env_kwargs) - set(accepted))
        if unknown:
            raise TypeError(
                f"unknown DrivingVecEnv option(s) {', '.join(map(repr, unknown))}; accepted: {', '.join(accepted)}"
            )
        if len(scenes) == 0:
            raise ValueError("SubprocDrivingVecEnv needs at least one scene")
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        if start_method not in methods:
            raise ValueError(f"start_method must be one of {methods}, got {start_method!r}")
        self.scenes = tuple(scenes)
        self.n_workers = int(n_workers)
        self.slots_per_worker = tuple(split_slots(int(n_slots), self.n_workers))
        #: first slot of each worker, and the worker of every slot
        self._slot_start = np.concatenate([[0], np.cumsum(self.slots_per_worker)]).astype(np.int64)
        self._slot_worker = np.repeat(np.arange(self.n_workers), self.slots_per_worker)
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        self.waiting = False
        self.closed = False

        ctx = mp.get_context(start_method)
        pipes = [ctx.Pipe() for _ in range(self.n_workers)]
        self._remotes: list[Connection] = [parent for parent, _ in pipes]
        self._processes: list[Any] = []
        # registered before the first start, so that any worker already running is shut down however __init__ ends
        self._finalizer = weakref.finalize(self, _shutdown, self._remotes, self._processes, JOIN_TIMEOUT)
        for parent, child in pipes:
            # daemon: a worker must never outlive a parent that crashed
            process = ctx.Process(target=_worker, args=(child, parent), daemon=True)  # type: ignore[attr-defined]
            process.start()
            self._processes.append(process)
            child.close()
        try:
            # the recordings are pickled once and every worker gets the same bytes; then its own share and seed
            common = pickle.dumps((self.scenes, simulator), protocol=pickle.HIGHEST_PROTOCOL)
            for w, remote in enumerate(self._remotes):
                remote.send_bytes(common)
                remote.send((self.slots_per_worker[w], agents_per_scene, self.worker_seeds[w], env_kwargs))
            observation_space, action_space, self.render_mode = self._gather(range(self.n_workers))[0]
        except BaseException:
            self.close()
            raise
        super().__init__(int(n_slots), observation_space, action_space)
        self._warn_capped(agents_per_scene)

    # ------------------------------------------------------------------------------------------------------------------
    # talking to the workers
    def _recv(self, w: int) -> tuple[str, Any]:
        try:
            return self._remotes[w].recv()
        except (EOFError, ConnectionError) as exc:
            code = self._processes[w].exitcode
            raise RuntimeError(f"worker {w} (pid {self._processes[w].pid}) exited unexpectedly (exit code {code})") from exc

    def _gather(self, workers: Sequence[int] | range) -> list[Any]:
        """Replies of ``workers``, in order; every reply is read before a worker's error is re-raised here."""
        replies = [self._recv(w) for w in workers]
        for w, (tag, payload) in zip(workers, replies, strict=True):
            if tag == "error":
                exc, text = payload
                raise exc from WorkerError(f"in worker {w}:\n{text}")
        return [payload for _, payload in replies]

    def _check_idle(self) -> None:
        """Refuse a new command while the env is closed or a step's replies are still in the pipes."""
        if self.closed:
            raise RuntimeError("the env is closed")
        if self.waiting:
            raise RuntimeError("a step is in flight: call step_wait() first")

    def _call(self, cmd: str, data: Any = None, workers: Sequence[int] | range | None = None) -> list[Any]:
        """Send one command to ``workers`` (default all), then collect their replies."""
        self._check_idle()
        workers = range(self.n_workers) if workers is None else workers
        for w in workers:
            self._remotes[w].send((cmd, data))
        return self._gather(workers)

    def _call_each(self, cmd: str, data: Sequence[Any]) -> list[Any]:
        """Send every worker its own argument of one command, then collect their replies."""
        self._check_idle()
        for remote, d in zip(self._remotes, data, strict=True):
            remote.send((cmd, d))
        return self._gather(range(self.n_workers))

    def _per_slot(self, indices: VecEnvIndices, per_worker: Sequence[Any] | dict[int, Any]) -> list[Any]:
        """For each requested slot, the value of the worker that holds it."""
        return [per_worker[self._slot_worker[i]] for i in self._get_indices(indices)]

    def _workers_of(self, indices: VecEnvIndices) -> list[int]:
        """Workers holding at least one of the requested slots, in order (the indices are validated)."""
        idx = np.fromiter(self._get_indices(indices), dtype=np.int64)
        if ((idx < 0) | (idx >= self.num_envs)).any():
            raise IndexError(f"slot indices must be in 0..{self.num_envs - 1}, got {idx.tolist()}")
        return np.unique(self._slot_worker[idx]).tolist()

    # ------------------------------------------------------------------------------------------------------------------
    # VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every worker; return the first observations of all slots, (n_slots, 66) float32."""
        replies = self._call("reset")
        self.reset_infos = [info for _, infos in replies for info in infos]
        return np.concatenate([obs for obs, _ in replies])

    def step_async(self, actions: np.ndarray) -> None:
        # checked here rather than in the workers, so that a bad batch leaves every worker unstepped
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        self._check_idle()
        for w, remote in enumerate(self._remotes):
            remote.send(("step", actions[self._slot_start[w] : self._slot_start[w + 1]]))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        if not self.waiting:
            raise RuntimeError("call step_async() before step_wait()")
        try:
            replies = self._gather(range(self.n_workers))
        finally:
            self.waiting = False
        infos: list[dict[str, Any]] = []
        offset = 0
        for _, _, _, worker_infos in replies:
            if offset:  # number instances across the whole env, worker 0's first
                for info in worker_infos:
                    info["scene_index"] += offset
            # instances take contiguous slot runs in order, so the last slot's instance is the worker's last one
            offset = worker_infos[-1]["scene_index"] + 1
            infos += worker_infos
        obs = np.concatenate([r[0] for r in replies])
        rewards = np.concatenate([r[1] for r in replies])
        dones = np.concatenate([r[2] for r in replies])
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Stop the workers (waiting for a step in flight first) and close the pipes; safe to call twice."""
        if self.closed:
            return
        if self.waiting:
            for w in range(self.n_workers):
                try:
                    self._recv(w)
                except RuntimeError:
                    pass
            self.waiting = False
        self.closed = True
        self._finalizer()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the worker env holding each requested slot (whole-env counts are answered here)."""
        if attr_name in _OWN_ATTRIBUTES:
            return [getattr(self, attr_name) for _ in self._get_indices(indices)]
        workers = self._workers_of(indices)
        values = dict(zip(workers, self._call("get_attr", attr_name, workers), strict=True))
        return self._per_slot(indices, values)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of every worker env (the settings are shared by all slots; ``indices`` is only validated)."""
        self._workers_of(indices)
        self._call("set_attr", (attr_name, value))

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method on every worker env and return, per requested slot, the result of the worker holding it.

        Methods of the whole env (``set_agents_per_scene``, ``controlled_per_instance``, ``seed``, ``render``) run
        this env's own version once instead, and its result is returned for each requested slot.
        """
        self._workers_of(indices)
        if method_name in _OWN_METHODS:
            result = getattr(self, method_name)(*method_args, **method_kwargs)
            return [result for _ in self._get_indices(indices)]
        results = self._call("env_method", (method_name, method_args, method_kwargs))
        return self._per_slot(indices, results)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed every worker from ``seed``; the next :meth:`reset` starts the same sequence as a fresh env with it.

        :return: the seed of the worker of each slot
        """
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        self._call_each("seed", self.worker_seeds)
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
        return self._call("render", (mode, instance), [self._check_worker(worker)])[0]

    # ------------------------------------------------------------------------------------------------------------------

    def set_agents_per_scene(self, k: AgentsPerScene) -> None:
        """Change how many vehicles each instance controls, in every worker; takes effect at the next re-pack.

        :param k: vehicles per instance, or ``"all"``; more than a worker's slots is cut down to them (with a warning)
        """
        self._call("env_method", ("set_agents_per_scene", (k,), {}))
        self._warn_capped(k)

    @property
    def agents_per_scene(self) -> AgentsPerScene:
        return self._call("get_attr", "agents_per_scene", [0])[0]

    @property
    def max_agents_per_scene(self) -> int:
        """Most vehicles any recording has present over a whole window (before the cap at the workers' slots)."""
        return self._call("get_attr", "max_agents_per_scene", [0])[0]

    def controlled_per_instance(self) -> list[int]:
        """How many vehicles each instance controls now, worker 0's instances first."""
        return [n for counts in self._call("env_method", ("controlled_per_instance", (), {})) for n in counts]

    @property
    def num_instances(self) -> int:
        return int(sum(self._call("get_attr", "num_instances")))

    def current_state(self, worker: int = 0) -> SimState:
        """The whole world of one worker now (a copy; its instances and slots are numbered within the worker).

        :param worker: the worker
        """
        return self._call("current_state", None, [self._check_worker(worker)])[0]

    @property
    def worker_pids(self) -> list[int | None]:
        """Process ids of the workers."""
        return [p.pid for p in self._processes]
