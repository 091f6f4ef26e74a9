"""PS-GAIL against GAIL with the same API, evaluated on the same held-out instances and plotted together.

Run: ``python examples/psgail_vs_gail.py [--iterations N]`` (the embedded synthetic traffic; figures under
``runs/examples/psgail_vs_gail/``).
"""

from __future__ import annotations

import argparse

import torch as th

from sb3_psgail import GAIL, PSGAIL, DrivingVecEnv
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.evaluation import BASELINES, evaluate, plot_all, save_results, summarize
from sb3_psgail.experts import extract_demonstrations


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--out", default="runs/examples/psgail_vs_gail")
    args = p.parse_args()
    th.set_num_threads(1)

    traffic = {"on_ramp": True, "inflow": 0.6, "ramp_inflow": 0.25}
    train, held_out = synthetic_scenes(seed=0, **traffic), synthetic_scenes(seed=1, **traffic)
    results = []
    for name, cls in (("psgail", PSGAIL), ("gail", GAIL)):
        env = DrivingVecEnv(train, n_slots=50, agents_per_scene=10, horizon=40, seed=0)
        model = cls("MlpGruPolicy", env, extract_demonstrations(train, simulator=env.sim), n_steps=40, seed=0)
        model.learn(args.iterations * 50 * 40)
        df = evaluate(model, held_out, n_controlled="all", n_rollouts=10, horizon=50, seed=0, method=name)
        results.append(summarize(df, name, realism=False))
    df = evaluate(BASELINES["constant_velocity"](), held_out, n_controlled="all", n_rollouts=10, horizon=50, seed=0)
    results.append(summarize(df, "constant_velocity", realism=False))
    save_results(results, args.out)
    for figure in plot_all(results, args.out).values():
        print(f"wrote {figure}")


if __name__ == "__main__":
    main()
