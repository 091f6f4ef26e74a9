"""``benchmarks/realism/us101_collision_events.py``: what it counts as one collision event and as a rear-end, since its
tables are read as the number of conflicts behind a collision rate."""

from __future__ import annotations

import pandas as pd


def _rows(hits: list[tuple[int, int, int, int]], gaps: dict[tuple[int, int, int], float] | None = None) -> pd.DataFrame:
    """(rollout, start_frame, vehicle, first colliding step) -> rows of steps 0..49, colliding from that step on."""
    rows = []
    for rollout, start, vehicle, first in hits:
        for step in range(50):
            gap = (gaps or {}).get((rollout, vehicle, step), 30.0)
            rows.append(
                {
                    "scene_id": "s",
                    "rollout": rollout,
                    "start_frame": start,
                    "vehicle_id": vehicle,
                    "step": step,
                    "is_colliding": step >= first,
                    "gap_to_leader": gap,
                    "lane_offset": 0.5,
                    "logged_lane_offset": 0.0,
                }
            )
    return pd.DataFrame(rows)


def test_one_conflict_seen_from_neighbouring_starts_is_one_event(benchmark_script):
    ce = benchmark_script("us101_collision_events")
    # vehicle 7 starts colliding at recording frame 40 in two windows, and again at frame 57 (a new conflict, more than
    # MERGE_FRAMES later); vehicle 8 once
    df = _rows([(0, 10, 7, 30), (1, 11, 7, 29), (2, 12, 7, 45), (0, 10, 8, 30)])
    ev = ce.events(df)
    assert sorted(zip(ev["vehicle_id"], ev["onset_frame"], ev["windows"], strict=True)) == [(7, 40, 2), (7, 57, 1), (8, 40, 1)]
    got = ce.measure(df)
    assert (got["events"], got["windows"], got["windows_with_collision"]) == (3, 3, 3)


def test_a_collision_that_starts_close_behind_the_leader_is_a_rear_end(benchmark_script):
    ce = benchmark_script("us101_collision_events")
    df = _rows([(0, 10, 7, 30), (0, 10, 8, 20)], gaps={(0, 7, 29): 0.5})
    kinds = ce.onset_kinds(df)
    assert (kinds["onsets"], kinds["into_leader"], kinds["other"], kinds["at_start"]) == (2, 1, 1, 0)
    assert sorted(kinds["steps"]) == [20, 30] and kinds["lane_offset_errors_m"] == [0.5, 0.5]
    assert ce.onset_kinds(_rows([(0, 10, 7, 0)]))["at_start"] == 1  # no step before it to judge by
    assert ce.onset_kinds(_rows([(0, 10, 7, 50)]))["onsets"] == 0


def test_a_jump_of_the_lane_offset_is_a_lane_change_and_in_lane_error_leaves_changers_out(benchmark_script):
    ce = benchmark_script("us101_collision_events")
    df = _rows([(0, 10, 7, 30), (0, 10, 8, 60), (0, 10, 9, 60)])
    log_changes = (df["vehicle_id"] == 8) & (df["step"] >= 25)  # vehicle 8's log crosses into the next lane
    df.loc[log_changes, "logged_lane_offset"] = -3.4
    df.loc[(df["vehicle_id"] == 7) & (df["step"] >= 40), "lane_offset"] = -2.9  # vehicle 7 changes lanes in the sim
    lanes = ce.lane_changes(df)
    assert lanes["log"].to_dict() == {(0, 7): False, (0, 8): True, (0, 9): False}
    assert lanes["sim"].to_dict() == {(0, 7): True, (0, 8): False, (0, 9): False}
    rec = ce.lane_record(lanes)
    # only vehicle 9 keeps its lane in both: its error at the last step is 0.5 m
    assert (rec["vehicle_windows"], rec["log_lane_changes"], rec["sim_lane_changes"], rec["in_lane_windows"]) == (3, 1, 1, 1)
    assert rec["in_lane_lateral_sq_sum"] == 0.25
    kinds = ce.onset_kinds(df)  # vehicle 7 collides, and changes lanes in the simulation only
    assert (kinds["onsets"], kinds["log_lane_change"], kinds["sim_lane_change"]) == (1, 0, 1)
