"""ShardedDrivingVecEnv: the slots of a :class:`DrivingVecEnv` split over workers, whatever carries the messages.

The VecEnv API, the slot bookkeeping and the worker's side of every command are written here once; a subclass only
moves commands to its workers and their answers back (:class:`~sb3_psgail.envs.subproc.SubprocDrivingVecEnv`: pipes
to processes; :class:`~sb3_psgail.envs.ray_env.RayDrivingVecEnv`: Ray actors, which it also restarts).

The conventions every sharded env follows:

- **Slots.** ``n_slots`` are split into ``n_workers`` contiguous shares (:func:`split_slots`), worker 0's first; worker
  ``w`` owns a DrivingVecEnv over its share seeded with ``derive_worker_seeds(seed, n_workers)[w]``. Under a seed the
  env therefore gives exactly the observations, rewards, dones and infos of those in-process DrivingVecEnvs
  concatenated in worker order, with ``infos[i]["scene_index"]`` numbering the instances of the whole env (worker 0's
  first, as :meth:`ShardedDrivingVecEnv.controlled_per_instance`). An instance never spans workers, so it controls
  at most its worker's slots (a larger ``agents_per_scene`` is cut down, with a warning).
- **Commands.** A worker runs a :class:`ShardWorker`; its methods are the one command set (``build``, ``reset``,
  ``step``, ``seed``, ``get_attr``, ``set_attr``, ``env_method``, ``render``, ``close``).
- **Steps.** A worker sends its step as a :class:`~sb3_psgail.envs.infos.StepBatch`: numpy arrays, infos as columns
  and the terminal observations as one array; the list of info dicts SB3 wants is built only here, at the VecEnv edge.
- **reset() first**, as for the in-process env: stepping a new or reseeded env raises before any worker steps.
- **Routing.** :meth:`~ShardedDrivingVecEnv.get_attr` answers whole-env values and the settings every worker shares
  (:data:`OWN_ATTRIBUTES`) itself, and any other attribute, per requested slot, with the value of the worker holding
  it; :meth:`~ShardedDrivingVecEnv.set_attr` and :meth:`~ShardedDrivingVecEnv.env_method` reach every worker whatever
  ``indices`` says (a DrivingVecEnv's settings are shared by all its slots, and the workers must agree), and
  ``env_method`` returns, per requested slot, the result of its worker; whole-env methods (:data:`OWN_METHODS`) run
  this class's own version.
"""

from __future__ import annotations

import inspect
import os
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.envs.infos import StepBatch, merge
from sb3_psgail.envs.vec_env import AgentsPerScene, DrivingVecEnv
from sb3_psgail.sim.config import ObservationConfig
from sb3_psgail.sim.simulator import Simulator, SimState

#: Methods that concern the whole env: ``env_method`` runs the sharded env's own version, once.
OWN_METHODS = ("set_agents_per_scene", "controlled_per_instance", "seed", "render", "get_images")
#: Attributes ``get_attr`` answers without asking a worker: whole-env values, or settings all workers share.
OWN_ATTRIBUTES = (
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
#: Arguments of DrivingVecEnv that the sharded env sets per worker; every other one is passed on unchanged.
PER_WORKER = ("self", "scenes", "n_slots", "agents_per_scene", "seed", "simulator")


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


# ----------------------------------------------------------------------------------------------------------------------
class ShardWorker:
    """The worker's side: one DrivingVecEnv over a worker's share of the slots; each method is one command."""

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
        simulator: Simulator | None = None,
    ) -> dict[str, Any]:
        """Build the env (apart from the constructor, so that a bad argument raises its own error).

        :param scenes: the recordings
        :param n_slots: slots of this worker
        :param agents_per_scene: vehicles per instance, or ``"all"``
        :param seed: this worker's seed
        :param env_kwargs: the other DrivingVecEnv arguments
        :param overrides: attributes set with ``set_attr`` since the env was made (set again in a replacement)
        :param simulator: a simulator over ``scenes`` to use instead of building one
        :return: what the sharded env needs to know of the worker's env
        """
        self.env = DrivingVecEnv(scenes, n_slots, agents_per_scene, seed=seed, simulator=simulator, **env_kwargs)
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
            raise RuntimeError("ShardWorker.build() was not called")
        return self.env

    def reset(self) -> tuple[np.ndarray, int]:
        """:return: first observations (n_slots, 66) and the number of instances"""
        env = self._env()
        obs = env.reset()
        assert isinstance(obs, np.ndarray)
        return obs, env.num_instances

    def step(self, actions: np.ndarray) -> StepBatch:
        """One step of this worker's slots, infos as columns.

        :param actions: (n_slots, 2) actions of this worker's slots
        """
        env = self._env()
        env.step_async(actions)
        return env.step_batch()

    def seed(self, seed: int | None) -> list[int | None]:
        return list(self._env().seed(seed))

    def get_attr(self, name: str) -> Any:
        return getattr(self._env(), name)

    def set_attr(self, name: str, value: Any) -> None:
        setattr(self._env(), name, value)

    def env_method(self, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        return getattr(self._env(), name)(*args, **kwargs)

    def render(self, mode: str | None, instance: int) -> np.ndarray | None:
        return self._env().render(mode, instance=instance)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()


# ----------------------------------------------------------------------------------------------------------------------
class ShardedDrivingVecEnv(VecEnv):
    """The VecEnv API of a DrivingVecEnv whose slots live in ``n_workers`` workers (see the module docstring).

    A subclass implements the transport: :meth:`_start` (start the workers and build their envs), :meth:`_submit`
    (send one command to some workers), :meth:`_collect` (their answers, a worker's error re-raised as itself),
    :meth:`_shutdown` and :attr:`worker_pids`.

    :param scenes: the recordings to sample from
    :param n_slots: number of env slots in total, fixed for the life of the env
    :param agents_per_scene: vehicles controlled per instance, or ``"all"``
    :param n_workers: number of workers (at most ``n_slots``)
    :param seed: seed from which the workers' seeds are derived
    :param env_kwargs: every other :class:`DrivingVecEnv` argument (horizon, prime_steps, terminate_on_collision, ...)
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        n_slots: int,
        agents_per_scene: AgentsPerScene,
        *,
        n_workers: int,
        seed: int | None,
        env_kwargs: dict[str, Any],
    ) -> None:
        name = type(self).__name__
        if not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
            raise ValueError(f"n_slots must be an integer >= 1, got {n_slots!r}")
        if not isinstance(n_workers, (int, np.integer)) or not 1 <= n_workers <= n_slots:
            raise ValueError(f"n_workers must be an integer in 1..n_slots={n_slots}, got {n_workers!r}")
        accepted = [p for p in inspect.signature(DrivingVecEnv).parameters if p not in PER_WORKER]
        unknown = sorted(set(env_kwargs) - set(accepted))
        if unknown:
            raise TypeError(
                f"unknown DrivingVecEnv option(s) {', '.join(map(repr, unknown))}; accepted: {', '.join(accepted)}"
            )
        if len(scenes) == 0:
            raise ValueError(f"{name} needs at least one scene")
        self.scenes = tuple(scenes)
        self.n_workers = int(n_workers)
        self.slots_per_worker = tuple(split_slots(int(n_slots), self.n_workers))
        #: first slot of each worker, and the worker of every slot
        self._slot_start = np.concatenate([[0], np.cumsum(self.slots_per_worker)]).astype(np.int64)
        self._slot_worker = np.repeat(np.arange(self.n_workers), self.slots_per_worker)
        self._seed = seed
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        self._env_kwargs = dict(env_kwargs)
        simulator = getattr(self, "_simulator", None)  # a transport's simulator for its workers, set before this
        #: the feature settings the workers observe with (see :attr:`DrivingVecEnv.observation_config`)
        self.observation_config: ObservationConfig = (
            simulator.observation_config
            if simulator is not None
            else env_kwargs.get("observation_config") or ObservationConfig()
        )
        self._agents_per_scene: AgentsPerScene = agents_per_scene
        #: attributes set with set_attr, for a worker built later (a Ray replacement)
        self._overrides: dict[str, Any] = {}
        self.waiting = False
        self.closed = False
        self._needs_reset = True
        try:
            built = self._start()
        except BaseException:
            self.close()
            raise
        self._max_agents_per_scene = int(built[0]["max_agents_per_scene"])
        self.render_mode = built[0]["render_mode"]
        super().__init__(int(n_slots), built[0]["observation_space"], built[0]["action_space"])
        self._warn_capped(agents_per_scene, stacklevel=4)

    # ------------------------------------------------------------------------------------------------------------------
    # the transport, implemented by a subclass
    def _start(self) -> list[dict[str, Any]]:
        """Start the workers and build their envs (:meth:`_build_args`); :return: each ``ShardWorker.build`` answer"""
        raise NotImplementedError

    def _submit(self, cmd: str, args: dict[int, tuple[Any, ...]]) -> None:
        """Send the command ``cmd`` (a :class:`ShardWorker` method) to each worker in ``args``, with its arguments."""
        raise NotImplementedError

    def _collect(self) -> dict[int, Any]:
        """The answers to the last :meth:`_submit`, by worker; an error raised in a worker is re-raised here."""
        raise NotImplementedError

    def _shutdown(self) -> None:
        """Stop the workers (also after a failed :meth:`_start`); called once."""
        raise NotImplementedError

    @property
    def worker_pids(self) -> list[int | None]:
        """Process ids of the workers."""
        raise NotImplementedError

    def _build_args(self, w: int, seed: int | None) -> tuple[Any, ...]:
        """Arguments of ``ShardWorker.build`` for worker ``w`` after ``scenes`` (each transport ships the scenes)."""
        return (self.slots_per_worker[w], self._agents_per_scene, seed, self._env_kwargs, self._overrides)

    # ------------------------------------------------------------------------------------------------------------------
    # bookkeeping
    def _check_idle(self) -> None:
        """Refuse a new command while the env is closed or a step's answers are still outstanding."""
        if self.closed:
            raise RuntimeError("the env is closed")
        if self.waiting:
            raise RuntimeError("a step is in flight: call step_wait() first")

    def _call(self, cmd: str, *args: Any, workers: Sequence[int] | range | None = None) -> dict[int, Any]:
        """Send one command with the same arguments to ``workers`` (default all); :return: answers by worker"""
        self._check_idle()
        workers = range(self.n_workers) if workers is None else workers
        self._submit(cmd, {w: args for w in workers})
        return self._collect()

    def _call_each(self, cmd: str, args: dict[int, tuple[Any, ...]]) -> dict[int, Any]:
        """Send one command with each worker's own arguments; :return: answers by worker"""
        self._check_idle()
        self._submit(cmd, args)
        return self._collect()

    def _check_worker(self, worker: int) -> int:
        if not isinstance(worker, (int, np.integer)) or not 0 <= worker < self.n_workers:
            raise ValueError(f"worker must be in 0..{self.n_workers - 1}, got {worker!r}")
        return int(worker)

    def _workers_of(self, indices: VecEnvIndices) -> list[int]:
        """Workers holding at least one of the requested slots, in order (the indices are validated)."""
        idx = np.fromiter(self._get_indices(indices), dtype=np.int64)
        if ((idx < 0) | (idx >= self.num_envs)).any():
            raise IndexError(f"slot indices must be in 0..{self.num_envs - 1}, got {idx.tolist()}")
        return np.unique(self._slot_worker[idx]).tolist()

    def _per_slot(self, indices: VecEnvIndices, per_worker: dict[int, Any]) -> list[Any]:
        """For each requested slot, the value of the worker that holds it."""
        return [per_worker[self._slot_worker[i]] for i in self._get_indices(indices)]

    def _warn_capped(self, k: AgentsPerScene, stacklevel: int = 3) -> None:
        cap = min(self.slots_per_worker)
        most = self.max_agents_per_scene if k == "all" else int(k)
        if most > cap:
            warnings.warn(
                f"agents_per_scene={k!r} asks for up to {most} vehicles per instance, but an instance never spans "
                f"workers: with {self.n_workers} workers of {list(self.slots_per_worker)} slots, instances control at "
                f"most {cap} vehicles",
                stacklevel=stacklevel,
            )

    # ------------------------------------------------------------------------------------------------------------------
    # VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every worker; return the first observations of all slots, (n_slots, 66) float32."""
        answers = self._call("reset")
        self._needs_reset = False
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate([answers[w][0] for w in range(self.n_workers)]).astype(np.float32, copy=False)

    def step_async(self, actions: np.ndarray) -> None:
        self._check_idle()
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        # checked here rather than in the workers, so that a bad batch leaves every worker unstepped
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        self._submit("step", {w: (actions[self._slot_start[w] : self._slot_start[w + 1]],) for w in range(self.n_workers)})
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        if not self.waiting:
            raise RuntimeError("call step_async() before step_wait()")
        try:
            answers = self._collect()
        finally:
            self.waiting = False
        # the info dicts are built here, once, from every worker's columns
        return merge([answers[w] for w in range(self.n_workers)])

    def close(self) -> None:
        """Stop the workers (a step in flight is abandoned); safe to call twice."""
        if self.closed:
            return
        self.closed = True
        self.waiting = False
        self._shutdown()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the worker env holding each requested slot (:data:`OWN_ATTRIBUTES` are answered here)."""
        if attr_name in OWN_ATTRIBUTES:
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
            self._overrides[attr_name] = value
        if attr_name == "render_mode":
            self.render_mode = value

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method on every worker env and return, per requested slot, the result of the worker holding it.

        Whole-env methods (:data:`OWN_METHODS`) run this env's own version once instead, and its result is returned
        for each requested slot.
        """
        self._workers_of(indices)
        if method_name in OWN_METHODS:
            result = getattr(self, method_name)(*method_args, **method_kwargs)
            return [result for _ in self._get_indices(indices)]
        return self._per_slot(indices, self._call("env_method", method_name, method_args, method_kwargs))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed every worker from ``seed``; the next :meth:`reset` starts the same sequence as a fresh env with it.

        :return: the seed of the worker of each slot
        """
        self._seed = seed
        self.worker_seeds = derive_worker_seeds(seed, self.n_workers)
        self._call_each("seed", {w: (s,) for w, s in enumerate(self.worker_seeds)})
        self._needs_reset = True  # like DrivingVecEnv.seed: the next call must be reset()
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
        self._call("env_method", "set_agents_per_scene", (k,), {})
        self._agents_per_scene = k if k == "all" else int(k)
        self._warn_capped(k)

    def controlled_per_instance(self) -> list[int]:
        """How many vehicles each instance controls now, worker 0's instances first."""
        counts = self._call("env_method", "controlled_per_instance", (), {})
        return [n for w in range(self.n_workers) for n in counts[w]]

    @property
    def num_instances(self) -> int:
        return int(sum(self._call("get_attr", "num_instances").values()))

    def current_state(self, worker: int = 0) -> SimState:
        """The whole world of one worker now (a copy; its instances and slots are numbered within the worker).

        :param worker: the worker
        """
        w = self._check_worker(worker)
        return self._call("env_method", "current_state", (), {}, workers=[w])[w]


__all__ = ["OWN_ATTRIBUTES", "OWN_METHODS", "ShardWorker", "ShardedDrivingVecEnv", "derive_worker_seeds", "split_slots"]
