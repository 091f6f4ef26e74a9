"""Recipes (named training configurations), the one verdict protocol of ``train`` and ``evaluate``, the quiet output
of ``train``, and the pretrained drivers."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pandas as pd
import pytest

from sb3_psgail.cli.config import ConfigError, TrainArgs, build_args
from sb3_psgail.cli.main import build_parser, main
from sb3_psgail.cli.protocol import held_out_indices, split_for_training
from sb3_psgail.data.sources import format_sources, parse_sources
from sb3_psgail.recipes import get_recipe, list_recipes, recipe_from_mapping, register_recipe

REPO = Path(__file__).resolve().parents[1]
US101 = REPO / ".." / "shared" / "data" / "ngsim_us101_commonroad"
SHIPPED = ("demo", "us101", "us101-gail", "us101-rail", "us101-i80-long")


def _train_ns(argv: list[str]):
    return build_parser().parse_args(["train", *argv])


# ---------------------------------------------------------------------------------------------------------------- recipes


def test_the_shipped_recipes_are_listed_and_each_sets_valid_options():
    recipes = list_recipes()
    assert set(SHIPPED) <= set(recipes)
    for name in SHIPPED:
        args = build_args(TrainArgs, _train_ns(["--recipe", name]))
        for key, value in recipes[name].train.items():
            if key == "data" and isinstance(value, list):  # a list of sources becomes the one string --data takes
                value = format_sources(parse_sources(value))
            assert getattr(args, key) == value, f"recipe {name}: {key}"


def test_the_demo_recipe_is_what_train_does_with_no_arguments():
    demo = build_args(TrainArgs, _train_ns(["--recipe", "demo"]))
    plain = build_args(TrainArgs, _train_ns([]))
    assert dataclasses.replace(demo, recipe=None) == plain


@pytest.mark.parametrize("name", SHIPPED)
def test_each_recipe_states_time_and_result_and_its_figures_are_in_the_cited_file(name):
    recipe = get_recipe(name)
    for text in (recipe.wall_time, recipe.validation):
        assert text
    if recipe.validation == "not yet measured":
        return
    assert recipe.source, f"{name}: a measured result must cite its committed file"
    source = (REPO / recipe.source).read_text()
    for figure in re.findall(r"\d+\.\d+", recipe.validation):
        assert figure in source, f"{name}: {figure} is not in {recipe.source}"


def test_flags_and_config_files_override_the_recipe(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("n_slots: 7\n")
    args = build_args(TrainArgs, _train_ns(["--recipe", "us101", "--iterations", "3", "--config", str(cfg)]))
    assert (args.iterations, args.n_slots, args.horizon, args.finetune_iterations) == (3, 7, 40, 50)
    # the recipe may also come from the config file
    cfg.write_text("recipe: us101-gail\n")
    assert build_args(TrainArgs, _train_ns(["--config", str(cfg)])).algo == "gail"


def test_unknown_recipes_and_bad_recipe_files_are_one_line_errors(tmp_path, capsys):
    assert main(["train", "--recipe", "nope"]) == 2
    assert "unknown recipe 'nope'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nversion: 1\ntrain: {iterationz: 3}\n")
    assert main(["train", "--recipe", str(bad)]) == 2
    assert "unknown train option 'iterationz'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown key"):
        recipe_from_mapping({"name": "x", "version": 1, "train": {}, "colour": 1}, "here")
    with pytest.raises(ValueError, match="'version' must be an integer"):
        recipe_from_mapping({"name": "x", "version": "1", "train": {}}, "here")


def test_a_recipe_on_recordings_asks_for_data(capsys):
    assert main(["train", "--recipe", "us101"]) == 2
    err = capsys.readouterr().err
    assert "recipe us101 trains on the NGSIM US-101 CommonRoad folder" in err and "--data PATH" in err


def test_users_register_their_own_recipes(capsys):
    from sb3_psgail import recipes

    try:
        register_recipe({"name": "mine", "version": 2, "train": {"iterations": 4, "algo": "gail"}})
        assert build_args(TrainArgs, _train_ns(["--recipe", "mine"])).iterations == 4
        with pytest.raises(ValueError, match="exists already"):
            register_recipe({"name": "mine", "version": 3, "train": {}})
        assert main(["recipes"]) == 0
        out = capsys.readouterr().out
        assert all(name in out for name in (*SHIPPED, "mine"))
        assert main(["recipes", "--show", "us101"]) == 0
        assert "--finetune-iterations 50" in capsys.readouterr().out
    finally:
        recipes._REGISTERED.pop("mine", None)


# ----------------------------------------------------------------------------------------------------------------- --help


def test_help_shows_each_default_once():
    parser = build_parser()
    for action in parser._subparsers._group_actions[0].choices["train"]._actions:  # type: ignore[union-attr]
        text = action.help or ""
        assert "(default None)" not in text
        assert not ("default:" in text and "(default " in text), text


# ---------------------------------------------------------------------------------------------------------------- protocol


def test_the_hold_out_rule_is_every_4th_and_never_empty():
    assert held_out_indices(21, 0.25) == [3, 7, 11, 15, 19]
    assert held_out_indices(2, 0.25) == [1]
    assert held_out_indices(1, 0.25) == [] and held_out_indices(8, 0.0) == []


@dataclasses.dataclass
class _S:
    scene_id: str
    source: str = ""


def test_val_data_that_shares_scenes_with_the_training_data_is_refused():
    a, b, c = _S("a"), _S("b"), _S("c")
    train, val = split_for_training([a, b], "x", 0.25, [c], "y")
    assert train == [a, b] and val is not None and val.scenes == [c]
    with pytest.raises(ConfigError, match="shares 1 scene"):
        split_for_training([a, b], "x", 0.25, [_S("b")], "y")
    train, val = split_for_training([a, b, c, _S("d")], "x", 0.25, None, None)
    assert [s.scene_id for s in train] == ["a", "b", "c"] and val is not None and val.record(train)["scenes"] == ["d"]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    from sb3_psgail.data.synthetic import SyntheticConfig, generate_ngsim_file

    folder = tmp_path_factory.mktemp("recordings")
    for seed in range(4):
        cfg = SyntheticConfig.small(duration=8.0, warmup=10.0, seed=seed)
        generate_ngsim_file(folder / f"trajectories-s{seed}.txt", cfg)
    return folder


TINY = ["--iterations", "1", "--n-slots", "6", "--n-steps", "10", "--horizon", "20", "--agents-per-scene", "3",
        "--disc-epochs", "1", "--disc-batch-size", "100", "--no-progress-bar", "--no-tensorboard"]  # fmt: skip


def test_train_and_evaluate_use_one_protocol_on_the_held_out_files(recordings, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(recordings), "--output", str(run), "--eval-rollouts", "2", *TINY]) == 0
    trained = capsys.readouterr().out
    config = json.loads((run / "config.json").read_text())
    val = config["validation"]
    assert val["how"] == "split" and val["scenes"] == ["trajectories-s3"]
    assert val["train_scenes"] == ["trajectories-s0", "trajectories-s1", "trajectories-s2"]
    assert config["model_label"] == "psgail/run"
    first = next(line for line in trained.splitlines() if line.startswith("psgail/run against"))
    assert "1 validation scene(s) of 4" in first and "2 rollouts of 2 s (20 steps)" in first and "every vehicle" in first
    # the hint never names the training files, and suggests plot
    hint = trained[trained.index("next:") :]
    assert "--data" not in hint and "sb3-psgail plot" in hint
    # evaluate with no --data: the same scenes, the same protocol, the same numbers
    assert main(["evaluate", "--model", str(run / "model.zip"), "--output", str(run / "eval")]) == 0
    evaluated = capsys.readouterr().out
    assert first in evaluated.splitlines()
    table = [line for line in trained.splitlines() if line.startswith("│")]
    assert table and all(line in evaluated for line in table)
    results = json.loads((run / "eval" / "results.json").read_text())
    assert results["results"][0]["method"] == "psgail/run"
    # on the training files: refused, unless asked for; --val-split picks the held-out ones again
    assert (
        main(["evaluate", "--model", str(run / "model.zip"), "--data", str(recordings), "--output", str(tmp_path / "e2")]) == 2
    )
    assert "trained this model" in capsys.readouterr().err
    argv = ["evaluate", "--model", str(run / "model.zip"), "--data", str(recordings), "--val-split", "0.25"]
    assert main([*argv, "--output", str(tmp_path / "e3"), "--label", "mine"]) == 0
    assert "mine against" in capsys.readouterr().out


def test_eval_rollouts_0_trains_on_the_same_files_and_the_checkpoint_is_written_once(recordings, tmp_path, capsys):
    records = []
    for n in (0, 2):
        run = tmp_path / f"run{n}"
        argv = ["train", "--data", str(recordings), "--output", str(run), "--eval-rollouts", str(n), "--checkpoint-every", "1"]
        assert main([*argv, *TINY]) == 0
        out = capsys.readouterr().out
        assert [line for line in out.splitlines() if "checkpoint" in line] == [
            line for line in out.splitlines() if line.startswith("saved ")
        ], out  # one line names the checkpoint: the final save
        records.append(json.loads((run / "config.json").read_text())["validation"]["train_scenes"])
    assert records[0] == records[1] == ["trajectories-s0", "trajectories-s1", "trajectories-s2"]


# ---------------------------------------------------------------------------------------------------------- quiet output


def test_far_from_the_experts_is_said_in_words():
    from sb3_psgail.cli.progress import far_from_experts

    n = 100
    calm = pd.DataFrame(
        {
            "accel": [0.5] * n,
            "logged_accel": [0.5] * n,
            **{c: [0.0] * n for c in ("is_colliding", "is_offroad", "hard_brake")},
            **{f"logged_{c}": [0.0] * n for c in ("is_colliding", "is_offroad", "hard_brake")},
        }
    )
    assert far_from_experts(calm) == ""
    wild = calm.assign(accel=[9.0] * n, is_colliding=[1.0] * 10 + [0.0] * 90)
    assert far_from_experts(wild) == "mean |accel| 18x the experts'; 10% of steps in collision (experts 0%)"


# ------------------------------------------------------------------------------------------------------------ pretrained


def test_pretrained_cards_match_their_result_folders():
    from sb3_psgail import pretrained

    for name, entry in pretrained.PRETRAINED.items():
        if not (REPO / entry.results / "run.json").is_file():
            pytest.skip("the result folders are not part of this installed copy")
        assert pretrained.info(name) == pretrained.card_from_results(name)
        assert entry.shipped_zip.read_bytes() == entry.results_zip.read_bytes()


def test_a_pretrained_driver_loads_by_name_and_drives():
    from sb3_psgail import pretrained
    from sb3_psgail.adversarial import GAIL, PSGAIL
    from sb3_psgail.evaluation import evaluate
    from sb3_psgail.testing.scenes import make_straight_road_scene

    model = pretrained.load("us101-psgail")
    assert isinstance(model, PSGAIL) and model.n_iterations == 350
    assert isinstance(pretrained.load("us101-gail"), GAIL)
    df = evaluate(model, [make_straight_road_scene(num_vehicles=4, num_frames=40)], n_rollouts=1, horizon=10)
    assert len(df) > 0 and df["x"].notna().all()
    with pytest.raises(ValueError, match="unknown pretrained driver"):
        pretrained.load("nope")


@pytest.mark.slow
@pytest.mark.skipif(not US101.is_dir(), reason="needs ../shared/data/ngsim_us101_commonroad")
def test_evaluate_a_pretrained_driver_on_its_validation_split(tmp_path, capsys):
    from sb3_psgail import pretrained

    argv = ["evaluate", "--model", "us101-psgail", "--data", str(US101), "--val-split", "0.25", "--n-rollouts", "3"]
    assert main([*argv, "--horizon", "20", "--output", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "us101-psgail against" in out and "5 validation scene(s) of 21" in out
    scenes = json.loads((tmp_path / "e" / "results.json").read_text())["results"][0]["config"]["data_files"]
    assert sorted(Path(f).name for f in scenes) == sorted(pretrained.info("us101-psgail")["validation"]["scenes"])


# -------------------------------------------------------------------------------------------------------------- pictures


def _summary(method: str, scale: float, collision: float = 0.0):
    from sb3_psgail.evaluation import EvaluationResult

    index = pd.Index([1.0, 2.0], name="horizon_s")
    table = pd.DataFrame({f"rmse_{q}": [scale, 2 * scale] for q in ("position", "lane_offset", "speed")}, index=index)
    rates = {"collision_rate": collision, "offroad_rate": 0.0, "hard_brake_rate": 0.004}
    return EvaluationResult(method, table, rates, dict(rates), {"rmse_position": scale})


def test_two_evaluations_plot_together_under_their_labels_in_percent(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from sb3_psgail.cli.config import PlotArgs
    from sb3_psgail.cli.evaluation_commands import plot_command
    from sb3_psgail.evaluation import plots, save_results

    save_results(
        [_summary("psgail/a", 1.0, 0.01), _summary("constant_velocity", 1.5), _summary("idm_mobil", 2.0)], tmp_path / "a"
    )
    save_results([_summary("psgail/a", 0.8), _summary("constant_velocity", 1.5), _summary("idm_mobil", 2.0)], tmp_path / "b")
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or Path(path))
    plot_command(PlotArgs(results=[str(tmp_path / "a"), str(tmp_path / "b")], output=str(tmp_path / "f")))
    fig1, fig2 = figures[:2]
    assert [t.get_text() for t in fig1.axes[0].get_legend().get_texts()] == [
        "psgail/a", "constant_velocity", "idm_mobil", "psgail/a (b)"
    ]  # fmt: skip
    ax = fig2.axes[0]
    assert "%" in ax.get_ylabel()
    heights = sorted(round(p.get_height(), 6) for p in ax.patches)
    assert 1.0 in heights and 0.4 in heights  # 0.01 and 0.004 drawn as 1 % and 0.4 %
    markers = [line for line in ax.get_lines() if line.get_marker() == "o"]
    assert markers and all((line.get_ydata() == 0).all() for line in markers)  # the zero rates are visible
