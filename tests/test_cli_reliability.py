"""The CLI under faults users meet: an unwritable or busy --output, an unreachable Ray address, Ctrl-C during
evaluate, files that are not UTF-8, and NGSIM files whose unit only --units can tell."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from sb3_psgail.cli.config import TrainArgs
from sb3_psgail.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
PAIR = DATA / "ngsim_i80_pairs" / "trajectories-i80-pair-101-92.txt"
PEACHTREE = DATA / "ngsim_raw_format" / "NGSIM_peachtree_5000rows.csv"
FT = 0.3048


def needs(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"shared data {path} not present (tests read ../shared/data next to the repository)")


def error_line(capsys: pytest.CaptureFixture[str], argv: list[str], code: int = 2) -> str:
    """Run the CLI in-process; it must exit with ``code`` and say one line on stderr, without a traceback."""
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture
def no_loading(monkeypatch):
    """Training must stop before it loads any data: loading fails the test."""

    def loaded(*args):
        raise AssertionError("the recordings were loaded before the output folder was checked")

    monkeypatch.setattr("sb3_psgail.cli.train._load", loaded)


# ----------------------------------------------------------------------------------------------------------------
# the output folder: writable, and one run at a time
def test_unwritable_output_stops_train_before_anything_is_loaded(tmp_path, capsys, no_loading):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    err = error_line(capsys, ["train", "--output", str(blocker / "run"), "--no-tensorboard"])
    assert err.startswith(f"sb3-psgail train: error: --output {blocker / 'run'}: cannot write to {blocker / 'run'}")


def test_unwritable_tensorboard_folder_stops_train_before_anything_is_loaded(tmp_path, capsys, no_loading):
    out = tmp_path / "run"
    out.mkdir()
    (out / "tb").write_text("a file where the TensorBoard folder goes")
    err = error_line(capsys, ["train", "--output", str(out), "--tensorboard"])
    assert f"cannot write to {out / 'tb'}" in err
    # without TensorBoard logs the same folder is fine (and the run goes on to load its data)
    with pytest.raises(AssertionError, match="recordings were loaded"):
        main(["train", "--output", str(out), "--no-tensorboard"])


HOLDER = textwrap.dedent(
    """
    import sys, time
    from sb3_psgail.common.files import OutputLock
    OutputLock(sys.argv[1], command="sb3-psgail train --output first").acquire()
    print("locked", flush=True)
    time.sleep(60)
    """
)


def fake_checkpoint(out: Path) -> None:
    """What ``resume_args`` reads of a run stopped after 1 of 2 iterations (the model is never loaded here)."""
    ckpt = out / "checkpoints" / "iter_000001"
    ckpt.mkdir(parents=True)
    (ckpt / "model.zip").write_bytes(b"PK")
    (ckpt / "training_state.pkl").write_bytes(b"")
    config = dataclasses.asdict(TrainArgs(output=str(out), iterations=2, tensorboard=False))
    (ckpt / "config.json").write_text(json.dumps(config))


def test_second_run_and_resume_on_a_busy_output_are_refused_naming_the_first(tmp_path, capsys, no_loading):
    out = tmp_path / "run"
    fake_checkpoint(out)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    first = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert first.stdout is not None and first.stdout.readline().strip() == "locked"
        for argv in (
            ["train", "--output", str(out), "--no-tensorboard"],
            ["train", "--resume", str(out), "--iterations", "3"],
        ):
            err = error_line(capsys, argv)
            assert f"{out} is in use by another run: pid {first.pid} on " in err, err
            assert "(sb3-psgail train --output first)" in err
    finally:
        first.kill()
        first.wait()


def test_train_holds_the_lock_while_it_runs(tmp_path, monkeypatch):
    from sb3_psgail.common.files import OutputInUseError, OutputLock

    seen = []

    def train_locked(args, out, checkpoint):
        with pytest.raises(OutputInUseError, match=f"pid {os.getpid()}"):
            OutputLock(out).acquire()
        seen.append(out)
        return out / "model.zip"

    monkeypatch.setattr("sb3_psgail.cli.train._train_locked", train_locked)
    out = tmp_path / "run"
    assert main(["train", "--output", str(out), "--no-tensorboard"]) == 0
    assert seen == [out]
    with OutputLock(out):  # released at the end
        pass


# ----------------------------------------------------------------------------------------------------------------
# Ray
def test_unreachable_ray_address_is_one_line_naming_it(tmp_path, capsys, monkeypatch, no_loading):
    from sb3_psgail.envs.ray_env import RayConnectionError, check_ray_address

    t0 = time.monotonic()
    with pytest.raises(RayConnectionError, match=r"cannot reach the Ray cluster at 127\.0\.0\.1:1 \(.*tried for 0\.3 s"):
        check_ray_address("127.0.0.1:1", timeout_s=0.3)
    assert time.monotonic() - t0 < 3
    with pytest.raises(ValueError, match="expected 'auto' or host:port"):
        check_ray_address("127.0.0.1")
    monkeypatch.setattr("sb3_psgail.envs.ray_env.RAY_CONNECT_TIMEOUT_S", 0.3)
    argv = ["train", "--ray", "--ray-address", "127.0.0.1:1", "--output", str(tmp_path / "run"), "--no-tensorboard"]
    err = error_line(capsys, argv)
    assert err.startswith("sb3-psgail train: error: cannot reach the Ray cluster at 127.0.0.1:1")


@pytest.mark.slow
def test_unreachable_ray_address_fails_within_30_s_from_the_command_line(tmp_path):
    argv = ["train", "--ray", "--ray-address", "127.0.0.1:1", "--output", str(tmp_path / "run"), "--no-tensorboard"]
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "sb3_psgail.cli.main", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert time.monotonic() - t0 < 30
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("sb3-psgail train: error: cannot reach the Ray cluster at 127.0.0.1:1")


# ----------------------------------------------------------------------------------------------------------------
# SIGINT during evaluate
EVALUATOR = textwrap.dedent(
    """
    import sys
    from sb3_psgail.cli.main import main
    print("ready", flush=True)
    sys.exit(main(sys.argv[1:]))
    """
)


def test_sigint_during_evaluate_leaves_nothing_and_no_traceback(tmp_path):
    out = tmp_path / "eval"
    argv = ["evaluate", "--model", "cv", "--n-rollouts", "100000", "--output", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-c", EVALUATOR, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        # an ignored SIGINT is inherited across exec, and Python then installs no KeyboardInterrupt handler: the
        # child must start with the default disposition whatever the test runner's is
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    time.sleep(2.0)  # loading the traffic or evaluating: either way nothing is complete yet
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "sb3-psgail evaluate: interrupted (SIGINT) before its output was written"
    assert not out.exists()


def test_interrupted_evaluate_writes_no_folder(tmp_path, capsys, monkeypatch):
    """The same in-process: a KeyboardInterrupt while the rollouts run (there config.json was already written)."""

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("sb3_psgail.cli.evaluation_commands.compare_with_baselines", interrupted)
    monkeypatch.setattr("sb3_psgail.cli.main._load", lambda args, data=None: [])
    out = tmp_path / "eval"
    err = error_line(capsys, ["evaluate", "--model", "cv", "--output", str(out)], code=130)
    assert err == "sb3-psgail evaluate: interrupted (SIGINT) before its output was written"
    assert not out.exists()


# ----------------------------------------------------------------------------------------------------------------
# files that are not UTF-8
@pytest.mark.parametrize("suffix", [".yaml", ".toml"])
def test_config_file_that_is_not_utf8_is_named(tmp_path, capsys, suffix):
    cfg = tmp_path / f"run{suffix}"
    cfg.write_bytes(b'iterations: 3\nseed: "caf\xe9"\n' if suffix == ".yaml" else b'iterations = 3\nseed = "caf\xe9"\n')
    err = error_line(capsys, ["data", "--config", str(cfg)])
    assert err == (
        f"sb3-psgail data: error: config file {cfg} is not UTF-8 text: byte 0xe9 at line 2, byte "
        f"{11 if suffix == '.yaml' else 12} of the line (offset {24 if suffix == '.yaml' else 26}); save it as UTF-8"
    )


def test_ngsim_csv_that_is_not_utf8_is_named(tmp_path, capsys):
    needs(PEACHTREE)
    lines = PEACHTREE.read_bytes().splitlines(keepends=True)[:50]
    lines[4] = lines[4].replace(b"peachtree", b"peachtr\xe9e")  # a Latin-1 byte on line 5
    path = tmp_path / "portal.csv"
    path.write_bytes(b"".join(lines))
    err = error_line(capsys, ["data", "--data", str(path)])
    assert err.startswith(f"sb3-psgail data: error: {path}: not UTF-8 text: byte 0xe9 at line 5, byte ")


def test_geometry_file_that_is_not_utf8_is_named(tmp_path):
    from sb3_psgail.data.ngsim import read_ngsim_centerlines
    from sb3_psgail.datatypes.errors import GeometryError

    path = tmp_path / "centerlines80.txt"
    path.write_bytes(b"CENTERLINES\n1\nCENTERLINE\nlane \xe91\n")
    with pytest.raises(
        GeometryError, match=r"centerlines80\.txt: geometry file is not UTF-8 text: byte 0xe9 at line 4, byte 6"
    ):
        read_ngsim_centerlines(path)


# ----------------------------------------------------------------------------------------------------------------
# --units
def test_units_flag_reaches_the_ngsim_loader(tmp_path, capsys):
    needs(PAIR)
    from sb3_psgail.data.ngsim import TXT_COLUMNS, write_ngsim_txt

    metric = pd.read_csv(PAIR, sep=r"\s+", header=None, names=list(TXT_COLUMNS))
    for col in ("Local_X", "Local_Y", "v_Length", "v_Width", "v_Vel", "v_Acc"):
        metric[col] = metric[col] * FT
    path = write_ngsim_txt(metric, tmp_path / "metric.txt")
    err = error_line(capsys, ["data", "--data", str(path), "--units", "ft"])
    assert "is the file in metres? pass units='m' (--units m)" in err
    assert main(["data", "--data", str(path), "--units", "m"]) == 0
    assert main(["data", "--data", str(path)]) == 0  # auto
    assert "metric" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["data", "--help"])
    assert "--units {auto,ft,m}" in " ".join(capsys.readouterr().out.split())
