"""RayDrivingVecEnv: survival of a dead or hung actor, PSGAIL on it, and no Ray process left behind by close().

That it gives the in-process results and answers the VecEnv API as the subprocess env does is the contract suite's
(``test_sharded_contract.py``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'sb3-psgail[ray]'); the Ray env is optional")

from sb3_psgail.adversarial import PSGAIL  # noqa: E402
from sb3_psgail.testing.scenes import make_straight_road_scene  # noqa: E402
from sb3_psgail.experts.demonstrations import extract_demonstrations  # noqa: E402
from sb3_psgail.envs import DrivingVecEnv  # noqa: E402
from sb3_psgail.envs.ray_env import RayDrivingVecEnv, restart_seed  # noqa: E402
from sb3_psgail.envs.sharded import derive_worker_seeds, split_slots  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV_KWARGS = {"agents_per_scene": 3, "horizon": 30, "prime_steps": 5}
# the module's two envs (3 actors) live at once on the 2-CPU Ray of the module
HALF_CPU = {"num_cpus_per_worker": 0.5}


pytestmark = pytest.mark.usefixtures("local_ray")


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(20, 120, rng=np.random.default_rng(0), num_lanes=3)


def in_process_blocks(scene, n_slots, n_workers, seed, **kwargs):
    """The in-process equivalent: one DrivingVecEnv per worker's share of the slots, seeded as the workers are."""
    return [
        DrivingVecEnv([scene], n_slots=n, seed=s, **kwargs)
        for n, s in zip(split_slots(n_slots, n_workers), derive_worker_seeds(seed, n_workers), strict=True)
    ]


def step_blocks(blocks, actions):
    """Step the blocks and concatenate their results, numbering the instances across blocks as one VecEnv does."""
    outs, start = [], 0
    for env in blocks:
        outs.append(env.step(actions[start : start + env.num_envs]))
        start += env.num_envs
    obs, rewards, dones = (np.concatenate([o[k] for o in outs]) for k in range(3))
    infos, offset = [], 0
    for o in outs:
        for info in o[3]:
            info["scene_index"] += offset
        offset = o[3][-1]["scene_index"] + 1
        infos += o[3]
    return obs, rewards, dones, infos


def wait_dead(handle, timeout=30.0):
    """Block until an actor that was ray.kill-ed answers no more (the kill is asynchronous)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            ray.get(handle.get_attr.remote("num_envs"), timeout=5)
        except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
            return
        time.sleep(0.1)
    raise AssertionError("the killed actor is still answering")


def test_restart_seeds():
    # the conventions of SubprocDrivingVecEnv, so that the two envs are interchangeable
    seeds = derive_worker_seeds(0, 3)
    assert seeds[0] == int(np.random.SeedSequence(0).spawn(3)[0].generate_state(1, dtype=np.uint32)[0])
    # a replacement's seed is reproducible and new
    assert restart_seed(0, 3, 1, 1) == restart_seed(0, 3, 1, 1)
    assert restart_seed(0, 3, 1, 1) not in seeds and restart_seed(0, 3, 1, 1) != restart_seed(0, 3, 1, 2)
    with pytest.raises(ValueError, match="counts from 1"):
        restart_seed(0, 3, 1, 0)


@pytest.fixture(scope="module")
def env2(scene):
    """Two actors over 10 slots, shared by the tests below (each starts from env.seed and its own settings)."""
    with closing(RayDrivingVecEnv([scene], n_slots=10, n_workers=2, seed=0, **HALF_CPU, **ENV_KWARGS)) as env:
        yield env


@pytest.fixture(scope="module")
def env1(scene):
    with closing(RayDrivingVecEnv([scene], n_slots=6, n_workers=1, seed=3, **HALF_CPU, **ENV_KWARGS)) as env:
        yield env


def restore(env, seed=0, terminate=False):
    """Put the shared env back to ENV_KWARGS under ``seed``, as a fresh env would be."""
    env.set_agents_per_scene(ENV_KWARGS["agents_per_scene"])
    env.set_attr("terminate_on_offroad", terminate)
    env.seed(seed)


def test_psgail_learns_on_ray_env_and_curriculum_reaches_every_actor(env2, scene):
    restore(env2)
    curriculum = {"start": 2, "increment": 2, "every_n_iterations": 1, "max_agents": 4}
    model = PSGAIL(
        "MlpGruPolicy",
        env2,
        extract_demonstrations([scene]),
        n_steps=20,
        batch_size=100,
        discriminator_trainer_kwargs={"n_epochs": 1},
        curriculum=curriculum,
        seed=0,
    )
    model.learn(400)
    assert model.n_iterations == 2
    assert np.isfinite(model.logger.name_to_value["disc/wasserstein"])
    # set_agents_per_scene went to both actors, not only to the one owning slot 0
    assert [ray.get(a.get_attr.remote("agents_per_scene")) for a in env2.actors] == [4, 4]


def test_killed_actor_is_restarted_and_only_its_episode_is_lost(env2, scene):
    env = env2
    restore(env)
    blocks = in_process_blocks(scene, 10, 2, 0, **ENV_KWARGS)
    rng = np.random.default_rng(2)
    env.reset()
    for b in blocks:
        b.reset()
    for _ in range(10):
        actions = rng.uniform(-1.0, 1.0, (10, 2)).astype(np.float32)
        last_obs = env.step(actions)[0]
        step_blocks(blocks, actions)
    dead_pid, restarts = env.worker_pids[0], env.n_restarts
    ray.kill(env.actors[0])
    wait_dead(env.actors[0])
    actions = rng.uniform(-1.0, 1.0, (10, 2)).astype(np.float32)
    with pytest.warns(RuntimeWarning, match=r"worker 0 \(slots 0-4\) died during step.*restarting"):
        obs, rewards, dones, infos = env.step(actions)
    want = step_blocks(blocks, actions)
    # lost: the current episode of the killed actor's 5 slots, ended as a truncation with the last observation
    assert dones[:5].all() and (rewards[:5] == 0).all()
    for i in range(5):
        assert infos[i]["actor_restarted"] and infos[i]["TimeLimit.truncated"]
        np.testing.assert_array_equal(infos[i]["terminal_observation"], last_obs[i])
    # its slots start afresh from the restart seed's stream
    assert env.n_restarts == [restarts[0] + 1, restarts[1]] and env.worker_pids[0] != dead_pid
    fresh = DrivingVecEnv([scene], n_slots=5, seed=restart_seed(0, 2, 0, env.n_restarts[0]), **ENV_KWARGS)
    np.testing.assert_array_equal(obs[:5], fresh.reset())
    # not lost: the other actor's slots carry on, step for step the same as without the failure
    np.testing.assert_array_equal(obs[5:], want[0][5:])
    np.testing.assert_array_equal(rewards[5:], want[1][5:])
    assert not dones[5:].any() and not any("actor_restarted" in info for info in infos[5:])
    for _ in range(25):  # past the horizon of the surviving actor: both keep stepping
        actions = rng.uniform(-1.0, 1.0, (10, 2)).astype(np.float32)
        obs, rewards, dones, infos = env.step(actions)
        want = step_blocks(blocks, actions)
        np.testing.assert_array_equal(obs[5:], want[0][5:])
        np.testing.assert_array_equal(dones[:5], fresh.step(actions[:5])[2])


def test_hung_actor_times_out_and_is_replaced(env1):
    env = env1
    env.reset()
    env.timeout_s = 2.0
    # make the actor's next step block (straight through its handle, so that its replacement is not affected)
    # the hang is long enough that a restart (slow on a loaded machine: 90 s seen in CI) still ends well before it
    ray.get(env.actors[0].set_attr.remote("step_batch", lambda: time.sleep(600)))
    start = time.monotonic()
    with pytest.warns(RuntimeWarning, match=r"worker 0 \(slots 0-5\) did not answer step within 2 s"):
        _, _, dones, infos = env.step(np.zeros((6, 2), dtype=np.float32))
    assert time.monotonic() - start < 400
    assert dones.all() and infos[5]["actor_restarted"]
    env.step(np.zeros((6, 2), dtype=np.float32))  # the replacement steps normally


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="counts processes through /proc (Linux)")
def test_connects_to_a_cluster_by_address_and_close_leaves_no_ray_process_behind():
    # a fresh interpreter, not connected to Ray: first it joins this module's Ray by address (close() only disconnects),
    # then it starts a local Ray of its own, which close() must stop with every process it spawned
    script = textwrap.dedent(
        """
        import json, os, sys, time
        import numpy as np
        import ray
        from sb3_psgail.testing.scenes import make_straight_road_scene
        from sb3_psgail.envs.ray_env import RayDrivingVecEnv

        def processes():
            table = {}
            for d in os.listdir("/proc"):
                if d.isdigit():
                    try:
                        stat = open(f"/proc/{d}/stat").read()
                    except OSError:
                        continue
                    rest = stat[stat.rindex(")") + 2 :].split()
                    table[int(d)] = (stat[stat.index("(") + 1 : stat.rindex(")")], rest[0], int(rest[1]))
            return table

        def descendants(root):
            table = processes()
            found, stack = {}, [root]
            while stack:
                parent = stack.pop()
                for pid, (name, state, ppid) in table.items():
                    if ppid == parent and state != "Z":
                        found[pid] = name
                        stack.append(pid)
            return found

        scene = make_straight_road_scene(10, 60)
        kwargs = {"n_slots": 4, "n_workers": 1, "seed": 0, "horizon": 20, "agents_per_scene": 2}
        env = RayDrivingVecEnv([scene], address=sys.argv[1], num_cpus_per_worker=0.5, **kwargs)
        env.reset()
        joined = {"owns": env.owns_ray, "cpus": ray.cluster_resources().get("CPU")}
        env.close()
        joined["initialized_after_close"] = ray.is_initialized()

        env = RayDrivingVecEnv([scene], num_cpus=1, **kwargs)
        env.reset()
        env.step(np.zeros((4, 2), dtype=np.float32))
        before = descendants(os.getpid())
        owns, worker = env.owns_ray, env.worker_pids[0]
        env.close()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            table = processes()
            alive = {p: n for p, n in before.items() if p in table and table[p][1] != "Z"}
            if not alive:
                break
            time.sleep(0.2)
        print(json.dumps({"joined": joined, "owns": owns, "worker": worker, "before": before, "alive": alive,
                          "initialized": ray.is_initialized()}))
        """
    )
    address = ray.get_runtime_context().gcs_address
    out = subprocess.run(
        [sys.executable, "-c", script, address], cwd=ROOT, capture_output=True, text=True, timeout=180, env=os.environ
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    # joined this module's 2-CPU Ray, and leaving it did not stop it
    assert report["joined"] == {"owns": True, "cpus": 2.0, "initialized_after_close": False}
    assert ray.get(ray.put(1)) == 1
    # its own Ray: gcs, raylet and the actor were children of the driver, and none outlives close()
    names = set(report["before"].values())
    assert report["owns"] and {"raylet", "gcs_server"} <= names and str(report["worker"]) in report["before"]
    assert report["alive"] == {}, f"Ray processes still running after close(): {report['alive']}"
    assert not report["initialized"]
