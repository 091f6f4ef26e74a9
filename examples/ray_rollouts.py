"""PS-GAIL with its rollouts simulated in Ray actors (the ``ray`` extra): the same model, another env.

Run: ``python examples/ray_rollouts.py [--workers 2] [--iterations N]``; on a cluster pass ``--address auto``.
"""

from __future__ import annotations

import argparse

import torch as th

from sb3_psgail import PSGAIL
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.envs.ray_env import make_ray_vec_env
from sb3_psgail.experts import extract_demonstrations


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--iterations", type=int, default=4)
    p.add_argument("--address", default=None, help="a running Ray cluster ('auto'); default: start a local one")
    args = p.parse_args()
    th.set_num_threads(1)

    scenes = synthetic_scenes(on_ramp=True, inflow=0.6, ramp_inflow=0.25)
    env = make_ray_vec_env(scenes, n_slots=40, n_workers=args.workers, address=args.address, agents_per_scene=10, horizon=40)
    try:
        model = PSGAIL("MlpGruPolicy", env, extract_demonstrations(scenes), n_steps=40, batch_size=800, seed=0)
        model.learn(args.iterations * 40 * 40)
        print(f"trained {model.n_iterations} iterations on {args.workers} Ray actors")
    finally:
        env.close()


if __name__ == "__main__":
    main()
