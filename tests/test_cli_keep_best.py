"""``train --keep-best N``: the model saved is the checkpoint that scored best on selection scenes that neither
training nor the verdict sees, and the selection survives a resume."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch as th

from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.cli.config import ConfigError, TrainArgs
from sb3_psgail.cli.main import main
from sb3_psgail.cli.protocol import scene_names
from sb3_psgail.cli.training_data import load_sources, split_selection
from sb3_psgail.data.sources import DataSource
from sb3_psgail.evaluation import BestCheckpointCallback, ValidationEvalCallback
from sb3_psgail.testing import make_straight_road_scene

TINY = "n_slots: 10\nn_steps: 20\nhorizon: 30\nagents_per_scene: 2\ncurriculum_increment: 2\ncurriculum_every: 1\n"
TINY += "curriculum_max: 6\ndisc_epochs: 1\ndisc_batch_size: 200\nprogress_bar: false\ntensorboard: false\nverbose: 0\n"
TINY += "eval_horizon: 30\nlog_every: 0\n"


def scenes(n, first=0):
    out = []
    for i in range(n):
        s = make_straight_road_scene(4, 60, rng=np.random.default_rng(i))
        out.append(dataclasses.replace(s, scene_id=f"rec{i:02d}", source=f"/data/rec{i:02d}.csv", first_frame=first + 100 * i))
    return out


def params(model):
    return {**model.policy.state_dict(), **{f"d.{k}": v for k, v in model.discriminator.state_dict().items()}}


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_keep_best_saves_the_checkpoint_with_the_lowest_selection_score(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    argv = ["train", "--config", str(cfg), "--iterations", "4", "--keep-best", "1", "--select-rollouts", "2"]
    assert main([*argv, "--eval-rollouts", "2", "--output", str(out)]) == 0
    text = capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())
    kept = config["kept"]
    # selections at the start of iterations 2, 3 and 4 and at the end
    assert [h["iteration"] for h in kept["history"]] == [1.0, 2.0, 3.0, 4.0]
    best = min(kept["history"], key=lambda h: h["score"])
    assert kept["iteration"] == int(best["iteration"]) and kept["score"] == pytest.approx(best["score"])
    assert kept["last_score"] == pytest.approx(kept["history"][-1]["score"])
    # the synthetic traffic selects on a third recording: neither the training one nor the verdict's
    assert config["selection"]["how"] == "synthetic" and config["selection"]["data"] == "synthetic:2"
    assert config["validation"]["data"] == "synthetic:1"
    assert f"iteration {kept['iteration']} of 4, kept by its selection score" in text
    # model.zip is the kept model; the last iteration stays in the checkpoints
    saved, chosen = PSGAIL.load(out / "model.zip"), PSGAIL.load(out / "best" / "best_model.zip")
    assert saved.n_iterations == kept["iteration"]
    a, b = params(saved), params(chosen)
    assert all(th.equal(a[k], b[k]) for k in a)
    assert PSGAIL.load(out / "checkpoints" / "iter_000004" / "model.zip").n_iterations == 4


def test_selection_scenes_are_held_out_of_training_and_of_the_verdict():
    train, selection = split_selection(scenes(12), "/data", 0.25)
    assert scene_names(selection.scenes) == ["rec03", "rec07", "rec11"]
    assert not set(scene_names(train)) & set(scene_names(selection.scenes)) and len(train) == 9
    assert selection.how == "select" and "3 selection scene(s) of the 12 training scenes" in selection.words()
    with pytest.raises(ConfigError, match="--keep-best: 1 training scene"):
        split_selection(scenes(1), "/data/one.csv", 0.25)
    recs = scenes(3)
    kept, none = split_selection(recs, "/data", 0.0)
    assert kept is recs and none is None


@pytest.mark.parametrize("holdout, want", [("spread", ["rec05"]), ("last", ["rec07", "rec08"])])
def test_sources_hold_selection_scenes_out_by_their_rule(holdout, want, tmp_path):
    recs = scenes(12)
    src = DataSource(path=str(tmp_path), holdout=holdout)
    td = load_sources([src], str(tmp_path), 0.25, lambda path: recs, select_split=0.2)
    val = scene_names(td.validation.scenes)
    sel = scene_names(td.selection.scenes)
    assert sel == want
    assert len(val) == 3 and not set(val) & set(sel)
    assert sorted(scene_names(td.scenes) + val + sel) == scene_names(recs)
    with pytest.raises(ConfigError, match="cannot spare selection scenes"):
        load_sources([src], str(tmp_path), 0.5, lambda path: recs[:2], select_split=0.2)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_resumed_selection_keeps_the_recorded_best(tmp_path):
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.experts import extract_demonstrations
    from stable_baselines3.common.logger import configure

    train, val = make_straight_road_scene(12, 120, rng=np.random.default_rng(0)), scenes(1)[0]
    env = DrivingVecEnv([train], n_slots=6, agents_per_scene=3, horizon=20, seed=0)
    tiny = {"n_steps": 20, "batch_size": 60, "discriminator_trainer_kwargs": {"n_epochs": 1, "batch_size": 60}}
    model = PSGAIL("MlpGruPolicy", env, extract_demonstrations([train]), seed=0, device="cpu", **tiny)
    model.set_logger(configure(None, [""]))

    def callback(resume):
        v = ValidationEvalCallback([val], n_rollouts=2, horizon=10, horizons_s=(1,), log_prefix="v")
        return BestCheckpointCallback({"v": v}, tmp_path / "best", eval_every=1, resume=resume)

    first = callback(False)
    model.learn(2 * 120, callback=first)
    record = json.loads((tmp_path / "best" / "selection.json").read_text())
    assert record["best_score"] == pytest.approx(first.best_score) and len(record["history"]) == 2
    again = callback(True)
    assert again.best_score == pytest.approx(first.best_score) and again.history == record["history"]
    assert callback(False).best_score == np.inf
    (tmp_path / "best" / "selection.json").write_text("{}")
    with pytest.raises(ValueError, match=r"selection\.json: not a selection record"):
        callback(True)


def test_keep_best_options_are_checked(tmp_path, capsys):
    assert main(["train", "--keep-best", "-1", "--output", str(tmp_path / "a")]) == 2
    assert "--keep-best" in capsys.readouterr().err
    assert main(["train", "--keep-best", "5", "--select-split", "0", "--output", str(tmp_path / "b")]) == 2
    assert "--select-split" in capsys.readouterr().err
    assert TrainArgs().keep_best == 0
