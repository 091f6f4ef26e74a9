"""Evaluate a driver against the log, draw the paper's figures, and render one rollout to a GIF.

Run: ``python examples/evaluate_plot_render.py [--model us101-psgail|constant_velocity|path/to/model.zip]``. By
default the pretrained US-101 PS-GAIL driver on the embedded synthetic traffic (seconds, no training).
"""

from __future__ import annotations

import argparse

from sb3_psgail import pretrained
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.evaluation import BASELINES, evaluate, plot_all, save_results, summarize
from sb3_psgail.visualization import render_rollout_video


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--model", default="us101-psgail")
    p.add_argument("--rollouts", type=int, default=10)
    p.add_argument("--out", default="runs/examples/evaluate_plot_render")
    args = p.parse_args()

    if args.model in BASELINES:
        driver = BASELINES[args.model]()
    elif args.model in pretrained.PRETRAINED:
        driver = pretrained.load(args.model)
    else:
        from sb3_psgail import PSGAIL

        driver = PSGAIL.load(args.model, device="cpu")
    scenes = synthetic_scenes(on_ramp=True, inflow=0.6, ramp_inflow=0.25)
    results = []
    for name, method in ((args.model, driver), ("idm_mobil", BASELINES["idm_mobil"]())):
        df = evaluate(method, scenes, n_controlled="all", n_rollouts=args.rollouts, horizon=50, seed=0, method=name)
        results.append(summarize(df, name, realism=False))
    save_results(results, args.out)
    for figure in plot_all(results, args.out).values():
        print(f"wrote {figure}")
    one = evaluate(driver, scenes, n_controlled=20, n_rollouts=1, horizon=50, seed=0, method=args.model)
    print(f"wrote {render_rollout_video(one, scenes, f'{args.out}/rollout.gif')}")


if __name__ == "__main__":
    main()
