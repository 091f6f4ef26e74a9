"""A pretrained driver on a scene of one's own, one minute after installing: no data, no training.

``sb3_psgail.pretrained`` loads the best committed models by name; here the US-101 PS-GAIL driver drives every
vehicle of a synthetic recording (three lanes, an on-ramp), is compared with the log and constant velocity, and
one rollout is rendered to a GIF.

Run: ``python examples/pretrained_driver.py [--name us101-psgail|us101-gail]``.
"""

from __future__ import annotations

import argparse

from sb3_psgail import pretrained
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.evaluation import BASELINES, evaluate, summarize
from sb3_psgail.visualization import render_rollout_video


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--name", default="us101-psgail", choices=sorted(pretrained.PRETRAINED))
    p.add_argument("--out", default="runs/examples/pretrained_driver.gif")
    args = p.parse_args()

    print(pretrained.describe(args.name))  # its recipe, data, commit and validation figures
    model = pretrained.load(args.name)
    # a scene of one's own: three lanes and an on-ramp, 30 s of traffic
    scenes = synthetic_scenes(n_lanes=3, road_length=400.0, duration=30.0, on_ramp=True, ramp_inflow=0.2, seed=7)
    for name, method in ((args.name, model), ("constant velocity", BASELINES["constant_velocity"]())):
        df = evaluate(method, scenes, n_controlled="all", n_rollouts=5, horizon=40, seed=0, method=name)
        rmse = summarize(df, name, realism=False).rmse_by_horizon["rmse_position"]
        print(f"{name:18s} position RMSE @4 s: {rmse.iloc[-1]:.2f} m")
    one = evaluate(model, scenes, n_controlled="all", n_rollouts=1, horizon=40, seed=0, method=args.name)
    print(f"wrote {render_rollout_video(one, scenes, args.out)}")


if __name__ == "__main__":
    main()
