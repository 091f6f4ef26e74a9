"""Benchmark: RecurrentTRPO (GRU policy) against sb3-contrib's TRPO (MLP policy) on a task that needs memory.

Task: CartPole-v1 with the cart and pole velocities hidden (only position and angle are observed) and a continuous
action in [-1, 1] whose sign picks the push direction. A memoryless policy cannot estimate the velocities, so it
cannot balance the pole for long; a recurrent policy can infer them from consecutive observations.

Both algorithms get the same environment-step budget, the same TRPO hyperparameters and their default policy
architectures. The score of a run is the mean return of 10 deterministic evaluation episodes after training
(500 is the maximum). The script also times ``RecurrentTRPO.train()`` on a batch the size of a PS-GAIL
iteration (100 env slots x 100 steps, 66 features, 2 actions).

Run (about 7 minutes on 2 cores)::

    python benchmarks/realism/recurrent_trpo_vs_trpo.py --seeds 0 1 2 --budget 150000 --processes 2
"""

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import TRPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.testing.envs import make_cartpole_no_velocity_continuous
from sb3_psgail.trpo_recurrent import RecurrentTRPO

RESULTS = Path(__file__).resolve().parents[1] / "results" / "recurrent_trpo_vs_trpo/recurrent_trpo_vs_trpo.json"
TASK = "CartPole-v1, velocities hidden (obs = cart position, pole angle), action Box(-1, 1): sign = push direction"
N_ENVS = 16
# Shared by both algorithms; only the policy differs
HYPERPARAMETERS: dict[str, Any] = {
    "n_steps": 64,
    "batch_size": 128,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "learning_rate": 1e-3,
    "cg_max_steps": 10,
    "cg_damping": 0.1,
    "target_kl": 0.01,
    "n_critic_updates": 10,
}
N_EVAL_EPISODES = 10


def run(job: tuple[str, int, int]) -> dict[str, Any]:
    """
    Train one algorithm with one seed and evaluate it.

    :param job: (algorithm name, seed, budget in env steps)
    :return: algorithm, seed, evaluation return, last training-episode return mean, wall time
    """
    algo, seed, budget = job
    th.set_num_threads(1)
    start = time.perf_counter()
    env = make_vec_env(make_cartpole_no_velocity_continuous, n_envs=N_ENVS, seed=seed)
    model: RecurrentTRPO | TRPO
    if algo == "RecurrentTRPO":
        model = RecurrentTRPO("MlpGruPolicy", env, seed=seed, **HYPERPARAMETERS)
    else:
        model = TRPO("MlpPolicy", env, seed=seed, **HYPERPARAMETERS)
    model.learn(budget)
    eval_env = make_vec_env(make_cartpole_no_velocity_continuous, n_envs=1, seed=10_000 + seed)
    returns, _ = evaluate_policy(
        model, eval_env, n_eval_episodes=N_EVAL_EPISODES, deterministic=True, return_episode_rewards=True
    )
    train_returns = [info["r"] for info in model.ep_info_buffer or []]  # last 100 training episodes
    return {
        "algo": algo,
        "seed": seed,
        "eval_return": float(np.mean(returns)),
        "train_return_last_100": float(np.mean(train_returns)),
        "timesteps": int(model.num_timesteps),
        "wall_seconds": round(time.perf_counter() - start, 1),
    }


class RandomFeaturesEnv(gym.Env):
    """Random 66-dim observations and a fixed horizon: the shapes of one controlled vehicle, at almost no cost."""

    observation_space = spaces.Box(-10.0, 10.0, shape=(66,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def __init__(self, horizon: int, first_episode_offset: int, seed: int):
        self.horizon = horizon
        self._rng = np.random.default_rng(seed)
        self._t = 0
        # The first episode starts this many steps in, so that slots end their episodes at different times
        self._offset = first_episode_offset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t, self._offset = self._offset, 0
        return self._rng.normal(size=66).astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        observation = self._rng.normal(size=66).astype(np.float32)
        return observation, float(-np.sum(action**2)), False, self._t >= self.horizon, {}


def time_train(kwargs: dict[str, Any], n_calls: int = 4) -> dict[str, float]:
    """
    Seconds per ``train()`` at 100 env slots x 100 steps (10 000 samples), one torch thread.

    Horizons of 200 steps as in PS-GAIL, with the slots' episodes out of phase, so half the sequences reset mid-rollout.

    :param kwargs: extra RecurrentTRPO keyword arguments
    :param n_calls: timed calls (after one warm-up call)
    :return: median and minimum seconds per call
    """
    th.set_num_threads(1)
    env = DummyVecEnv([partial(RandomFeaturesEnv, horizon=200, first_episode_offset=2 * i, seed=i) for i in range(100)])
    model = RecurrentTRPO("MlpGruPolicy", env, n_steps=100, seed=0, **kwargs)
    durations: list[float] = []
    original_train = model.train

    def timed_train() -> None:
        start = time.perf_counter()
        original_train()
        durations.append(time.perf_counter() - start)

    model.train = timed_train  # type: ignore[method-assign]
    model.learn(100 * 100 * (n_calls + 1))
    timed = durations[1:]
    return {"median_s": round(float(np.median(timed)), 3), "min_s": round(float(np.min(timed)), 3)}


def git_state() -> dict[str, Any]:
    """Commit of the checkout and whether the benchmarked code differs from it (read-only git calls)."""
    repo = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True, cwd=repo)
        paths = ["sb3_psgail/trpo_recurrent", "sb3_psgail/common/recurrent", "benchmarks/realism/recurrent_trpo_vs_trpo.py"]
        status = subprocess.run(
            ["git", "status", "--porcelain", "--", *paths], capture_output=True, text=True, check=True, cwd=repo
        )
    except (OSError, subprocess.CalledProcessError):
        return {"git_commit": None, "uncommitted_changes_in_benchmarked_code": None}
    return {"git_commit": commit.stdout.strip(), "uncommitted_changes_in_benchmarked_code": bool(status.stdout.strip())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--budget", type=int, default=150_000, help="environment steps per run")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--skip-timing", action="store_true", help="do not time train() at 100 x 100")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()

    start = time.perf_counter()
    # The slower RecurrentTRPO runs first, so that the processes finish at about the same time
    jobs = [(algo, seed, args.budget) for algo in ("RecurrentTRPO", "TRPO") for seed in args.seeds]
    runs = []
    with multiprocessing.get_context("spawn").Pool(args.processes) as pool:
        for result in pool.imap_unordered(run, jobs, chunksize=1):
            print(result, flush=True)
            runs.append(result)
    runs.sort(key=lambda r: (r["algo"], r["seed"]))
    results: dict[str, Any] = {}
    for algo in ("RecurrentTRPO", "TRPO"):
        scores = [r["eval_return"] for r in runs if r["algo"] == algo]
        results[algo] = {
            "eval_return_mean": round(float(np.mean(scores)), 1),
            "eval_return_std": round(float(np.std(scores)), 1),
            "runs": [r for r in runs if r["algo"] == algo],
        }
        print(f"{algo}: {results[algo]['eval_return_mean']} +- {results[algo]['eval_return_std']}  ({scores})", flush=True)

    timing: dict[str, Any] = {}
    if not args.skip_timing:
        # Other work on a shared machine slows these timings down; the load average says how busy it was
        timing["load_average_1min_before"] = round(os.getloadavg()[0], 2)
        for name, kwargs in {
            "defaults": {},
            "fisher_sub_sampling_factor=4": {"fisher_sub_sampling_factor": 4},
            "fisher_sub_sampling_factor=4, batch_size=1000": {"fisher_sub_sampling_factor": 4, "batch_size": 1000},
        }.items():
            timing[name] = time_train(kwargs)
            print(f"train() at 100 x 100, {name}: {timing[name]}", flush=True)

    from provenance import result_provenance

    report = {
        "provenance": result_provenance(),
        "task": TASK,
        "budget_timesteps_per_run": args.budget,
        "n_envs": N_ENVS,
        "seeds": args.seeds,
        "shared_hyperparameters": HYPERPARAMETERS,
        "policies": {
            "RecurrentTRPO": "MlpGruPolicy: GRU(64) -> Gaussian head; value MLP (32, 32) on the observation",
            "TRPO": "sb3-contrib MlpPolicy: MLP (64, 64) policy and value",
        },
        "score": f"mean return of {N_EVAL_EPISODES} deterministic evaluation episodes after training (max 500)",
        "results": results,
        "train_seconds_100_envs_x_100_steps_66_obs_2_act": timing,
        "torch_threads_per_process": 1,
        "processes": args.processes,
        "cpu_count": os.cpu_count(),
        "torch_version": th.__version__,
        "wall_seconds": round(time.perf_counter() - start, 1),
        "command": " ".join(["python", *sys.argv]),
        **git_state(),
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
