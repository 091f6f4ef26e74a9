"""The signed lateral error: left of the log is positive whatever the heading, and a mirror image flips its sign."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.data import load_scenes
from sb3_psgail.data.augment import mirror_scene
from sb3_psgail.evaluation import BASELINES, evaluate
from sb3_psgail.sim.simulator import Simulator

US101 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"


def test_left_of_the_log_is_positive_at_any_heading(benchmark_script) -> None:
    drift = benchmark_script("lateral_drift")
    heading = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2, np.pi / 4])
    left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)  # unit vectors to the left of each heading
    forward = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    offset = 0.7 * left + 3.0 * forward  # 0.7 m to the left and 3 m ahead of the log
    df = pd.DataFrame(
        {"x": 10 + offset[:, 0], "y": -5 + offset[:, 1], "logged_x": 10.0, "logged_y": -5.0, "logged_heading": heading}
    )
    np.testing.assert_allclose(drift.signed_lateral_error(df), 0.7, atol=1e-12)


@pytest.mark.skipif(not US101.is_dir(), reason="needs ../shared/data (real US-101 scenes)")
def test_mirror_image_drifts_the_other_way(benchmark_script) -> None:
    """Constant velocity keeps each vehicle's heading: on a mirrored recording every vehicle leaves its log by the
    same distance to the other side, and the per-second signed means change sign."""
    drift = benchmark_script("lateral_drift")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = next(iter(load_scenes(str(US101 / "USA_US101-10_1_T-1.xml"))))
    cv = BASELINES["constant_velocity"]()
    runs = [
        evaluate(cv, None, n_controlled="all", n_rollouts=3, horizon=40, seed=0, simulator=Simulator([s]))
        for s in (scene, mirror_scene(scene))
    ]
    lat, lat_m = (drift.signed_lateral_error(df) for df in runs)
    assert np.abs(lat).max() > 0.5  # the log curves away from a straight line: there is a drift to mirror
    np.testing.assert_allclose(lat_m, -lat, atol=1e-6)
    d, d_m = drift.drift(runs[0]), drift.drift(runs[1])
    np.testing.assert_allclose(d_m["signed_m"], -np.asarray(d["signed_m"]), atol=1e-6)
    assert d_m["abs_m"] == pytest.approx(d["abs_m"])
