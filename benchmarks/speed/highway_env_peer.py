"""highway-env throughput, the peer of ``sim_throughput.py``; runs in a venv of its own (gymnasium >= 1.0, no torch).

It needs only the standard library, numpy, gymnasium and highway-env, and never imports sb3_psgail: the parent
benchmark starts it with the peer venv's interpreter and reads the JSON it writes. The environment is
``highway-fast-v0`` with one 20-cell :class:`LidarObservation` and one :class:`ContinuousAction` per controlled vehicle
(``MultiAgentObservation`` / ``MultiAgentAction``), at 10 Hz, with no rendering.

Usage::

    python benchmarks/speed/highway_env_peer.py --controlled 1 10 50 100 --output peer.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from importlib import metadata
from typing import Any

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)
import numpy as np
from provenance import result_provenance


def make_env(num_controlled: int, num_vehicles: int, lanes: int, lidar_range: float) -> gym.Env:
    """highway-fast-v0 with ``num_controlled`` lidar-observing, continuously-acting agents among ``num_vehicles``."""
    config = {
        "observation": {
            "type": "MultiAgentObservation",
            "observation_config": {"type": "LidarObservation", "cells": 20, "maximum_range": lidar_range},
        },
        "action": {"type": "MultiAgentAction", "action_config": {"type": "ContinuousAction"}},
        "controlled_vehicles": num_controlled,
        "vehicles_count": max(num_vehicles - num_controlled, 0),
        "lanes_count": lanes,
        "policy_frequency": 10,
        "simulation_frequency": 10,
        "duration": 10_000,  # seconds: no truncation inside a measurement
    }
    return gym.make("highway-fast-v0", config=config, render_mode=None)


def measure(num_controlled: int, steps: int, repeats: int, num_vehicles: int, lanes: int, lidar_range: float) -> dict:
    """Best and median agent-steps per second over ``repeats`` runs of ``steps`` env steps (resets not timed)."""
    env = make_env(num_controlled, num_vehicles, lanes, lidar_range)
    env.action_space.seed(0)
    env.reset(seed=0)
    cfg = env.unwrapped.config
    rates, cpu_rates, episodes = [], [], 0
    for _ in range(repeats):
        actions = [env.action_space.sample() for _ in range(steps)]
        elapsed = cpu = 0.0
        for a in actions:
            t0, c0 = time.perf_counter(), time.process_time()
            _, _, terminated, truncated, _ = env.step(a)
            elapsed += time.perf_counter() - t0
            cpu += time.process_time() - c0
            if terminated or truncated:  # the first controlled vehicle crashed: start again, untimed
                episodes += 1
                env.reset()
        rates.append(num_controlled * steps / elapsed)
        cpu_rates.append(num_controlled * steps / cpu)
    out = {
        "controlled": num_controlled,
        "vehicles_on_road": len(env.unwrapped.road.vehicles),
        "steps_per_run": steps,
        "repeats": repeats,
        "agent_steps_per_s_best": max(rates),
        "agent_steps_per_s_median": float(np.median(rates)),
        "agent_steps_per_s_cpu_best": max(cpu_rates),
        "episodes_restarted": episodes,
        "simulation_frequency": cfg["simulation_frequency"],
        "policy_frequency": cfg["policy_frequency"],
    }
    env.close()
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controlled", type=int, nargs="+", default=[1, 10, 50, 100])
    parser.add_argument("--steps", type=int, default=50, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--vehicles", type=int, default=150, help="vehicles on the road, controlled ones included")
    parser.add_argument("--lanes", type=int, default=5)
    parser.add_argument("--lidar-range", type=float, default=50.0)
    parser.add_argument("--output", required=True)
    args = parser.parse_args(argv)
    result: dict[str, Any] = {
        "env": "highway-fast-v0",
        "observation": "MultiAgentObservation of LidarObservation(cells=20)",
        "action": "MultiAgentAction of ContinuousAction",
        "versions": {p: metadata.version(p) for p in ("highway-env", "gymnasium", "numpy")},
        "python": platform.python_version(),
        "provenance": result_provenance(),
        "results": [],
    }
    for k in args.controlled:
        r = measure(k, args.steps, args.repeats, args.vehicles, args.lanes, args.lidar_range)
        print(f"highway-env  controlled={k:4d}  {r['agent_steps_per_s_best']:10.1f} agent-steps/s (best)", flush=True)
        result["results"].append(r)
    with open(args.output, "w") as fh:
        json.dump(result, fh, indent=2)
    return result


if __name__ == "__main__":
    main()
