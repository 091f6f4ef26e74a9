"""SubprocDrivingVecEnv: the slots of a :class:`DrivingVecEnv` spread over several worker processes.

Each worker runs its own :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` over a contiguous share of the slots, and the
parent presents them as one VecEnv with the same interface. Worker 0's slots come first, then worker 1's, and so on.
The recordings are pickled once and sent to every worker at start; after that only numpy batches travel (actions
out; observations, rewards, dones, the info columns and the terminal observations back: a
:class:`~sb3_psgail.envs.infos.StepBatch`), one round trip per worker per step, with all workers stepping in parallel.
The VecEnv API and the worker's commands are :mod:`sb3_psgail.envs.sharded`'s; this module is only the transport.

An instance never spans workers: its vehicles must share one simulator state to see each other. So the number of
vehicles an instance controls is capped at the slots of the worker it runs in (the smallest share sets the cap), and
the warning of :meth:`SubprocDrivingVecEnv.set_agents_per_scene` says when a request is cut down. With the same
``seed`` the env is reproducible, but it does not reproduce an in-process env of the same width: each worker samples
its own instances from its own seed (:func:`derive_worker_seeds`), so it equals the concatenation of in-process envs
built with those seeds.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import signal
import traceback
import weakref
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.sharded import ShardedDrivingVecEnv, ShardWorker
from sb3_psgail.envs.vec_env import AgentsPerScene
from sb3_psgail.sim.simulator import Simulator

#: Seconds :meth:`SubprocDrivingVecEnv.close` waits for a worker to exit before terminating it.
JOIN_TIMEOUT = 10.0


class WorkerError(RuntimeError):
    """The traceback of an exception raised inside a worker (attached as the cause of the re-raised exception)."""


def _portable(exc: BaseException) -> tuple[BaseException, str]:
    """The exception and its traceback text, replaced by a RuntimeError if it cannot cross the pipe."""
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    try:
        pickle.loads(pickle.dumps(exc))  # custom exceptions may pickle but not unpickle
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}"), text
    return exc, text


def _worker(remote: Connection, parent_remote: Connection) -> None:
    """Body of a worker process: read the recordings, then serve :class:`ShardWorker` commands until ``close``."""
    # Ctrl-C reaches the whole process group: the parent decides (it saves a checkpoint, then closes the workers)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent_remote.close()
    worker = ShardWorker()
    try:
        scenes, simulator = pickle.loads(remote.recv_bytes())
    except (EOFError, KeyboardInterrupt):
        return
    while True:
        try:
            cmd, args = remote.recv()
        except (EOFError, KeyboardInterrupt):  # the parent is gone or interrupted: nothing left to serve
            break
        try:
            if cmd == "build":  # the recordings came once, as bytes shared by all workers
                n_slots, agents_per_scene, seed, env_kwargs, overrides = args
                out: Any = worker.build(scenes, n_slots, agents_per_scene, seed, env_kwargs, overrides, simulator)
            elif cmd.startswith("_") or not hasattr(worker, cmd):
                raise NotImplementedError(f"unknown worker command {cmd!r}")
            else:
                out = getattr(worker, cmd)(*args)
            remote.send(("ok", out))
        except KeyboardInterrupt:
            break
        except Exception as exc:
            remote.send(("error", _portable(exc)))
        if cmd == "close":
            break
    remote.close()


def _shutdown(remotes: Sequence[Connection], processes: Sequence[Any], timeout: float) -> None:
    """Ask every worker to exit, wait for it (terminating stragglers), and close the pipes; safe to call twice."""
    for remote in remotes:
        try:
            remote.send(("close", ()))
        except (OSError, ValueError):  # already closed, or the worker is gone
            pass
    for process in processes:
        process.join(timeout)
        if process.is_alive():
            process.terminate()
            process.join(timeout)
    for remote in remotes:
        remote.close()


class SubprocDrivingVecEnv(ShardedDrivingVecEnv):
    """A :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` whose slots run in several worker processes.

    Worker ``w`` runs a DrivingVecEnv over ``slots_per_worker[w]`` slots (:func:`split_slots`), seeded with
    ``derive_worker_seeds(seed, n_workers)[w]``; slot order is worker 0's slots, then worker 1's, and so on. The
    workers step in parallel, so this pays off when a step costs more than the pickling of its results (large
    instances, many slots); on a machine with fewer free cores than workers it is slower than in-process.
    The VecEnv methods behave as described in :mod:`sb3_psgail.envs.sharded` (the same for the Ray env).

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
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        if start_method not in methods:
            raise ValueError(f"start_method must be one of {methods}, got {start_method!r}")
        self._start_method = start_method
        self._simulator = simulator
        self._remotes: list[Connection] = []
        self._processes: list[Any] = []
        self._pending: list[int] = []
        super().__init__(scenes, n_slots, agents_per_scene, n_workers=n_workers, seed=seed, env_kwargs=env_kwargs)
        self._simulator = None  # sent: no need to keep it alive here

    # ------------------------------------------------------------------------------------------------------------------
    # the transport: one pipe per worker process
    def _start(self) -> list[dict[str, Any]]:
        ctx = mp.get_context(self._start_method)
        pipes = [ctx.Pipe() for _ in range(self.n_workers)]
        self._remotes[:] = [parent for parent, _ in pipes]
        # registered before the first start, so that any worker already running is shut down however __init__ ends
        self._finalizer = weakref.finalize(self, _shutdown, self._remotes, self._processes, JOIN_TIMEOUT)
        for parent, child in pipes:
            # daemon: a worker must never outlive a parent that crashed
            process = ctx.Process(target=_worker, args=(child, parent), daemon=True)  # type: ignore[attr-defined]
            process.start()
            self._processes.append(process)
            child.close()
        # the recordings are pickled once and every worker gets the same bytes; then its own share and seed
        common = pickle.dumps((self.scenes, self._simulator), protocol=pickle.HIGHEST_PROTOCOL)
        for remote in self._remotes:
            remote.send_bytes(common)
        self._submit("build", {w: self._build_args(w, self.worker_seeds[w]) for w in range(self.n_workers)})
        built = self._collect()
        return [built[w] for w in range(self.n_workers)]

    def _submit(self, cmd: str, args: dict[int, tuple[Any, ...]]) -> None:
        for w, a in args.items():
            self._remotes[w].send((cmd, a))
        self._pending = list(args)

    def _recv(self, w: int) -> tuple[str, Any]:
        try:
            return self._remotes[w].recv()
        except (EOFError, ConnectionError) as exc:
            code = self._processes[w].exitcode
            raise RuntimeError(f"worker {w} (pid {self._processes[w].pid}) exited unexpectedly (exit code {code})") from exc

    def _collect(self) -> dict[int, Any]:
        """Replies of the pending workers; every reply is read before a worker's error is re-raised here."""
        workers, self._pending = self._pending, []
        replies = {w: self._recv(w) for w in workers}
        for w, (tag, payload) in replies.items():
            if tag == "error":
                exc, text = payload
                raise exc from WorkerError(f"in worker {w}:\n{text}")
        return {w: payload for w, (_, payload) in replies.items()}

    def _shutdown(self) -> None:
        if self._pending:  # a step in flight: read its replies, so that the close command is the next one read
            for w in self._pending:
                try:
                    self._recv(w)
                except RuntimeError:
                    pass
            self._pending = []
        finalizer = getattr(self, "_finalizer", None)
        if finalizer is not None:
            finalizer()

    @property
    def worker_pids(self) -> list[int | None]:
        """Process ids of the workers."""
        return [p.pid for p in self._processes]


__all__ = ["SubprocDrivingVecEnv", "WorkerError"]
