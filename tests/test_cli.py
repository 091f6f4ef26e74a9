"""The sb3-psgail command: every --help works, and train -> evaluate -> plot -> render runs end to end (tiny budget)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch as th

from sb3_psgail.cli.main import COMMANDS, main
from sb3_psgail.cli.train import value_batch_size
from sb3_psgail.cli.report import comparison_rows, verdict_lines
from sb3_psgail.evaluation import EvaluationResult

SHORT_TRACK_CSV = Path("../shared/data/ngsim_raw_format/NGSIM_peachtree_5000rows.csv")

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
    cfg.write_text("iterations: 1\nn_slots: 10\nn_steps: 20\nhorizon: 30\nagents_per_scene: 5\ndisc_epochs: 1\n")
    train = subprocess.run(
        [*CLI, "train", "--config", str(cfg), "--output", str(run), "--no-progress-bar", "--no-tensorboard", "--verbose", "0",
         "--eval-rollouts", "2"],
        check=True,
        timeout=300,
        capture_output=True,
        text=True,
    ).stdout  # fmt: skip
    assert (run / "model.zip").is_file()
    # the verdict: a table of the model and both baselines, with units, then whether it beats each
    for text in ("RMSE @1 s [m]", "collision [%]", "offroad [%]", "hard brake [%]", "constant velocity", "IDM + MOBIL"):
        assert text in train, f"{text!r} missing from the verdict:\n{train}"
    assert "beat constant velocity" in train or "beats constant velocity" in train
    assert "sb3-psgail evaluate --model" in train  # the next command to run
    config = json.loads((run / "config.json").read_text())
    assert config["n_slots"] == 10 and config["iterations"] == 1  # the YAML reached the run
    from sb3_psgail.adversarial import PSGAIL

    trained = PSGAIL.load(run / "model.zip")  # a model of the asked-for size, trained for the asked-for iterations
    assert trained.n_iterations == 1 and trained.n_steps == 20 and trained.n_envs == 10
    evaluated = subprocess.run(
        [*CLI, "evaluate", "--model", str(run / "model.zip"), "--output", str(run / "eval"), "--n-rollouts", "2",
         "--horizon", "20", "--n-controlled", "5"],
        check=True,
        timeout=300,
        capture_output=True,
        text=True,
    ).stdout  # fmt: skip
    assert "RMSE @2 s [m]" in evaluated and "constant velocity" in evaluated and "{" not in evaluated  # a table, no dict
    subprocess.run(
        [*CLI, "evaluate", "--model", "constant_velocity", "--output", str(run / "cv"), "--n-rollouts", "2", "--horizon", "20",
         "--n-controlled", "5", "--no-baselines"],
        check=True,
        timeout=300,
    )  # fmt: skip
    results = json.loads((run / "eval" / "results.json").read_text())
    assert [r["method"] for r in results["results"]] == ["psgail/run", "constant_velocity", "idm_mobil"]
    cv = json.loads((run / "cv" / "results.json").read_text())
    assert [r["method"] for r in cv["results"]] == ["constant_velocity"]  # --no-baselines
    for result in (results["results"][0], cv["results"][0]):
        assert {k: result["config"][k] for k in ("n_controlled", "n_rollouts", "horizon")} == {
            "n_controlled": 5,
            "n_rollouts": 2,
            "horizon": 20,
        }
        table = result["rmse_by_horizon"]
        assert table["horizon_s"] == [1.0, 2.0] and table["n_trajectories"] == [10, 10]  # 2 rollouts x 5 vehicles
        assert all(0.0 < v < 50.0 for q in ("rmse_position", "rmse_speed") for v in table[q])
        assert set(result["rates"]) == {"collision_rate", "offroad_rate", "hard_brake_rate", "hard_accel_rate"}
        assert result["over_time"]["time_s"] == [1.0, 2.0]  # the rates per second of the rollout
    assert (run / "eval" / "over_time.csv").is_file() and (run / "eval" / "fig2_over_time.png").is_file()
    subprocess.run([*CLI, "plot", str(run / "eval"), str(run / "cv"), "--output", str(run / "fig")], check=True, timeout=300)
    from PIL import Image

    figures = sorted((run / "fig").glob("*.png"))
    assert [p.name for p in figures] == ["fig1_rmse_vs_horizon.png", "fig2_emergent_rates.png", "fig2_over_time.png"]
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
    err = _error_line(capsys, ["train", "--config", str(cfg)])
    assert "unknown option(s)" in err and "iterationz" in err


def _result(method: str, rmse: list[float], collision: float = 0.0) -> EvaluationResult:
    table = pd.DataFrame({"rmse_position": rmse}, index=pd.Index([float(i + 1) for i in range(len(rmse))], name="horizon_s"))
    rates = {"collision_rate": collision, "offroad_rate": 0.0, "hard_brake_rate": 0.5}
    return EvaluationResult(method, table, rates, dict(rates), {"rmse_position": sum(rmse) / len(rmse)})


def test_verdict_table_columns_units_and_lines():
    results = [_result("psgail", [1.0, 3.0], 0.01), _result("constant_velocity", [0.5, 2.0]), _result("idm_mobil", [1, 4.0])]
    header, rows = comparison_rows(results)
    assert header == ["method", "RMSE @1 s [m]", "RMSE @2 s [m]", "collision [%]", "offroad [%]", "hard brake [%]"]
    assert rows[0] == ["psgail", "1.00", "3.00", "1.0", "0.0", "50.0"]
    assert [r[0] for r in rows] == ["psgail", "constant velocity", "IDM + MOBIL"]
    lines = verdict_lines(results)
    assert lines[0].startswith("psgail does not beat constant velocity: position RMSE @2 s 3.00 m vs 2.00 m")
    assert lines[1].startswith("psgail beats IDM + MOBIL")


def test_long_rollouts_show_the_first_five_seconds_and_the_last():
    header, _ = comparison_rows([_result("m", [1.0] * 10)])
    assert [h for h in header if h.startswith("RMSE")] == [f"RMSE @{h} s [m]" for h in (1, 2, 3, 4, 5, 10)]


def _error_line(capsys, argv: list[str]) -> str:
    """Run the CLI in-process; it must exit with 2 and say one line on stderr, without a traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.skipif(not SHORT_TRACK_CSV.is_file(), reason=f"real NGSIM data not found at {SHORT_TRACK_CSV}")
def test_short_tracks_error_names_the_flag_and_the_flag_fixes_it(capsys):
    err = _error_line(capsys, ["data", "--data", str(SHORT_TRACK_CSV)])
    assert err.startswith("sb3-psgail data: error:") and "--short-tracks drop" in err and "vehicle 104" in err
    assert main(["data", "--data", str(SHORT_TRACK_CSV), "--short-tracks", "drop"]) == 0
    assert "peachtree" in capsys.readouterr().out


def test_unknown_entries_error_names_the_flag(tmp_path, capsys):
    (tmp_path / "notes.md").write_text("not a recording")
    err = _error_line(capsys, ["data", "--data", str(tmp_path)])
    assert "notes.md" in err and "--ignore-unknown" in err
    # skipping them leaves nothing: still one clear line
    assert "holds no recognised recording" in _error_line(capsys, ["data", "--data", str(tmp_path), "--ignore-unknown"])


def test_missing_data_path_and_model_are_one_line(tmp_path, capsys):
    assert "no such file or folder" in _error_line(capsys, ["data", "--data", str(tmp_path / "nope")])
    assert "nope.zip" in _error_line(capsys, ["evaluate", "--model", str(tmp_path / "nope.zip")])


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="no such file or folder"):
        main(["data", "--data", str(tmp_path / "nope"), "--debug"])


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory) -> Path:
    from sb3_psgail.data.synthetic import SyntheticConfig, generate_ngsim_file

    return generate_ngsim_file(tmp_path_factory.mktemp("rec") / "trajectories-small.txt", SyntheticConfig.small())


def test_data_accepts_data_and_the_deprecated_path(small_recording, capsys):
    assert main(["data", "--data", str(small_recording)]) == 0
    assert "trajectories-small" in capsys.readouterr().out
    assert main(["data", "--path", str(small_recording)]) == 0
    out, err = capsys.readouterr()
    assert "trajectories-small" in out and "deprecated" in err


def test_threads_option_sets_torch_threads(small_recording, capsys, monkeypatch):
    from sb3_psgail.cli.main import THREAD_VARIABLES

    for var in THREAD_VARIABLES:  # main() sets them for its worker processes; restore them afterwards
        monkeypatch.setenv(var, "1")
    before = th.get_num_threads()
    try:
        th.set_num_threads(2)
        assert main(["data", "--data", str(small_recording)]) == 0
        assert th.get_num_threads() == 1  # the default: one thread per process
        assert main(["data", "--data", str(small_recording), "--threads", "2"]) == 0
        assert th.get_num_threads() == 2
        assert all(int(os.environ[v]) == 2 for v in THREAD_VARIABLES)
        err = _error_line(capsys, ["data", "--data", str(small_recording), "--threads", "0"])
        assert "--threads: expected a value >= 1" in err
    finally:
        th.set_num_threads(before)


@pytest.mark.parametrize(("buffer", "batch"), [(5000, 1000), (1500, 750), (200, 200), (1009, 1000)])
def test_default_value_batch_divides_the_rollout(buffer, batch):
    assert value_batch_size(buffer) == batch  # min(1000, buffer) warned "does not divide" for 1500
