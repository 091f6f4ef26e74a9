"""run_seed_sweep: PSGAIL and GAIL over seeds as Ray tasks, one row per run, saved models, failures reported."""

from __future__ import annotations


import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'sb3-psgail[ray]'); sweeps on Ray are optional")

from sb3_psgail.adversarial import GAIL, PSGAIL  # noqa: E402
from sb3_psgail.testing.scenes import make_straight_road_scene  # noqa: E402
from sb3_psgail.experiments.sweep import run_seed_sweep, train_one  # noqa: E402

TINY_TRAIN = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 1}}
TINY_ENV = {"n_slots": 10, "agents_per_scene": 5, "horizon": 30}


pytestmark = pytest.mark.usefixtures("local_ray")


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(20, 120, rng=np.random.default_rng(0), num_lanes=3)


def test_two_methods_two_seeds_give_a_four_row_table_of_saved_models(scene, tmp_path):
    def evaluate(model, scenes):
        # a stand-in for sb3_psgail.evaluation: one deterministic action on a fixed observation
        obs = np.zeros((1, 66), dtype=np.float32)
        return {
            "eval/action_norm": float(np.linalg.norm(model.predict(obs, deterministic=True)[0])),
            "eval/n_scenes": len(scenes),
        }

    table = run_seed_sweep(
        ("PSGAIL", "GAIL"),
        (0, 1),
        [scene],
        total_timesteps=200,
        train_kwargs=TINY_TRAIN,
        env_kwargs=TINY_ENV,
        output_dir=tmp_path,
        evaluate_fn=evaluate,
    )
    assert len(table) == 4
    assert list(zip(table["method"], table["seed"], strict=True)) == [("PSGAIL", 0), ("PSGAIL", 1), ("GAIL", 0), ("GAIL", 1)]
    assert table["error"].isna().all()
    assert (table["n_iterations"] == 1).all() and (table["num_timesteps"] == 200).all()
    assert np.isfinite(table["disc/wasserstein"]).all() and np.isfinite(table["train/value_loss"]).all()
    assert (table["eval/n_scenes"] == 1).all() and np.isfinite(table["eval/action_norm"]).all()
    # the seeds give different models; each row's model is on disk and loads as its method
    assert table.loc[table["method"] == "PSGAIL", "disc/wasserstein"].nunique() == 2
    for method, seed, path in zip(table["method"], table["seed"], table["model_path"], strict=True):
        assert path == str(tmp_path.resolve() / f"{method}_seed{seed}" / "model.zip")
        assert {"PSGAIL": PSGAIL, "GAIL": GAIL}[method].load(path).n_iterations == 1
    assert (tmp_path / "sweep_results.csv").is_file() and (tmp_path / "GAIL_seed1" / "progress.csv").is_file()


def test_a_failed_run_is_reported_not_hidden(scene, tmp_path):
    def broken(model, scenes):
        raise ArithmeticError("evaluation broke")

    with pytest.warns(RuntimeWarning, match="GAIL seed 0 failed: ArithmeticError: evaluation broke"):
        with pytest.raises(RuntimeError, match="every run of the sweep failed"):
            run_seed_sweep(
                ("GAIL",), (0,), [scene], total_timesteps=200, train_kwargs=TINY_TRAIN, env_kwargs=TINY_ENV,
                output_dir=tmp_path, evaluate_fn=broken,
            )  # fmt: skip


def test_bad_sweeps_are_refused_before_any_training(scene, tmp_path):
    with pytest.raises(ValueError, match="unknown method 'PPO'"):
        run_seed_sweep(("PPO",), (0,), [scene], total_timesteps=10)
    with pytest.raises(ValueError, match="repeat a run"):
        run_seed_sweep(("GAIL",), (0, 0), [scene], total_timesteps=10)
    with pytest.raises(ValueError, match="not among the methods"):
        run_seed_sweep(("GAIL",), (0,), [scene], total_timesteps=10, method_kwargs={"PSGAIL": {}})
    with pytest.raises(ValueError, match="must not hold 'seed'"):
        train_one("GAIL", 0, [scene], total_timesteps=10, output_dir=tmp_path, train_kwargs={"seed": 3})
