"""Long-horizon evaluation: per-instance horizons, RMSE counts per horizon, the rates over time, the gap to the leader,
the car-following protocol, the agents sweep and their figures."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pandas as pd
import pytest

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.evaluation import (
    ConstantVelocityDriver,
    IDMDriver,
    LoggedReplayDriver,
    evaluate,
    load_results,
    plot_all,
    rmse_by_horizon,
    save_results,
    summarize,
)
from sb3_psgail.evaluation.long_horizon import (
    car_following_instances,
    car_following_summary,
    evaluate_car_following,
    find_follower,
    n_controlled_sweep,
)
from sb3_psgail.evaluation.metrics import HardAccelRateMetric, mean_rmse, rates_over_time
from sb3_psgail.evaluation.plots import plot_n_controlled_sweep, plot_rates_over_time
from sb3_psgail.evaluation.rollout import sample_instances
from sb3_psgail.sim.simulator import InstanceSpec, Simulator
from sb3_psgail.testing.scenes import make_leader_follower_scene, make_straight_road_scene

I80 = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_i80_pairs"


def pair_scene(num_frames: int = 260, gap: float = 30.0, first: int = 0, scene_id: str = "pair", follower_first: bool = False):
    return make_leader_follower_scene(num_frames, gap, 10.0, first, follower_first, scene_id)


# ----------------------------------------------------------------------------------------------------------------------
def test_gap_to_leader_is_the_bumper_gap_and_nan_without_a_leader(make_scene) -> None:
    # vehicles 0 and 1 in lane 0, 30 m apart; vehicle 2 alone in lane 1
    f = 40
    x = np.stack([100.0 + 2.0 * np.arange(f), 130.0 + 2.0 * np.arange(f), 100.0 + 2.0 * np.arange(f)])
    y = np.stack([np.zeros(f), np.zeros(f), np.full(f, 3.7)])
    scene = make_scene(x, y, speed=np.full((3, f), 20.0))
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0, 1, 2]), horizon=10)
    df = evaluate(LoggedReplayDriver(), [scene], instances=[spec], horizon=10)
    gap = df.groupby("vehicle_index")["gap_to_leader"]
    np.testing.assert_allclose(gap.min()[0], 30.0 - 4.5)
    np.testing.assert_allclose(gap.max()[0], 30.0 - 4.5)
    assert df.loc[df["vehicle_index"].isin([1, 2]), "gap_to_leader"].isna().all()
    np.testing.assert_array_equal(df["gap_to_leader"].to_numpy(), df["logged_gap_to_leader"].to_numpy())


def test_instances_of_several_horizons_count_only_at_the_steps_they_reach() -> None:
    scene = make_straight_road_scene(6, 80, rng=np.random.default_rng(0))
    sim = Simulator([scene])
    short = InstanceSpec(scene=0, start=5, controlled=np.array([0, 1]), horizon=10)
    long = InstanceSpec(scene=0, start=20, controlled=np.array([2]), horizon=30)
    df = evaluate(ConstantVelocityDriver(), simulator=sim, instances=[short, long], horizon=30)
    assert df.groupby("rollout")["step"].max().tolist() == [10, 30]  # rows only up to each instance's own horizon
    assert df["rollout"].is_monotonic_increasing
    table = rmse_by_horizon(df, [1, 2, 3])
    assert table["n_trajectories"].tolist() == [3, 1, 1]
    alone = evaluate(ConstantVelocityDriver(), simulator=sim, instances=[long], horizon=30)
    # at 2 and 3 s only the long instance counts: no zeros of the ended one pull the RMSE down
    np.testing.assert_allclose(table["rmse_position"].iloc[1:], rmse_by_horizon(alone, [2, 3])["rmse_position"])
    # NaN rows (a shorter instance padded to the longest) neither poison nor count
    pad = df[df["rollout"] == 0].copy()
    pad["step"] += 20
    pad["time_s"] = pad["step"] * 0.1
    pad[["x", "y", "speed", "lane_offset"]] = np.nan
    padded = pd.concat([df, pad], ignore_index=True)
    pd.testing.assert_frame_equal(rmse_by_horizon(padded, [1, 2, 3]), table)
    assert np.isfinite(list(mean_rmse(padded).values())).all()
    with pytest.raises(ValueError, match="horizon 31"):
        evaluate(ConstantVelocityDriver(), simulator=sim, instances=[long._replace(horizon=31)], horizon=30)


def test_min_horizon_lets_short_recordings_count_at_the_horizons_they_reach() -> None:
    scene = make_straight_road_scene(8, 120, rng=np.random.default_rng(1))
    present = scene.present.copy()
    present[:4, 60:] = False  # half of the vehicles leave after 6 s
    scene = Scene(**{**scene.__dict__, "present": present}).validate()
    sim = Simulator([scene])
    with pytest.raises(ValueError, match="no window"):
        sample_instances(sim, 6, 4, horizon=150)
    specs = sample_instances(sim, 2, 20, horizon=150, min_horizon=20, rng=np.random.default_rng(0))
    for s in specs:  # as long as the data allows: the controlled vehicles are present through the last step
        end = s.start + s.horizon
        assert scene.present[s.controlled, s.start - 2 : end + 1].all()
        assert end == scene.num_frames - 1 or not scene.present[s.controlled, end + 1].all()
    df = evaluate(ConstantVelocityDriver(), simulator=sim, n_controlled=2, n_rollouts=20, horizon=150, min_horizon=20)
    assert df.attrs["evaluation"]["min_horizon"] == 20
    counts = rmse_by_horizon(df)["n_trajectories"].to_numpy()
    assert counts[0] == 40 and (np.diff(counts) <= 0).all() and counts[-1] < 40


def test_rates_over_time_known_answer() -> None:
    steps = np.tile(np.arange(1, 21), 2)  # two trajectories of 2 s
    traj = np.repeat([0, 1], 20)
    colliding = (traj == 0) & (steps > 10)  # trajectory 0 collides through its second second
    accel = np.where(steps == 3, 4.0, 0.0)
    accel[0] = np.nan  # undefined: left out of the |accel| rate
    df = pd.DataFrame(
        {
            "rollout": traj, "sample": 0, "vehicle_index": 0, "step": steps, "time_s": steps * 0.1,
            "is_colliding": colliding, "logged_is_colliding": False, "is_offroad": False, "logged_is_offroad": False,
            "hard_brake": False, "logged_hard_brake": False, "accel": accel, "logged_accel": 0.0,
            "x": steps * 1.0 + 2.0 * traj, "logged_x": steps * 1.0, "y": 0.0, "logged_y": 0.0,
            "lane_offset": 0.5, "logged_lane_offset": 0.0, "speed": 11.0 - 2.0 * traj, "logged_speed": 10.0,
            "gap_to_leader": np.where(traj == 0, 5.0, np.nan), "logged_gap_to_leader": 8.0,
        }
    )  # fmt: skip
    df.attrs["evaluation"] = {"method": "hand"}
    t = rates_over_time(df)
    assert t["method"].tolist() == ["hand", "hand"] and t["time_s"].tolist() == [1.0, 2.0]
    assert t["n_rows"].tolist() == [20, 20] and t["n_trajectories"].tolist() == [2, 2]
    np.testing.assert_allclose(t["collision_rate"], [0.0, 0.5])
    np.testing.assert_allclose(t["expert_collision_rate"], [0.0, 0.0])
    np.testing.assert_allclose(t["hard_accel_rate"], [2 / 19, 0.0])  # two steps at 4 m/s² of the 19 defined
    np.testing.assert_allclose(t["speed_error_mean"], [0.0, 0.0])  # +1 and -1 m/s
    np.testing.assert_allclose(t["speed_error_rms"], [1.0, 1.0])
    np.testing.assert_allclose(t["position_error_rms"], [np.sqrt(2.0), np.sqrt(2.0)])
    np.testing.assert_allclose(t["lane_offset_error_rms"], [0.5, 0.5])
    np.testing.assert_allclose(t["gap_to_leader_median"], [5.0, 5.0])
    np.testing.assert_allclose(t["no_leader_frac"], [0.5, 0.5])
    assert HardAccelRateMetric().compute(df) == pytest.approx(2 / 39)
    with pytest.raises(ValueError, match="whole number"):
        rates_over_time(df, bin_s=0.25)


# ----------------------------------------------------------------------------------------------------------------------
def test_car_following_protocol_on_a_hand_pair() -> None:
    scenes = [pair_scene(first=3, scene_id="a"), pair_scene(first=0, scene_id="b", follower_first=True)]
    assert [find_follower(s) for s in scenes] == [1, 0]
    sim = Simulator(scenes)
    specs = car_following_instances(sim, horizon=200)
    assert [(s.start, s.controlled.tolist(), s.horizon) for s in specs] == [(8, [1], 200), (5, [0], 200)]
    # both keep the leader's speed: constant velocity is exact, IDM too at this gap
    df = evaluate_car_following(ConstantVelocityDriver(), simulator=sim)
    assert df.attrs["evaluation"]["protocol"]["name"] == "car_following"
    row = car_following_summary(df)
    assert set(row) == {
        "rmse_pos_5s", "rmse_pos_10s", "rmse_pos_20s", "rmse_speed_20s", "collision_rate", "offroad_rate",
        "speed_error_mean_20s", "n_pairs", "n_pairs_20s",
    }  # fmt: skip
    assert row["rmse_pos_20s"] == pytest.approx(0.0, abs=1e-9) and row["collision_rate"] == 0.0
    assert row["n_pairs"] == 2 and row["n_pairs_20s"] == 2
    np.testing.assert_allclose(df["gap_to_leader"], 30.0 - 4.5)
    # a recording too short for 20 s is named, or kept at the horizons it reaches
    short = Simulator([*scenes, pair_scene(num_frames=120, scene_id="short")])
    with pytest.raises(ValueError, match="short"):
        evaluate_car_following(IDMDriver(), simulator=short)
    df = evaluate_car_following(IDMDriver(), simulator=short, min_horizon_s=10.0)
    counts = rmse_by_horizon(df, [5, 10, 12, 20])["n_trajectories"].tolist()  # the short one lasts 11.4 s
    assert counts == [3, 3, 2, 2]
    with pytest.raises(ValueError, match="leader-follower pair"):
        find_follower(make_straight_road_scene(3, 50))
    with pytest.raises(ValueError, match="no vehicle id 5"):
        car_following_instances(sim, 200, followers=[7, 5])


def test_n_controlled_sweep_columns_and_counts() -> None:
    scene = make_straight_road_scene(12, 60, rng=np.random.default_rng(2))
    sweep = n_controlled_sweep(ConstantVelocityDriver(), [scene], [1, 4, "all"], horizon_s=3.0, n_trajectories=8)
    assert sweep["n_controlled"].tolist() == ["1", "4", "all"]
    assert sweep["n_rollouts"].tolist() == [8, 2, 8]
    assert sweep["n_trajectories"].tolist()[:2] == [8, 8]
    for col in ("rmse_position_3s", "rmse_speed_3s", "mean_rmse_position", "collision_rate", "hard_accel_rate"):
        assert col in sweep.columns and sweep[col].notna().all()


def test_over_time_in_results(tmp_path: Path) -> None:
    sim = Simulator([pair_scene(scene_id="a"), pair_scene(first=2, scene_id="b")])
    drivers = (ConstantVelocityDriver(), IDMDriver())
    results = [summarize(evaluate_car_following(d, simulator=sim, horizon_s=3.0), realism=False) for d in drivers]
    assert results[0].over_time is not None and results[0].over_time["time_s"].tolist() == [1.0, 2.0, 3.0]
    paths = save_results(results, tmp_path)
    assert "over_time" in paths and len(pd.read_csv(paths["over_time"])) == 6
    back = load_results(tmp_path)
    pd.testing.assert_frame_equal(back[1].over_time, results[1].over_time, check_dtype=False)
    assert summarize(evaluate_car_following(drivers[0], simulator=sim, horizon_s=3.0), over_time=False).over_time is None


@pytest.mark.slow
def test_figures_over_time_and_against_the_number_of_agents(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    sim = Simulator([pair_scene(scene_id="a"), pair_scene(first=2, scene_id="b")])
    drivers = (ConstantVelocityDriver(), IDMDriver())
    results = [summarize(evaluate_car_following(d, simulator=sim, horizon_s=3.0), realism=False) for d in drivers]
    assert iio.imread(plot_all(results, tmp_path)["fig2_over_time"]).ndim == 3
    png = plot_rates_over_time([r.over_time for r in results], tmp_path / "over.png")
    assert iio.imread(png).shape[0] > 100
    scene = make_straight_road_scene(12, 60, rng=np.random.default_rng(2))
    sweeps = [n_controlled_sweep(d, [scene], [1, 4], horizon_s=3.0, n_trajectories=4) for d in drivers]
    assert iio.imread(plot_n_controlled_sweep(sweeps, tmp_path / "fig3.png")).ndim == 3


@pytest.mark.skipif(not I80.is_dir(), reason=f"no I-80 pairs at {I80}")
def test_car_following_on_real_i80_pairs() -> None:
    from sb3_psgail.data import load_scenes

    with pytest.warns(UserWarning, match="README"):
        scenes = load_scenes(I80, ignore_unknown=True)[:6]
    # the file names give the follower's id first: trajectories-i80-pair-<follower>-<leader>
    named = [int(s.scene_id.split("-")[-2]) for s in scenes]
    assert [int(s.vehicle_ids[find_follower(s)]) for s in scenes] == named
    row = car_following_summary(evaluate_car_following(IDMDriver(), scenes))
    assert row["n_pairs_20s"] == 6 and row["collision_rate"] == 0.0 and np.isfinite(row["rmse_pos_20s"])
