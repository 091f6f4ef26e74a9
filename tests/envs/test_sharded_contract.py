"""One contract for the in-process DrivingVecEnv, the subprocess env and the Ray env.

Every env kind is built over the same scene and seed; a sharded env must give, step for step, exactly what the
in-process DrivingVecEnvs of its workers' shares and seeds give concatenated (observations, rewards, dones, infos with
instances numbered across workers, terminal observations), and answer the VecEnv API alike. The in-process env is the
one-block case of the same reference, so the whole suite also pins its own behaviour (SB3's terminal-observation
contract, index checks, reseeding). Transport-specific behaviour (worker processes, actor restarts) is tested in
``test_subproc.py`` and ``test_ray_env.py``.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.envs.sharded import ShardedDrivingVecEnv, derive_worker_seeds, split_slots
from sb3_psgail.envs.subproc import SubprocDrivingVecEnv
from sb3_psgail.envs.vec_env import DrivingVecEnv

N_SLOTS = 10
ENV_KWARGS: dict[str, Any] = {"agents_per_scene": 3, "horizon": 30, "prime_steps": 5}
KINDS = ["in_process", "subproc", "ray"]


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(20, 120, rng=np.random.default_rng(0), num_lanes=3)


@pytest.fixture(scope="module", params=KINDS)
def env(request, scene):
    """One env of each kind over 10 slots (2 workers of 5 for the sharded ones), shared by the tests of that kind."""
    kind, started_ray = request.param, False
    if kind == "in_process":
        made: Any = DrivingVecEnv([scene], N_SLOTS, seed=0, **ENV_KWARGS)
    elif kind == "subproc":
        made = SubprocDrivingVecEnv([scene], N_SLOTS, n_workers=2, seed=0, **ENV_KWARGS)
    else:
        ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'sb3-psgail[ray]')")
        from sb3_psgail.envs.ray_env import RayDrivingVecEnv

        if not ray.is_initialized():
            ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR)
            started_ray = True
        made = RayDrivingVecEnv([scene], N_SLOTS, n_workers=2, seed=0, num_cpus_per_worker=0.5, **ENV_KWARGS)
    yield made
    made.close()
    if started_ray:
        ray.shutdown()


def n_workers(env) -> int:
    return env.n_workers if isinstance(env, ShardedDrivingVecEnv) else 1


def blocks_of(env, scene, seed, **kwargs) -> list[DrivingVecEnv]:
    """The in-process reference: one DrivingVecEnv per worker's share, seeded as the workers are."""
    n = n_workers(env)
    seeds = derive_worker_seeds(seed, n) if isinstance(env, ShardedDrivingVecEnv) else [seed]
    return [
        DrivingVecEnv([scene], k, seed=s, **{**ENV_KWARGS, **kwargs})
        for k, s in zip(split_slots(N_SLOTS, n), seeds, strict=True)
    ]


def step_blocks(blocks, actions):
    """Step the blocks and concatenate their results, numbering the instances across blocks."""
    outs, start = [], 0
    for b in blocks:
        outs.append(b.step(actions[start : start + b.num_envs]))
        start += b.num_envs
    infos, offset = [], 0
    for o in outs:
        infos += [{**info, "scene_index": info["scene_index"] + offset} for info in o[3]]
        offset = o[3][-1]["scene_index"] + 1
    return (*(np.concatenate([o[k] for o in outs]) for k in range(3)), infos)


def restore(env, seed=0, terminate=False):
    """Put the shared env back to ENV_KWARGS under ``seed``, as a fresh env would be."""
    env.set_agents_per_scene(ENV_KWARGS["agents_per_scene"])
    env.set_attr("terminate_on_offroad", terminate)
    env.set_attr("terminate_on_collision", False)
    env.seed(seed)


def assert_infos_equal(got, want):
    assert len(got) == len(want) == N_SLOTS
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        assert g.keys() == w.keys(), i
        for key, value in w.items():
            assert type(g[key]) is type(value), (i, key)
            np.testing.assert_array_equal(g[key], value, err_msg=f"slot {i} {key}")


@pytest.mark.parametrize("terminate", [False, True], ids=["fixed-horizon", "terminate-on-offroad"])
def test_steps_equal_in_process_blocks(env, scene, terminate):
    restore(env, 0, terminate)
    blocks = blocks_of(env, scene, 0, terminate_on_offroad=terminate)
    np.testing.assert_array_equal(env.reset(), np.concatenate([b.reset() for b in blocks]))
    assert env.reset_infos == [{}] * N_SLOTS
    rng = np.random.default_rng(1)
    n_full_resets = n_done = 0
    for t in range(65):  # two horizons of 30 steps and a few more: the re-pack and the automatic resets
        actions = rng.uniform(-1.0, 1.0, (N_SLOTS, 2)).astype(np.float32)
        obs, rewards, dones, infos = env.step(actions)
        want = step_blocks(blocks, actions)
        np.testing.assert_array_equal(obs, want[0], err_msg=f"observations at step {t}")
        np.testing.assert_array_equal(rewards, want[1], err_msg=f"rewards at step {t}")
        np.testing.assert_array_equal(dones, want[2], err_msg=f"dones at step {t}")
        assert_infos_equal(infos, want[3])  # terminal observations and TimeLimit.truncated included
        # SB3's contract: the terminal observation and the truncation flag exactly in the done slots
        assert [("terminal_observation" in i) for i in infos] == dones.tolist()
        assert [("TimeLimit.truncated" in i) for i in infos] == dones.tolist()
        assert obs.dtype == np.float32 and rewards.dtype == np.float32 and dones.dtype == bool
        assert obs.flags.writeable and all(
            i["terminal_observation"].flags.writeable for i in infos if "terminal_observation" in i
        )
        n_full_resets += bool(dones.all())
        n_done += int(dones.sum())
    assert n_done > 0
    if not terminate:
        assert n_full_resets == 2
    counts = [n for b in blocks for n in b.controlled_per_instance()]
    assert env.controlled_per_instance() == counts and env.num_instances == len(counts)
    assert max(i["scene_index"] for i in infos) == len(counts) - 1


def test_get_attr_set_attr_env_method(env, scene):
    restore(env)
    assert env.get_attr("num_envs") == [N_SLOTS] * N_SLOTS  # the env's width, not a worker's
    assert env.get_attr("horizon", [0, 9]) == [30, 30]
    assert env.has_attr("terminate_on_collision") and not env.has_attr("no_such_attribute")
    assert env.get_attr("max_agents_per_scene", [0]) == [DrivingVecEnv([scene], 2, **ENV_KWARGS).max_agents_per_scene]
    # settings are shared by every slot, so they reach every worker whatever the indices
    env.set_attr("reward_weights", (2.0, 1.0, 1.0), indices=[0])
    assert env.get_attr("reward_weights") == [(2.0, 1.0, 1.0)] * N_SLOTS
    env.set_attr("reward_weights", (1.0, 1.0, 1.0))
    env.set_attr("terminate_on_collision", True)
    assert env.get_attr("terminate_on_collision", indices=[3, 8]) == [True, True]
    env.env_method("set_agents_per_scene", 2, indices=[0])  # how the curriculum callback calls it
    assert env.agents_per_scene == 2 and env.get_attr("agents_per_scene") == [2] * N_SLOTS
    env.reset()
    blocks = blocks_of(env, scene, 0, agents_per_scene=2)
    for b in blocks:
        b.reset()
    counts = [n for b in blocks for n in b.controlled_per_instance()]
    assert env.controlled_per_instance() == counts
    assert env.env_method("controlled_per_instance", indices=[0]) == [counts]
    assert env.env_method("controlled_per_instance", indices=[4, 9]) == [counts] * 2
    assert env.env_is_wrapped(object, indices=[1, 2]) == [False, False]  # type: ignore[arg-type]
    for call in (lambda: env.get_attr("horizon", [N_SLOTS]), lambda: env.set_attr("horizon", 30, [-1])):
        with pytest.raises(IndexError, match=r"slot indices must be in 0\.\.9"):
            call()
    # an error raised where the env runs comes back as itself
    with pytest.raises(ValueError, match="agents_per_scene=99 but no recording has more than"):
        env.set_agents_per_scene(99)
    assert env.agents_per_scene == 2
    restore(env)


def test_an_instance_never_spans_workers(env):
    if not isinstance(env, ShardedDrivingVecEnv):
        pytest.skip("one block: an instance can use every slot")
    restore(env)
    with pytest.warns(UserWarning, match="never spans workers.*at most 5 vehicles"):
        env.set_agents_per_scene(6)
    env.reset()
    assert env.controlled_per_instance() == [5, 5] and env.agents_per_scene == 6
    restore(env)


def test_seed_reset_first_and_bad_actions(env, scene):
    restore(env)
    seeds = env.seed(7)
    want = [s for s, n in zip(derive_worker_seeds(7, 2), (5, 5), strict=True) for _ in range(n)]
    assert list(seeds) == (want if isinstance(env, ShardedDrivingVecEnv) else [7] * N_SLOTS)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):  # reseeded: reset() comes first
        env.step(np.zeros((N_SLOTS, 2), dtype=np.float32))
    blocks = blocks_of(env, scene, 7)
    np.testing.assert_array_equal(env.reset(), np.concatenate([b.reset() for b in blocks]))
    for actions in (np.zeros((5, 2)), np.zeros((N_SLOTS, 3)), np.zeros(2 * N_SLOTS)):
        with pytest.raises(ValueError, match=r"actions must have shape \(10, 2\)"):
            env.step(actions)
    actions = np.zeros((N_SLOTS, 2))
    actions[7, 0] = np.nan  # in the second worker's share only
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(actions)
    # the bad batches stepped nobody
    obs, _, _, infos = env.step(np.zeros((N_SLOTS, 2), dtype=np.float32))
    assert {i["step"] for i in infos} == {1}
    np.testing.assert_array_equal(obs, step_blocks(blocks, np.zeros((N_SLOTS, 2), dtype=np.float32))[0])


def test_step_in_flight_refuses_other_commands(env):
    if not isinstance(env, ShardedDrivingVecEnv):
        pytest.skip("in-process, step_async only stores the actions")
    restore(env)
    env.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        env.step_wait()  # nothing in flight
    env.step_async(np.zeros((N_SLOTS, 2)))
    with pytest.raises(RuntimeError, match="in flight"):
        env.get_attr("horizon")
    with pytest.raises(RuntimeError, match="in flight"):
        env.step_async(np.zeros((N_SLOTS, 2)))
    _, _, _, infos = env.step_wait()
    assert {i["step"] for i in infos} == {1}


def test_render_and_get_images(env, scene):
    restore(env)
    env.reset()
    blocks = blocks_of(env, scene, 0)
    for b in blocks:
        b.reset()
    frame = env.render()
    assert frame is not None and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    np.testing.assert_array_equal(frame, blocks[0].render())  # worker 0, instance 0
    np.testing.assert_array_equal(env.get_images()[0], frame)
    np.testing.assert_array_equal(env.env_method("render", indices=[0])[0], frame)
    if isinstance(env, ShardedDrivingVecEnv):
        np.testing.assert_array_equal(env.render(instance=1, worker=1), blocks[1].render(instance=1))
        with pytest.raises(ValueError, match=r"worker must be in 0\.\.1"):
            env.render(worker=2)
    with pytest.raises(ValueError, match="render mode 'human' is not supported"):
        env.render("human")


def test_close(env):
    """Last in the module: it closes the shared env of its kind (the fixture's own close then does nothing)."""
    env.close()
    env.close()  # twice is fine
    if isinstance(env, ShardedDrivingVecEnv):
        assert env.closed
        for call in (env.reset, lambda: env.step(np.zeros((N_SLOTS, 2))), lambda: env.get_attr("horizon")):
            with pytest.raises(RuntimeError, match="closed"):
                call()


@pytest.mark.parametrize("kind", ["subproc", "ray"])
def test_bad_arguments(kind, scene):
    if kind == "ray":
        pytest.importorskip("ray")
        from sb3_psgail.envs.ray_env import RayDrivingVecEnv as cls
    else:
        cls = SubprocDrivingVecEnv  # type: ignore[assignment]
    with pytest.raises(ValueError, match="n_slots must be an integer >= 1"):
        cls([scene], 0)
    with pytest.raises(ValueError, match=r"n_workers must be an integer in 1\.\.n_slots=4"):
        cls([scene], 4, n_workers=5)
    with pytest.raises(TypeError, match=r"unknown DrivingVecEnv option.*'horizn'"):
        cls([scene], 4, horizn=40)
    with pytest.raises(ValueError, match="needs at least one scene"):
        cls([], 4)
