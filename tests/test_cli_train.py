"""``sb3-psgail train``: checkpoints, a clean stop on SIGINT/SIGTERM, an exact --resume, and the checks every option
gets whether it comes from the command line or a config file."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch as th

from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.cli.main import main

TINY = "n_slots: 10\nn_steps: 20\nhorizon: 30\nagents_per_scene: 2\ncurriculum_increment: 2\ncurriculum_every: 1\n"
TINY += "curriculum_max: 6\ndisc_epochs: 1\ndisc_batch_size: 200\nprogress_bar: false\ntensorboard: false\nverbose: 0\n"


@pytest.fixture
def tiny(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    return cfg


def params(path):
    model = PSGAIL.load(path)
    return {**model.policy.state_dict(), **{f"discriminator.{k}": v for k, v in model.discriminator.state_dict().items()}}


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_resume_continues_exactly(tiny, tmp_path):
    """4 iterations straight == 2 iterations (the run's own checkpoint) + --resume + 2 more, in every parameter."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    base = ["train", "--config", str(tiny), "--iterations", "4", "--seed", "1"]
    assert main([*base, "--output", str(straight), "--checkpoint-every", "2"]) == 0
    assert sorted(p.name for p in (straight / "checkpoints").iterdir()) == ["iter_000002", "iter_000004"]
    # the run stopped after 2 iterations: only its first checkpoint is there
    shutil.copytree(straight / "checkpoints" / "iter_000002", resumed / "checkpoints" / "iter_000002")
    assert main(["train", "--resume", str(resumed), "--verbose", "0"]) == 0
    a, b = params(straight / "model.zip"), params(resumed / "model.zip")
    assert a.keys() == b.keys()
    assert [k for k in a if not th.equal(a[k], b[k])] == []
    got, want = (json.loads((folder / "config.json").read_text()) for folder in (resumed, straight))
    # the synthetic validation recording is written anew to a temporary file by each process: same scene, other path
    for config in (got, want):
        assert config["validation"]["how"] == "synthetic"
        for key in ("files", "train_files"):
            config["validation"].pop(key)
    assert got == want | {"output": str(resumed), "model_label": "psgail/resumed"}


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_resume_refuses_a_changed_configuration_and_a_fresh_run_refuses_an_unfinished_one(tiny, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--config", str(tiny), "--iterations", "2", "--checkpoint-every", "1", "--output", str(run)]) == 0
    shutil.rmtree(run / "checkpoints" / "iter_000002")  # as if it had been stopped after one iteration
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--gamma", "0.9"]) == 2
    assert "--gamma 0.9 differs from the checkpoint's 0.95" in capsys.readouterr().err
    # a discriminator of other windows could not take the checkpoint's weights
    assert main(["train", "--resume", str(run), "--disc-sequence-length", "4"]) == 2
    assert "--disc-sequence-length 4 differs from the checkpoint's 1" in capsys.readouterr().err
    assert main(["train", "--config", str(tiny), "--output", str(run)]) == 2
    err = capsys.readouterr().err
    assert "unfinished run (iteration 1 of 2" in err and "--resume" in err
    assert main(["train", "--resume", str(tmp_path / "nothing")]) == 2
    assert "no checkpoint in" in capsys.readouterr().err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_saves_a_loadable_checkpoint_and_a_matching_config(sig, tiny, tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-W", "ignore", "-m", "sb3_psgail.cli.main", "train", "--config", str(tiny), "--iterations", "100000",
         "--seed", "7", "--checkpoint-every", "1", "--output", str(run)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        # training is under way once a checkpoint exists (any: the older ones are removed as new ones come)
        while not any((run / "checkpoints").glob("iter_*")):
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"no checkpoint within 240 s: {proc.communicate()}")
            time.sleep(0.2)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    lines = [line for line in err.splitlines() if line.strip()]  # (the CLI turns warnings off)
    # what the signal does, then where the run stopped and how to go on
    assert len(lines) == 2 and "Traceback" not in err, err
    assert f"{sig.name}: stopping at the next step" in lines[0]
    assert f"{sig.name}: stopped at iteration" in lines[1] and "--resume" in lines[1]
    config = json.loads((run / "config.json").read_text())
    assert config["seed"] == 7 and config["iterations"] == 100000
    model = PSGAIL.load(run / "model.zip")
    assert model.seed == 7 and model.n_iterations >= 1
    last = sorted((run / "checkpoints").iterdir())[-1]
    assert last.name == f"iter_{model.n_iterations:06d}"
    assert json.loads((last / "config.json").read_text()) == config
    assert not list(run.glob(".*partial")) and not list((run / "checkpoints").glob(".*"))


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("algo: ppo", "'algo' in {cfg}: expected one of psgail, gail, rail, got 'ppo'"),
        ('tensorboard: "no"', "'tensorboard' in {cfg}: expected true or false (unquoted), got 'no'"),
        ("iterations: 1.5", "'iterations' in {cfg}: expected an integer, got 1.5"),
        ("iterations: 0", "'iterations' in {cfg}: expected a value >= 1, got 0"),
        ("gamma: 1.5", "'gamma' in {cfg}: expected a value <= 1.0, got 1.5"),
        ("smoothing_time: .nan", "'smoothing_time' in {cfg}: expected a finite number, got nan"),
        ("disc_batch_size: 301", "'disc_batch_size' in {cfg}: expected an even number, got 301"),
        ("disc_sequence_length: 0", "'disc_sequence_length' in {cfg}: expected a value >= 1, got 0"),
        ("data: {a: 1}", "'data' in {cfg}: expected a string or null, got {{'a': 1}}"),
        # a list is a list of sources (a recipe's form), each a path or a mapping with 'path'
        ("data: [a, 1]", "'data' in {cfg}: expected a source (a path or a mapping with 'path'), got 1"),
        ("iterations: [", "cannot be parsed"),
    ],
)
def test_config_file_values_are_checked_like_flags(line, message, tmp_path, capsys):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(line + "\n")
    assert main(["train", "--config", str(cfg), "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message.format(cfg=cfg) in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_disc_sequence_length_trains_a_discriminator_of_windows_that_the_zip_keeps(tiny, tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--config", str(tiny), "--iterations", "1", "--disc-sequence-length", "3", "--verbose", "1"]
    assert main([*argv, "--output", str(run)]) == 0
    assert "discriminator epochs over windows of 3 pairs" in capsys.readouterr().out
    model = PSGAIL.load(run / "model.zip")
    assert model.discriminator_sequence_length == 3
    assert model.discriminator.sequence_length == 3 and model.discriminator.gru is not None
    assert json.loads((run / "config.json").read_text())["disc_sequence_length"] == 3


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_disc_window_encoder_flat_puts_the_pairs_side_by_side_and_the_zip_keeps_it(tiny, tmp_path, capsys):
    from sb3_psgail.adversarial.discriminator import WINDOW_ENCODERS
    from sb3_psgail.cli.config import WINDOW_ENCODER_NAMES

    assert WINDOW_ENCODER_NAMES == WINDOW_ENCODERS  # the CLI's copy, kept without importing torch
    run = tmp_path / "run"
    argv = ["train", "--config", str(tiny), "--iterations", "1", "--disc-sequence-length", "3", "--verbose", "1"]
    assert main([*argv, "--disc-window-encoder", "flat", "--output", str(run)]) == 0
    assert "over windows of 3 pairs side by side" in capsys.readouterr().out
    model = PSGAIL.load(run / "model.zip")
    assert model.discriminator.window_encoder == "flat" and model.discriminator.gru is None
    assert model.discriminator.net[0].in_features == 3 * model.discriminator.input_dim
    assert json.loads((run / "config.json").read_text())["disc_window_encoder"] == "flat"
    assert main(["train", "--config", str(tiny), "--disc-window-encoder", "flat", "--output", str(tmp_path / "one")]) == 2
    assert "--disc-window-encoder flat needs --disc-sequence-length > 1 (got 1)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # argparse's own refusal of a choice
        main([*argv, "--disc-window-encoder", "lstm", "--output", str(tmp_path / "bad")])
    assert stop.value.code == 2 and "invalid choice: 'lstm'" in capsys.readouterr().err


def test_a_quoted_number_converts_as_on_the_command_line(tmp_path):
    from sb3_psgail.cli.config import TrainArgs, build_args
    from sb3_psgail.cli.main import build_parser

    cfg = tmp_path / "run.toml"
    cfg.write_text('iterations = "2"\ngamma = 1\n')
    args = build_args(TrainArgs, build_parser().parse_args(["train", "--config", str(cfg)]))
    assert (args.iterations, args.gamma) == (2, 1.0) and isinstance(args.gamma, float)


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--iterations", "0"],
        ["train", "--iterations", "-3"],
        ["train", "--n-slots", "0"],
        ["train", "--n-steps", "-1"],
        ["train", "--gamma", "1.5"],
        ["train", "--target-kl", "0"],
        ["train", "--smoothing-time", "nan"],
        ["train", "--checkpoint-every", "-1"],
        ["evaluate", "--n-rollouts", "0"],
        ["evaluate", "--horizon", "-5"],
        ["render", "--fps", "0"],
    ],
)
def test_non_positive_counts_and_out_of_range_flags_are_rejected(argv, tmp_path, capsys):
    assert main([*argv, "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and argv[1] in err and "expected" in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_data_path_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path / "nonexistent"), "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sb3-psgail train: error: {tmp_path / 'nonexistent'}: no such file or folder"
