"""``benchmarks/realism/held_out_margins.py``: its pooled metrics are the library's metrics, a bootstrap weight counts a
recording that many times, and each target compares seed means in the stated direction, since its hold rates are read
as how firmly the committed models meet the issue's targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.data import load_scenes
from sb3_psgail.evaluation import BASELINES, evaluate, rmse_by_horizon
from sb3_psgail.sim.simulator import Simulator

PAIRS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_i80_pairs"
HORIZON = 100


@pytest.fixture(scope="module")
def rollouts(benchmark_script) -> tuple[pd.DataFrame, object]:
    hom = benchmark_script("held_out_margins")
    files = sorted(PAIRS.glob("*.txt"))[:2]
    if len(files) < 2:
        pytest.skip(f"no I-80 pairs under {PAIRS}")
    sim = Simulator([s for f in files for s in load_scenes(str(f))])
    specs = hom.lh.i80_instances(sim, HORIZON, every_s=5.0)
    df = evaluate(BASELINES["constant_velocity"](), None, instances=specs, horizon=HORIZON, simulator=sim)
    return df, hom


def test_unit_weights_give_the_library_metrics(rollouts):
    df, hom = rollouts
    stats = hom.per_recording(df, HORIZON)
    assert len(stats) == 2 and df.groupby("rollout").ngroups > 2  # several starts per pair, pooled per pair
    got = hom.metrics(stats, np.ones(len(stats)))
    lib = rmse_by_horizon(df, [HORIZON / 10])
    assert got["rmse_pos"] == pytest.approx(float(lib["rmse_position"].iloc[0]), rel=1e-6)
    assert got["rmse_speed"] == pytest.approx(float(lib["rmse_speed"].iloc[0]), rel=1e-6)
    assert got["collision"] == pytest.approx(float(df["is_colliding"].mean()))
    assert got["offroad"] == pytest.approx(float(df["is_offroad"].mean()))
    marked = df.assign(is_offroad=np.arange(len(df)) % 7 == 0, hard_brake=np.arange(len(df)) % 5 == 0)
    got = hom.metrics(hom.per_recording(marked, HORIZON), np.ones(len(stats)))
    assert (got["offroad"], got["hard_brake"]) == pytest.approx((marked["is_offroad"].mean(), marked["hard_brake"].mean()))


def test_a_weight_of_two_counts_a_recording_twice(rollouts):
    df, hom = rollouts
    stats = hom.per_recording(df, HORIZON)
    first = df[df["scene_id"] == stats.index[0]].assign(rollout=lambda d: d["rollout"] + 10_000)
    doubled = hom.metrics(hom.per_recording(pd.concat([df, first]), HORIZON), np.ones(len(stats)))
    assert hom.metrics(stats, np.array([2.0, 1.0])) == pytest.approx(doubled)
    only_second = hom.metrics(hom.per_recording(df[df["scene_id"] == stats.index[1]], HORIZON), np.ones(1))
    assert hom.metrics(stats, np.array([0.0, 1.0])) == pytest.approx(only_second)


def _draw(psgail: list[float], gail: list[float], rail: list[float], cv: float) -> dict:
    def row(rmse: float, collision: float) -> dict[str, float]:
        return {
            "rmse_pos": rmse,
            "rmse_speed": 1.0,
            "collision": collision,
            "offroad": 0.0,
            "hard_brake": 0.0,
            "hard_accel": 0.0,
        }

    road = {
        **{f"psgail_seed{k}": row(v, v / 1000) for k, v in enumerate(psgail)},
        **{f"gail_seed{k}": row(v, v / 1000) for k, v in enumerate(gail)},
        **{f"rail_seed{k}": row(v, v / 1000) for k, v in enumerate(rail)},
        "constant_velocity": row(cv, 0.04),
    }
    return {"i80": road, "us101": road, "synthetic": road}


def test_targets_compare_seed_means_in_the_stated_direction(benchmark_script):
    hom = benchmark_script("held_out_margins")
    # PS-GAIL's seed mean (5) ties GAIL's exactly and beats constant velocity; RAIL's mean (4) is lower
    got = hom.targets(_draw([4.0, 5.0, 6.0], [5.0, 5.0, 5.0], [4.0, 4.0, 4.0], cv=6.0))
    assert got["i80: PS-GAIL <= GAIL at 20 s"] and got["us101: PS-GAIL < constant velocity at 5 s"]
    assert not got["us101: PS-GAIL collision rate <= the trained RAIL's"]
    assert got["us101: PS-GAIL collision rate below RAIL's published 0.031"]
    assert got["synthetic: PS-GAIL <= GAIL at 20 s"] and not got["synthetic: PS-GAIL collision rate <= the trained RAIL's"]
    got = hom.targets(_draw([4.0, 5.0, 6.1], [5.0, 5.0, 5.0], [6.0, 6.0, 6.0], cv=5.0))
    assert not got["i80: PS-GAIL <= GAIL at 20 s"] and not got["us101: PS-GAIL < constant velocity at 5 s"]
    assert got["us101: PS-GAIL collision rate <= the trained RAIL's"]
    assert not got["synthetic: PS-GAIL <= GAIL at 20 s"] and got["synthetic: PS-GAIL offroad rate <= the trained RAIL's"]
    without = {road: v for road, v in _draw([5.0], [5.0], [5.0], cv=6.0).items() if road != "synthetic"}
    assert not any(name.startswith("synthetic") for name in hom.targets(without))  # no synthetic roads, no targets
