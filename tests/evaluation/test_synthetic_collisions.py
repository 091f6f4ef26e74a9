"""``benchmarks/realism/synthetic_collisions.py``: what it reports of a driver standing or creeping in a queue, since
its table is read as the learned drivers moving off behind a stopped leader where the recorded drivers do not."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _queue(sim_accel: list[float], speed: float, gap: float, colliding: bool = False) -> pd.DataFrame:
    """One vehicle over len(sim_accel) steps at ``speed``, ``gap`` behind its leader; the log stands still, 2 m behind."""
    n = len(sim_accel)
    return pd.DataFrame(
        {
            "rollout": 0,
            "vehicle_id": 7,
            "step": np.arange(n),
            "speed": speed,
            "gap_to_leader": gap,
            "is_colliding": colliding,
            "accel": sim_accel,
            "logged_speed": 0.0,
            "logged_gap_to_leader": 2.0,
            "logged_accel": 0.0,
        }
    )


def test_moving_off_behind_a_close_leader_is_counted_against_the_log_standing_still(benchmark_script):
    sc = benchmark_script("synthetic_collisions")
    got = sc.queue_behaviour(_queue([0.0, 0.5, 0.5, 0.1, 0.0], speed=0.2, gap=3.0))
    band = got["0-0.5"]
    # the next step's acceleration of steps 0-3 (step 4 has none): 0.5, 0.5, 0.1, 0.0
    assert band["steps"] == 4 and band["share_accelerating"] == 0.5
    assert band["next_accel_mean"] == np.mean([0.5, 0.5, 0.1, 0.0])
    assert (band["logged_steps"], band["logged_share_accelerating"]) == (4, 0.0)
    assert got["0.5-2"]["steps"] == 0 and np.isnan(got["0.5-2"]["next_accel_mean"])
    assert sc.queue_behaviour(_queue([0.5] * 3, speed=-0.1, gap=3.0))["below 0"]["steps"] == 2  # rolling back


def test_far_behind_or_already_colliding_is_not_in_a_queue(benchmark_script):
    sc = benchmark_script("synthetic_collisions")
    assert sc.queue_behaviour(_queue([0.5] * 4, speed=0.2, gap=sc.QUEUE_GAP + 1.0))["0-0.5"]["steps"] == 0
    assert sc.queue_behaviour(_queue([0.5] * 4, speed=0.2, gap=1.0, colliding=True))["0-0.5"]["steps"] == 0


def test_merge_zone_splits_the_colliding_steps_by_position_along_the_road(benchmark_script):
    sc = benchmark_script("synthetic_collisions")
    x = np.array([100.0, 520.0, 600.0, 749.0, 750.0, 1200.0])
    df = pd.DataFrame({"x": x, "is_colliding": [False, True, True, False, True, False]})
    zone = sc.merge_zone(df, ramp_start=600.0, ramp_end=750.0)
    assert (zone["from_m"], zone["to_m"]) == (500.0, 750.0)
    assert zone["share_of_steps"] == 0.5  # 520, 600 and 749 m; 750 m is past the ramp's end
    assert zone["collision_rate_inside"] == 2 / 3 and zone["collision_rate_outside"] == 1 / 3
    assert zone["share_of_colliding_steps_inside"] == 2 / 3
