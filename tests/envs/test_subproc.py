"""SubprocDrivingVecEnv: equal to in-process envs on the derived seeds, routing of VecEnv methods, clean shutdown."""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import time

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.envs.sharded import derive_worker_seeds, split_slots
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv, WorkerError
from sb3_psgail.envs.vec_env import DrivingVecEnv

HORIZON = 40
N_SLOTS = 20


@pytest.fixture(scope="module")
def sub_env(real_scenes, real_sim):
    """Two workers of 10 slots over the real scenes; the simulator is sent along so the workers skip its build."""
    env = SubprocDrivingVecEnv(
        real_scenes, N_SLOTS, agents_per_scene=5, n_workers=2, seed=7, simulator=real_sim, horizon=HORIZON
    )
    yield env
    env.close()


@pytest.fixture
def small_scene():
    """One lane (its frames render fastest) of 6 vehicles."""
    return make_straight_road_scene(num_vehicles=6, num_frames=40, rng=np.random.default_rng(0), num_lanes=1)


def _wait_gone(pids: list[int | None], timeout: float = 10.0) -> bool:
    """True once no process with these ids exists any more (reaped, so not a zombie either)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = []
        for pid in pids:
            assert pid is not None
            try:
                os.kill(pid, 0)
                alive.append(pid)
            except ProcessLookupError:
                pass
        if not alive:
            return True
        time.sleep(0.05)
    return False


def test_seeds_and_slot_split() -> None:
    assert split_slots(20, 2) == [10, 10] and split_slots(7, 3) == [3, 2, 2] and split_slots(5, 5) == [1] * 5
    seeds = derive_worker_seeds(7, 3)
    assert seeds == derive_worker_seeds(7, 3) and len(set(seeds)) == 3
    assert seeds[:2] == derive_worker_seeds(7, 2)  # SeedSequence children do not depend on how many are spawned
    assert derive_worker_seeds(8, 2) != derive_worker_seeds(7, 2)


def test_worker_answers_and_errors(sub_env) -> None:
    """What the contract suite (test_sharded_contract.py) does not see: real scenes and a worker's traceback."""
    assert sub_env.get_attr("_seed", [3, 12]) == sub_env.worker_seeds  # each slot answered by its own worker
    with pytest.warns(UserWarning, match="'all' asks for up to 45 vehicles"):
        sub_env.set_agents_per_scene("all")
    # errors raised in a worker come back as themselves, with the worker's traceback as the cause
    with pytest.raises(ValueError, match="agents_per_scene=46 but no recording has more than 45") as err:
        sub_env.set_agents_per_scene(46)
    assert isinstance(err.value.__cause__, WorkerError) and "in worker 0" in str(err.value.__cause__)
    sub_env.set_agents_per_scene(5)


class ConcatVecEnv(VecEnv):
    """The in-process equivalent of a SubprocDrivingVecEnv: its workers' DrivingVecEnvs side by side, seeded alike."""

    def __init__(self, envs: list[DrivingVecEnv]) -> None:
        self.envs = envs
        self.sizes = [e.num_envs for e in envs]
        super().__init__(sum(self.sizes), envs[0].observation_space, envs[0].action_space)

    def seed(self, seed=None):
        # what SubprocDrivingVecEnv.seed does: worker w gets the w-th derived seed
        return [s for e, ws in zip(self.envs, derive_worker_seeds(seed, len(self.envs)), strict=True) for s in e.seed(ws)]

    def reset(self):
        return np.concatenate([e.reset() for e in self.envs])

    def step_async(self, actions) -> None:
        self._actions = np.split(actions, np.cumsum(self.sizes)[:-1])

    def step_wait(self):
        parts = [e.step(a) for e, a in zip(self.envs, self._actions, strict=True)]
        obs, rew, done = (np.concatenate([p[i] for p in parts]) for i in range(3))
        return obs, rew, done, [info for p in parts for info in p[3]]

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(e, attr_name) for e, n in zip(self.envs, self.sizes, strict=True) for _ in range(n)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        raise NotImplementedError

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise NotImplementedError

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def test_ppo_on_subproc_env_trains_exactly_as_in_process(sub_env, real_scenes, real_sim) -> None:
    """The same seed gives the same PPO parameters whether the slots run in worker processes or in this one."""
    ppo = dict(n_steps=32, batch_size=160, n_epochs=1, seed=0, device="cpu")
    refs = [DrivingVecEnv(real_scenes, 10, agents_per_scene=5, simulator=real_sim, horizon=HORIZON) for _ in range(2)]
    models = []
    for env in (sub_env, ConcatVecEnv(refs)):  # one after the other: each seeds the global torch generator
        models.append(PPO("MlpPolicy", env, **ppo))
        if len(models) == 1:
            before = [p.detach().clone() for p in models[0].policy.parameters()]
        models[-1].learn(total_timesteps=1280)
        assert models[-1].num_timesteps == 1280
    assert any(not th.equal(p, q) for p, q in zip(before, models[0].policy.parameters(), strict=True))
    for p, q in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        assert th.equal(p, q)


def test_bad_arguments_start_nothing(real_scenes, small_scene) -> None:
    before = set(mp.active_children())
    with pytest.raises(ValueError, match="n_slots must be an integer >= 1"):
        SubprocDrivingVecEnv(real_scenes, 0)
    with pytest.raises(ValueError, match="start_method must be one of"):
        SubprocDrivingVecEnv(real_scenes, 4, start_method="thread")
    # an error while the workers build their envs: raised here, and the workers are gone
    with pytest.raises(ValueError, match="agents_per_scene=7 but no recording has more than 6") as err:
        SubprocDrivingVecEnv([small_scene], 4, agents_per_scene=7, n_workers=1, horizon=20, start_method="spawn")
    assert isinstance(err.value.__cause__, WorkerError)
    assert set(mp.active_children()) <= before


def test_render_state_and_shutdown_on_garbage_collection(small_scene) -> None:
    env = SubprocDrivingVecEnv([small_scene], 6, agents_per_scene=3, n_workers=2, seed=0, horizon=20)
    pids = env.worker_pids
    assert len(set(pids)) == 2 and os.getpid() not in pids
    env.reset()
    assert env.current_state(worker=1).num_instances == 1
    frame = env.render()  # worker 0, instance 0
    assert frame is not None and frame.shape == (300, 800, 3) and frame.dtype == np.uint8
    with pytest.raises(ValueError, match=r"worker must be in 0\.\.1"):
        env.render(worker=2)
    env.step_async(np.zeros((6, 2)))  # a step still in flight when the env is dropped
    del env
    gc.collect()
    assert _wait_gone(pids), f"worker processes {pids} still exist after garbage collection"


def test_close_stops_the_workers(sub_env) -> None:
    """Last in the module: it closes the shared env (the fixture's own close then does nothing)."""
    pids = sub_env.worker_pids
    sub_env.close()
    sub_env.close()  # twice is fine
    assert sub_env.closed and _wait_gone(pids), f"worker processes {pids} still exist after close()"
    assert not set(mp.active_children()) & set(sub_env._processes)
    with pytest.raises(RuntimeError, match="closed"):
        sub_env.reset()
    with pytest.raises(RuntimeError, match="closed"):
        sub_env.step(np.zeros((N_SLOTS, 2)))
