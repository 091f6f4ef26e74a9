"""``sb3-psgail simulate``: an ego among traffic, rendered, with the rates printed."""

from __future__ import annotations

import pytest

from sb3_psgail.cli.main import main
from sb3_psgail.testing.scenes import write_random_ngsim_txt


@pytest.fixture
def recording(tmp_path):
    return write_random_ngsim_txt(tmp_path / "trajectories-0750am-0805am.txt", n_vehicles=12, frames=40)


def test_simulate_renders_and_prints_rates(tmp_path, recording, capsys):
    pytest.importorskip("imageio")
    out = tmp_path / "ego.gif"
    code = main(["simulate", "--traffic", "idm", "--ego", "constant_velocity", "--data", str(recording),
                 "--horizon", "15", "--episodes", "2", "--output", str(out)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    for rate in ("ego_collision_rate", "ego_rear_ended_per_episode", "traffic_hard_brake_rate"):
        assert rate in printed
    assert "wrote 15 frames" in printed and out.stat().st_size > 0


def test_simulate_bad_ego(recording, capsys):
    assert main(["simulate", "--ego", "nope.zip", "--data", str(recording), "--output", "none"]) == 2
    assert "neither one of idm, constant_velocity, replay" in capsys.readouterr().err


def test_simulate_takes_pretrained_drivers_for_the_traffic_and_the_ego(tmp_path, recording, capsys):
    code = main(["simulate", "--traffic", "us101-i80-psgail", "--ego", "us101-psgail", "--data", str(recording),
                 "--horizon", "10", "--episodes", "1", "--output", "none"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "ego us101-psgail in us101-i80-psgail traffic" in printed
    assert "traffic_collision_rate" in printed


def test_simulate_bad_traffic_names_the_pretrained_drivers(recording, capsys):
    assert main(["simulate", "--traffic", "us101-nope", "--data", str(recording), "--output", "none"]) == 2
    err = capsys.readouterr().err
    assert "us101-nope" in err and "us101-i80-psgail" in err and "replay" in err
