"""A short PS-GAIL training on the synthetic default measurably moves the policy toward the experts."""

from __future__ import annotations

import pytest

from sb3_psgail import PSGAIL, DrivingVecEnv
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.experts import extract_demonstrations
from sb3_psgail.data.synthetic import SyntheticConfig
from sb3_psgail.evaluation import emergent_rates, evaluate, mean_rmse


@pytest.mark.parametrize("seed", [0, 1])
def test_short_psgail_training_keeps_vehicles_closer_to_the_experts_lanes(seed: int):
    """20 iterations of 1 000 pairs (5 of a scene's vehicles controlled, 5 s horizon): stochastic rollouts leave the
    road less often and stay closer to the logged lane offset, for both trainer seeds.

    Not covered: deterministic rollouts (the Gaussian's mean). They do not improve at this budget: measured with the
    same settings, seeds 0 / 1, their lane-offset RMSE goes from 0.605 / 0.610 m to 0.894 / 0.973 m after 20
    iterations while their offroad rate stays near 0.01 (0.013 -> 0.009 / 0.012). What this test shows is that the
    discriminator's signal reaches the policy, not that the policy's mean drives better.

    Run with ``preset="legacy"`` (the defaults before the realism ablation), which these figures were measured with.
    Under today's defaults the discriminator sees the policy's observations self-normalised, which hides the lane-offset
    shift it learns first here: 20 iterations then move the offroad rate by a few percent only (0.096 -> 0.094, seed
    0), too little for a test; the realism ablation measures those defaults instead.

    Measured here (one torch thread), seeds 0 / 1 of the trainer: offroad rate 0.112 / 0.114 untrained, 0.048 / 0.056
    after 20 iterations, 0.000 / 0.012 after 60; lane-offset RMSE 1.73 / 1.75 m, then 1.28 / 1.41 m, then 0.76 / 0.92 m;
    collision rate 0.052 / 0.054, then 0.089 / 0.059, then 0.030 / 0.024. Speed RMSE rises meanwhile (1.69 -> 2.0-2.2 m/s
    after 60 iterations): lane keeping is what the discriminator teaches first. The assertions keep about half the measured
    improvement after 20 iterations as margin.
    """
    scenes = synthetic_scenes(SyntheticConfig.small())
    env = DrivingVecEnv(scenes, n_slots=20, agents_per_scene=5, horizon=50, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL(
        "MlpGruPolicy",
        env,
        demos,
        n_steps=50,
        batch_size=500,
        discriminator_trainer_kwargs={"n_epochs": 5, "batch_size": 500},
        preset="legacy",
        seed=seed,
    )

    def measure() -> tuple[float, float]:
        df = evaluate(model, scenes, n_controlled=5, n_rollouts=16, horizon=50, seed=3, deterministic=False)
        return emergent_rates(df)["offroad_rate"], mean_rmse(df)["rmse_lane_offset"]

    offroad_before, lane_before = measure()
    model.learn(20 * 20 * 50)
    offroad_after, lane_after = measure()
    assert offroad_after < 0.75 * offroad_before, (offroad_before, offroad_after)
    assert lane_after < lane_before - 0.2, (lane_before, lane_after)
