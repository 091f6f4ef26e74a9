"""ValidationEvalCallback: validation RMSE against constant velocity in the training logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from stable_baselines3.common.logger import configure

from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.testing.scenes import make_leader_follower_scene, make_straight_road_scene
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.evaluation import BASELINES, ValidationEvalCallback, evaluate, rmse_by_horizon
from sb3_psgail.evaluation.long_horizon import evaluate_car_following
from sb3_psgail.evaluation.metrics import rates_over_time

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


I80 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_i80_pairs"


def _pairs() -> list:
    """Three real I-80 pairs when present, else three hand-built leader-follower pairs of 25 s."""
    if I80.is_dir():
        from sb3_psgail.data import load_scenes

        with pytest.warns(UserWarning, match="README"):
            return load_scenes(I80, ignore_unknown=True)[:3]
    return [make_leader_follower_scene(250, gap=20.0 + 5 * k, scene_id=f"pair{k}") for k in range(3)]


def test_callback_at_20_s_car_following_on_pairs(tmp_path):
    train = make_straight_road_scene(30, 200, rng=np.random.default_rng(0), num_lanes=3)
    env = DrivingVecEnv([train], n_slots=10, agents_per_scene=5, horizon=30, seed=0)
    model = PSGAIL("MlpGruPolicy", env, extract_demonstrations([train]), **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    pairs = _pairs()
    callback = ValidationEvalCallback(pairs, eval_every=1, horizon=200, horizons_s=(5, 10, 20), protocol="car_following")
    model.learn(2 * 200, callback=callback)
    assert len(callback.history) == 2  # at the start of iteration 2, and at the end
    last = callback.history[-1]
    for key in (
        "eval/rmse_pos_20s", "eval/cv_rmse_pos_20s", "eval/rmse_pos_vs_cv_20s", "eval/rmse_speed_20s",
        "eval/collision_rate_20s", "eval/offroad_rate_20s", "eval/hard_brake_rate_20s", "eval/hard_accel_rate_20s",
        "eval/speed_error_mean_20s", "eval/collision_rate", "eval/hard_accel_rate",
    ):  # fmt: skip
        assert np.isfinite(last[key]), key
    assert pd.read_csv(tmp_path / "progress.csv")["eval/rmse_pos_20s"].notna().sum() == 2
    # the baseline is constant velocity on the car-following instances: each pair's follower, 20 s
    cv = evaluate_car_following(BASELINES["constant_velocity"](), pairs)
    assert last["eval/cv_rmse_pos_20s"] == pytest.approx(rmse_by_horizon(cv, [20])["rmse_position"].iloc[0])
    assert last["eval/rmse_pos_vs_cv_20s"] == pytest.approx(last["eval/rmse_pos_20s"] / last["eval/cv_rmse_pos_20s"])
    final = evaluate_car_following(model, pairs)
    assert last["eval/rmse_pos_20s"] == pytest.approx(rmse_by_horizon(final, [20])["rmse_position"].iloc[0])
    at_20 = rates_over_time(final).set_index("time_s").loc[20.0]
    assert last["eval/speed_error_mean_20s"] == pytest.approx(at_20["speed_error_mean"])


def test_bad_protocol_and_horizons():
    scene = make_straight_road_scene(5, 50, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="protocol"):
        ValidationEvalCallback([scene], protocol="pairs")
    with pytest.raises(ValueError, match=r"beyond the horizon of 40 steps"):
        ValidationEvalCallback([scene], horizons_s=(5, 20))


def test_best_checkpoint_over_two_validation_sets(tmp_path):
    from sb3_psgail.evaluation import BestCheckpointCallback

    train = make_straight_road_scene(30, 200, rng=np.random.default_rng(0), num_lanes=3)
    val_a = make_straight_road_scene(30, 200, rng=np.random.default_rng(1), num_lanes=3)
    val_b = make_straight_road_scene(20, 200, rng=np.random.default_rng(2), num_lanes=2)
    env = DrivingVecEnv([train], n_slots=10, agents_per_scene=5, horizon=30, seed=0)
    model = PSGAIL("MlpGruPolicy", env, extract_demonstrations([train]), **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    a = ValidationEvalCallback([val_a], n_rollouts=3, horizon=20, horizons_s=(1, 2), log_prefix="val_a")
    b = ValidationEvalCallback([val_b], n_rollouts=3, horizon=10, horizons_s=(1,), log_prefix="val_b")
    select = BestCheckpointCallback({"a": a, "b": b}, save_path=tmp_path / "best", eval_every=1)
    model.learn(3 * 200, callback=select)
    # at the start of iterations 2 and 3, and at the end
    assert len(select.history) == 3
    for h in select.history:
        assert h["score"] == pytest.approx(h["a"] + h["b"])
    assert select.best_score == min(h["score"] for h in select.history)
    kept = [h for h in select.history if h["kept"]]
    assert kept[0] is select.history[0] and kept[-1]["score"] == select.best_score
    assert select.best_num_timesteps == int(kept[-1]["num_timesteps"])
    assert select.best_iteration == int(kept[-1]["iteration"])
    record = json.loads((tmp_path / "best" / "selection.json").read_text())
    assert record["best_iteration"] == select.best_iteration and record["best_score"] == select.best_score
    # each set is logged under its own prefix, its score part is its RMSE over constant velocity's at its last horizon
    log = pd.read_csv(tmp_path / "progress.csv")
    assert log["val_a/rmse_pos_vs_cv_2s"].notna().sum() == 3 and log["val_b/rmse_pos_vs_cv_1s"].notna().sum() == 3
    assert log["select/score"].notna().sum() == 3 and "eval/rmse_pos_2s" not in log
    assert select.history[-1]["a"] == pytest.approx(a.history[-1]["val_a/rmse_pos_vs_cv_2s"])
    # the saved model is the kept checkpoint: it scores the best score again
    best = PSGAIL.load(tmp_path / "best" / "best_model.zip", device="cpu")
    parts = []
    for cb in (a, b):
        df = evaluate(best, cb.scenes, n_controlled="all", n_rollouts=3, horizon=cb.horizon, seed=0)
        cv = evaluate(
            BASELINES["constant_velocity"](), cb.scenes, n_controlled="all", n_rollouts=3, horizon=cb.horizon, seed=0
        )
        h = max(cb.horizons_s)
        parts.append(rmse_by_horizon(df, [h])["rmse_position"].iloc[0] / rmse_by_horizon(cv, [h])["rmse_position"].iloc[0])
    assert sum(parts) == pytest.approx(select.best_score)


def test_best_checkpoint_bad_arguments(tmp_path):
    from sb3_psgail.evaluation import BestCheckpointCallback

    scene = make_straight_road_scene(5, 50, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least one validation"):
        BestCheckpointCallback({}, save_path=tmp_path)
    with pytest.raises(ValueError, match="distinct log_prefix"):
        BestCheckpointCallback(
            {"a": ValidationEvalCallback([scene]), "b": ValidationEvalCallback([scene])}, save_path=tmp_path
        )
    with pytest.raises(ValueError, match="eval_every"):
        BestCheckpointCallback({"a": ValidationEvalCallback([scene])}, save_path=tmp_path, eval_every=0)
    with pytest.raises(ValueError, match="log_prefix"):
        ValidationEvalCallback([scene], log_prefix="a/b")
