"""PS-GAIL in five lines on real NGSIM US-101 traffic: ``learn()``, then the held-out scenes against constant velocity.

Run from the repository root: ``python examples/learn_on_real_data.py [--data FOLDER] [--iterations N]``. The
default 20 iterations take a few minutes on 2 cores; the driver that beats constant velocity needs the ``us101``
recipe's schedule (``sb3-psgail recipes``).
"""

from __future__ import annotations

import argparse

import torch as th

from sb3_psgail import PSGAIL, DrivingVecEnv
from sb3_psgail.data import load_scenes
from sb3_psgail.evaluation import BASELINES, evaluate, summarize
from sb3_psgail.experts import extract_demonstrations


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--data", default="../shared/data/ngsim_us101_commonroad")
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--out", default="runs/examples/learn_on_real_data")
    args = p.parse_args()
    th.set_num_threads(1)  # one thread per process: torch's one per core thrashes a busy 2-core machine

    scenes = load_scenes(args.data)
    train, val = [s for i, s in enumerate(scenes) if i % 4 != 3], scenes[3::4]  # every 4th scene held out
    env = DrivingVecEnv(train, n_slots=50, agents_per_scene=10, horizon=40, seed=0)
    model = PSGAIL("MlpGruPolicy", env, extract_demonstrations(train, simulator=env.sim), n_steps=40, seed=0)
    model.learn(args.iterations * 50 * 40)
    model.save(f"{args.out}/model.zip")

    for name, method in (("psgail", model), ("constant velocity", BASELINES["constant_velocity"]())):
        df = evaluate(method, val, n_controlled="all", n_rollouts=10, horizon=40, seed=0, method=name)
        rmse = summarize(df, name, realism=False).rmse_by_horizon["rmse_position"]
        print(f"{name:18s} position RMSE @4 s on {len(val)} held-out scenes: {rmse.iloc[-1]:.2f} m")


if __name__ == "__main__":
    main()
