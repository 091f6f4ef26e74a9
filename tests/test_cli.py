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

    for f in dataclasses.fields(COMMANDS[command]):
        flag = "--" + f.name.replace("_", "-")
        assert flag in out or f.name in out, f"{command}: {flag} missing from --help"
        assert f.metadata["help"].split()[0] in out


def test_train_evaluate_plot_render_end_to_end(tmp_path):
    run = tmp_path / "run"
    cfg = tmp_path / "train.yaml"
    cfg.write_text("iterations: 1\nn_slots: 10\nn_steps: 20\nhorizon: 30\nagents_per_scene: 5\ncritic_epochs: 1\n")
    subprocess.run(
        [*CLI, "train", "--config", str(cfg), "--output", str(run), "--no-progress-bar", "--no-tensorboard", "--verbose", "0"],
        check=True,
        timeout=300,
    )
    assert (run / "model.zip").is_file()
    config = json.loads((run / "config.json").read_text())
    assert config["n_slots"] == 10 and config["iterations"] == 1  # the YAML reached the run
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
    results = json.loads((run / "eval" / "results.json").read_text())
    assert results
    subprocess.run([*CLI, "plot", str(run / "eval"), str(run / "cv"), "--output", str(run / "fig")], check=True, timeout=300)
    assert len(list((run / "fig").glob("*.png"))) >= 2
    subprocess.run(
        [*CLI, "render", "--model", "idm", "--output", str(run / "r.gif"), "--horizon", "10", "--n-controlled", "3"],
        check=True,
        timeout=300,
    )
    assert (run / "r.gif").stat().st_size > 0


def test_unknown_config_key_is_an_error(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("iterationz = 3\n")
    assert main(["train", "--config", str(cfg)]) == 2
    assert "iterationz" in capsys.readouterr().err
