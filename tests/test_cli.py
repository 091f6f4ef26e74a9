"""The sb3-psgail command: every --help works, and train -> evaluate -> plot -> render runs end to end (tiny budget)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sb3_psgail.cli.main import COMMANDS, main

CLI = [sys.executable, "-m", "sb3_psgail.cli.main"]


def test_top_level_help_lists_every_command():
    out = subprocess.run([*CLI, "--help"], check=True, capture_output=True, text=True).stdout
    for name in COMMANDS:
        assert name in out


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_each_command_help_explains_every_option(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    import dataclasses
    import re

    # each option's entry: from its flag (at the start of a line, or the positional's name) up to the next entry
    entries = re.split(r"\n(?=  \S)", out.split("\n\n", 2)[-1])
    for f in dataclasses.fields(COMMANDS[command]):
        flag = "--" + f.name.replace("_", "-")
        mine = [e for e in entries if re.match(rf"\s*(--(no-)?{f.name.replace('_', '-')}|{f.name})(?![\w-])", e)]
        assert mine, f"{command}: {flag} missing from --help"
        # the whole help text of the field, wherever argparse wrapped (or hyphen-broke) its lines
        squashed = "".join(" ".join(mine).split())
        assert "".join(f.metadata["help"].split()) in squashed, f"{command}: the help of {flag} is not shown with it"


def test_train_evaluate_plot_render_end_to_end(tmp_path):
    run = tmp_path / "run"
    cfg = tmp_path / "train.yaml"
    cfg.write_text("iterations: 1\nn_slots: 10\nn_steps: 20\nhorizon: 30\nagents_per_scene: 5\ncritic_epochs: 1\n")
    subprocess.run(
        [*CLI, "train", "--config", str(cfg), "--output", str(run), "--no-progress-bar", "--no-tensorboard", "--verbose", "0"],
        check=True,
        timeout=300,
    )
    config = json.loads((run / "config.json").read_text())
    assert config["n_slots"] == 10 and config["iterations"] == 1  # the YAML reached the run
    from sb3_psgail.adversarial import PSGAIL

    trained = PSGAIL.load(run / "model.zip")  # a model of the asked-for size, trained for the asked-for iterations
    assert trained.n_iterations == 1 and trained.n_steps == 20 and trained.n_envs == 10
    subprocess.run(
        [*CLI, "evaluate", "--model", str(run / "model.zip"), "--output", str(run / "eval"), "--n-rollouts", "2",
         "--horizon", "20", "--n-controlled", "5"],
        check=True,
        timeout=300,
    )  # fmt: skip
    subprocess.run(
        [*CLI, "evaluate", "--model", "constant_velocity", "--output", str(run / "cv"), "--n-rollouts", "2", "--horizon", "20",
         "--n-controlled", "5"],
        check=True,
        timeout=300,
    )  # fmt: skip
    for folder, method in (("eval", "run"), ("cv", "constant_velocity")):
        (result,) = json.loads((run / folder / "results.json").read_text())["results"]
        assert result["method"] == method
        assert {k: result["config"][k] for k in ("n_controlled", "n_rollouts", "horizon")} == {
            "n_controlled": 5,
            "n_rollouts": 2,
            "horizon": 20,
        }
        table = result["rmse_by_horizon"]
        assert table["horizon_s"] == [1.0, 2.0] and table["n_trajectories"] == [10, 10]  # 2 rollouts x 5 vehicles
        assert all(0.0 < v < 50.0 for q in ("rmse_position", "rmse_speed") for v in table[q])
        assert set(result["rates"]) == {"collision_rate", "offroad_rate", "hard_brake_rate"}
    subprocess.run([*CLI, "plot", str(run / "eval"), str(run / "cv"), "--output", str(run / "fig")], check=True, timeout=300)
    from PIL import Image

    figures = sorted((run / "fig").glob("*.png"))
    assert [p.name for p in figures] == ["fig1_rmse_vs_horizon.png", "fig2_emergent_rates.png"]
    for png in figures:
        with Image.open(png) as im:
            assert im.format == "PNG" and min(im.size) > 100
    subprocess.run(
        [*CLI, "render", "--model", "idm", "--output", str(run / "r.gif"), "--horizon", "10", "--n-controlled", "3"],
        check=True,
        timeout=300,
    )
    with Image.open(run / "r.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == 11  # the start and the 10 steps


def test_unknown_config_key_is_an_error(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("iterationz = 3\n")
    assert main(["train", "--config", str(cfg)]) == 2
    assert "iterationz" in capsys.readouterr().err
