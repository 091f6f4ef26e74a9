"""ValidationEvalCallback: validation RMSE against constant velocity in the training logs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from stable_baselines3.common.logger import configure

from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.evaluation import BASELINES, ValidationEvalCallback, evaluate, rmse_by_horizon

TINY = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 2, "batch_size": 200}, "seed": 0}


def test_callback_logs_the_model_and_constant_velocity_on_the_same_instances(tmp_path):
    train = make_straight_road_scene(30, 200, rng=np.random.default_rng(0), num_lanes=3)
    val = make_straight_road_scene(30, 200, rng=np.random.default_rng(1), num_lanes=3)
    env = DrivingVecEnv([train], n_slots=10, agents_per_scene=5, horizon=30, seed=0)
    model = PSGAIL("MlpGruPolicy", env, extract_demonstrations([train]), **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = ValidationEvalCallback(
        [val], eval_every=2, n_rollouts=4, horizon=20, horizons_s=(1, 2), best_model_save_path=tmp_path / "best"
    )
    model.learn(5 * 200, callback=callback)
    # evaluations at the start of iterations 2 and 4, and at the end
    assert len(callback.history) == 3
    log = pd.read_csv(tmp_path / "progress.csv")
    for key in ("eval/rmse_pos_2s", "eval/cv_rmse_pos_2s", "eval/rmse_pos_vs_cv_2s", "eval/hard_accel_frac"):
        assert log[key].notna().sum() == 3, key
    # the baseline is constant velocity on exactly the callback's instances
    cv = evaluate(BASELINES["constant_velocity"](), [val], n_controlled="all", n_rollouts=4, horizon=20, seed=0)
    expected = rmse_by_horizon(cv, [2])["rmse_position"].iloc[0]
    assert callback.history[-1]["eval/cv_rmse_pos_2s"] == pytest.approx(expected)
    last = callback.history[-1]
    assert last["eval/rmse_pos_vs_cv_2s"] == pytest.approx(last["eval/rmse_pos_2s"] / last["eval/cv_rmse_pos_2s"])
    # the final evaluation is of the final policy
    final = evaluate(model, [val], n_controlled="all", n_rollouts=4, horizon=20, seed=0)
    assert last["eval/rmse_pos_2s"] == pytest.approx(rmse_by_horizon(final, [2])["rmse_position"].iloc[0])
    assert (tmp_path / "best" / "best_model.zip").exists()
    assert callback.best_rmse == min(h["eval/rmse_pos_2s"] for h in callback.history)


def test_bad_arguments():
    scene = make_straight_road_scene(5, 50, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="eval_every"):
        ValidationEvalCallback([scene], eval_every=0)
    with pytest.raises(ValueError, match="at least one validation scene"):
        ValidationEvalCallback([])
