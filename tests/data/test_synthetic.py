"""Tests of the synthetic NGSIM-format traffic generator (sb3_psgail.data.synthetic)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.data.synthetic import (
    FT,
    NGSIM_COLUMNS,
    DriverDistribution,
    SyntheticConfig,
    TruncNormal,
    generate_ngsim_file,
    simulate_traffic,
    synthetic_roadway,
    synthetic_scenes,
    write_ngsim_txt,
)

#: 20 s horizon plus 1 s of priming history, in 10 Hz frames
WINDOW_FRAMES = 210


@pytest.fixture(scope="module")
def ramp_config() -> SyntheticConfig:
    return SyntheticConfig(on_ramp=True, duration=30.0)


@pytest.fixture(scope="module")
def ramp_df(ramp_config: SyntheticConfig) -> pd.DataFrame:
    return simulate_traffic(ramp_config)


@pytest.fixture(scope="module")
def large_run() -> tuple[SyntheticConfig, pd.DataFrame]:
    config = SyntheticConfig.large()
    return config, simulate_traffic(config)


def by_vehicle(df: pd.DataFrame) -> pd.DataFrame:
    return df.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable").reset_index(drop=True)


def max_present_throughout(df: pd.DataFrame, window: int) -> int:
    """Most vehicles present in every frame of some window of ``window`` consecutive frames."""
    span = df.groupby("Vehicle_ID").Frame_ID.agg(["min", "max"]).to_numpy()
    starts = np.arange(df.Frame_ID.min(), df.Frame_ID.max() - window + 2)
    inside = (span[:, :1] <= starts[None, :]) & (span[:, 1:] >= starts[None, :] + window - 1)  # (vehicles, starts)
    return int(inside.sum(axis=0).max()) if len(starts) else 0


# ----------------------------------------------------------------------------------------------------------------------
# determinism and file format


def test_same_seed_same_bytes_and_different_seed_differs(tmp_path: Path) -> None:
    config = SyntheticConfig.small()
    a = generate_ngsim_file(tmp_path / "a.txt", config)
    b = generate_ngsim_file(tmp_path / "b.txt", SyntheticConfig.small())
    c = generate_ngsim_file(tmp_path / "c.txt", SyntheticConfig.small(seed=1))
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    assert config.digest() == SyntheticConfig.small().digest() != SyntheticConfig.small(seed=1).digest()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt", "c.txt"]  # no temporary file left


def test_file_layout(tmp_path: Path) -> None:
    config = SyntheticConfig.small(on_ramp=True)
    path = generate_ngsim_file(tmp_path / "trajectories-test.txt", config)
    lines = path.read_text().splitlines()
    assert lines, "the recording is empty"
    fields = [line.split() for line in lines]
    assert {len(f) for f in fields} == {18}
    for i in (0, 1, 2, 3, 10, 13, 14, 15):  # integer columns are written without a decimal point
        assert all(f[i].lstrip("-").isdigit() for f in fields), NGSIM_COLUMNS[i]
    assert {len(f[3]) for f in fields} == {13}
    df = pd.DataFrame(np.array(fields, dtype=np.float64), columns=list(NGSIM_COLUMNS))
    assert not df.duplicated(["Vehicle_ID", "Frame_ID"]).any()
    assert (df.Global_Time == config.start_time_ms + 100 * (df.Frame_ID - config.first_frame)).all()
    assert df.Frame_ID.min() == config.first_frame
    assert df.Frame_ID.max() == config.first_frame + round(config.duration * 10) - 1
    # file grouped by vehicle with increasing frames, each vehicle's frames contiguous and counted in Total_Frames
    assert (np.diff(df.Frame_ID)[np.diff(df.Vehicle_ID) == 0] == 1).all()
    span = df.groupby("Vehicle_ID").Frame_ID.agg(["min", "max", "size"])
    assert (span["max"] - span["min"] + 1 == span["size"]).all()
    assert (df.Total_Frames == df.groupby("Vehicle_ID").Frame_ID.transform("size")).all()
    assert (df.Total_Frames >= 2).all()
    # Lane_ID is the lane holding Local_X (lane 1 at the left edge), in feet
    w = config.lane_width / FT
    assert (df.Lane_ID == np.floor(df.Local_X / w) + 1).all()
    assert set(df.Lane_ID) <= set(range(1, config.n_lanes + 2))
    assert (df.Global_X == df.Local_Y).all() and (df.Global_Y == -df.Local_X).all()
    assert set(df.v_Class) <= {2, 3}


def test_neighbours_and_headways(ramp_df: pd.DataFrame) -> None:
    df = ramp_df
    key = df.set_index(["Vehicle_ID", "Frame_ID"])
    led = df[df.Preceding > 0]
    lead = key.loc[list(zip(led.Preceding, led.Frame_ID, strict=True))]
    assert (lead.Lane_ID.to_numpy() == led.Lane_ID.to_numpy()).all()
    np.testing.assert_allclose(lead.Local_Y.to_numpy() - led.Local_Y.to_numpy(), led.Space_Headway.to_numpy())
    assert (led.Space_Headway > 0).all()
    moving = led.v_Vel > 0
    np.testing.assert_allclose(led.Time_Headway[moving], led.Space_Headway[moving] / led.v_Vel[moving])
    assert ((df.Preceding == 0) == (df.Space_Headway == 0)).all()
    # Following is the mirror of Preceding
    fol = df[df.Following > 0]
    assert (key.loc[list(zip(fol.Following, fol.Frame_ID, strict=True))].Preceding.to_numpy() == fol.Vehicle_ID).all()


def test_empty_road_gives_an_empty_file(tmp_path: Path) -> None:
    df = simulate_traffic(SyntheticConfig.small(inflow=0.0, initial_density=0.0))
    assert len(df) == 0 and tuple(df.columns) == NGSIM_COLUMNS
    assert write_ngsim_txt(df, tmp_path / "empty.txt").read_text() == ""


def test_position_noise_changes_positions_only() -> None:
    clean = simulate_traffic(SyntheticConfig.small())
    noisy = simulate_traffic(SyntheticConfig.small(position_noise=0.1))
    pd.testing.assert_series_equal(clean.v_Vel, noisy.v_Vel)
    err = (noisy.Local_Y - clean.Local_Y) * FT
    assert 0.08 < err.std() < 0.12


def test_write_rejects_bad_frames(tmp_path: Path) -> None:
    df = simulate_traffic(SyntheticConfig.small()).head(50)
    with pytest.raises(ValueError, match=r"missing columns.*Lane_ID"):
        write_ngsim_txt(df.drop(columns="Lane_ID"), tmp_path / "x.txt")
    bad = df.astype({"Frame_ID": np.float64})
    bad.loc[3, "Frame_ID"] = 2.5
    with pytest.raises(ValueError, match="Frame_ID must hold integers, row 3"):
        write_ngsim_txt(bad, tmp_path / "x.txt")
    bad = df.copy()
    bad.loc[4, "v_Vel"] = np.nan
    with pytest.raises(ValueError, match="v_Vel must be finite, row 4"):
        write_ngsim_txt(bad, tmp_path / "x.txt")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------------------------------
# physical plausibility


def test_no_collisions_within_a_lane(ramp_df: pd.DataFrame) -> None:
    d = ramp_df.sort_values(["Frame_ID", "Lane_ID", "Local_Y"])
    same = (np.diff(d.Frame_ID) == 0) & (np.diff(d.Lane_ID) == 0)
    # bumper gap: front of the follower to the rear of the leader (Local_Y is the front bumper)
    gap = (d.Local_Y.to_numpy()[1:] - d.v_Length.to_numpy()[1:] - d.Local_Y.to_numpy()[:-1]) * FT
    assert same.sum() > 1000
    assert gap[same].min() > 0.5


def test_speeds_and_accelerations(ramp_df: pd.DataFrame) -> None:
    v = ramp_df.v_Vel * FT
    a = ramp_df.v_Acc * FT
    assert v.between(0.0, 45.0).all()
    assert a.between(-4.0, 3.0).mean() > 0.995
    assert a.abs().max() < 9.0
    # a vehicle's v_Acc is the backward difference of its v_Vel
    d = by_vehicle(ramp_df)
    same = np.diff(d.Vehicle_ID) == 0
    np.testing.assert_allclose((np.diff(d.v_Vel) / 0.1)[same], d.v_Acc.to_numpy()[1:][same], atol=0.02)


def test_lane_changes_are_smooth(ramp_df: pd.DataFrame) -> None:
    d = by_vehicle(ramp_df)
    changers = d.groupby("Vehicle_ID").Lane_ID.nunique() > 1
    assert changers.sum() >= 10
    same = np.diff(d.Vehicle_ID) == 0
    dx = np.diff(d.Local_X.to_numpy())[same] * FT  # lateral step per frame. Units: m
    dy = np.diff(d.Local_Y.to_numpy())[same] * FT
    assert np.abs(dx).max() < 0.25  # under 2.5 m/s sideways: no teleport
    fast = dy > 0.5  # above 5 m/s
    assert np.abs(np.arctan2(dx[fast], dy[fast])).max() < 0.3
    # complete lateral manoeuvres (start and end inside the track) last about 3-4 s at speed
    moving = np.concatenate([[False], same & (np.abs(np.diff(d.Local_X.to_numpy())) > 1e-9), [False]])
    edges = np.flatnonzero(np.diff(moving.astype(np.int8)))
    starts, ends = edges[::2], edges[1::2]
    inside = d.Vehicle_ID.to_numpy()[starts - 1] == d.Vehicle_ID.to_numpy()[np.minimum(ends + 1, len(d) - 1)]
    speed = d.v_Vel.to_numpy()[starts] * FT
    runs = (ends - starts)[inside & (speed > 17.0)]
    assert len(runs) >= 5
    assert runs.min() >= 28 and np.median(runs) <= 42


def test_on_ramp_vehicles_merge_before_the_end(ramp_config: SyntheticConfig, ramp_df: pd.DataFrame) -> None:
    ramp = ramp_config.n_lanes + 1
    on_ramp = ramp_df[ramp_df.Lane_ID == ramp]
    assert len(on_ramp) > 0
    assert on_ramp.Local_Y.max() * FT <= ramp_config.ramp_end
    d = by_vehicle(ramp_df)
    same = np.diff(d.Vehicle_ID) == 0
    before, after = d.Lane_ID.to_numpy()[:-1], d.Lane_ID.to_numpy()[1:]
    merges = same & (before == ramp)
    assert ((after[merges] == ramp) | (after[merges] == ramp - 1)).all()
    assert (same & (before != ramp) & (after == ramp)).sum() == 0  # nobody moves onto the ramp
    merge_y = d.Local_Y.to_numpy()[1:][merges & (after == ramp - 1)] * FT
    assert len(merge_y) >= 3
    assert merge_y.min() >= ramp_config.ramp_start
    # every ramp vehicle that is still on the ramp at its last frame is at the end of the recording
    last = d.groupby("Vehicle_ID").tail(1)
    stuck = last[last.Lane_ID == ramp]
    assert (stuck.Frame_ID == d.Frame_ID.max()).all()


def test_large_preset_has_100_vehicles_present_through_20_s(large_run: tuple[SyntheticConfig, pd.DataFrame]) -> None:
    # how long the presets take is measured by benchmarks/speed/data_loading.py, not asserted here
    _, df = large_run
    assert max_present_throughout(df, WINDOW_FRAMES) >= 100
    assert df.groupby("Frame_ID").size().min() >= 100


def test_small_preset_has_20_vehicles() -> None:
    df = simulate_traffic(SyntheticConfig.small())
    assert df.Vehicle_ID.nunique() >= 20


# ----------------------------------------------------------------------------------------------------------------------
# configuration


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_lanes": 0}, "n_lanes must be an int in"),
        ({"n_lanes": 2.0}, "n_lanes must be an int in"),
        ({"lane_width": 1.0}, "lane_width must be in"),
        ({"road_length": -5.0}, "road_length must be finite and > 0"),
        ({"duration": 0.0}, "duration must be finite and > 0"),
        ({"warmup": -1.0}, "warmup must be finite and >= 0"),
        ({"inflow": 1.2}, r"inflow must be in \[0, 1 / min_entry_headway"),
        ({"truck_fraction": 1.5}, "truck_fraction must be in"),
        ({"on_ramp": True, "ramp_end": 700.0}, "ramp_start/ramp_end must be"),
        ({"merge_headway_factor": 0.0}, "merge_headway_factor must be in"),
        ({"substeps": 0}, "substeps must be an int"),
        ({"start_time_ms": 1_118_846_980}, "start_time_ms must be a 13-digit int"),
        ({"seed": -1}, "seed must be an int >= 0"),
        ({"car": DriverDistribution(width=TruncNormal(3.0, 0.1, 2.5, 3.7))}, r"car.width must stay below lane_width"),
        ({"truck": DriverDistribution(desired_speed=TruncNormal(0.0, 0.0, 0.0, 0.0))}, "truck.desired_speed must be > 0"),
    ],
)
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=f"SyntheticConfig.{match}"):
        SyntheticConfig(**kwargs)


def test_trunc_normal() -> None:
    with pytest.raises(ValueError, match="expected low <= mean <= high"):
        TruncNormal(5.0, 1.0, 6.0, 8.0)
    with pytest.raises(ValueError, match="std must be >= 0"):
        TruncNormal(5.0, -1.0, 4.0, 6.0)
    with pytest.raises(ValueError, match="too little to sample"):
        TruncNormal(0.0, 1.0, 0.0, 1e-6)
    x = TruncNormal(1.2, 0.3, 0.8, 2.0).sample(np.random.default_rng(0), 10_000)
    assert x.min() >= 0.8 and x.max() <= 2.0
    # known answer: the mean of a truncated normal is mu + sigma (phi(alpha) - phi(beta)) / (Phi(beta) - Phi(alpha))
    alpha, beta = (0.8 - 1.2) / 0.3, (2.0 - 1.2) / 0.3
    phi = [math.exp(-z * z / 2) / math.sqrt(2 * math.pi) for z in (alpha, beta)]
    mass = 0.5 * (math.erf(beta / math.sqrt(2)) - math.erf(alpha / math.sqrt(2)))
    assert x.mean() == pytest.approx(1.2 + 0.3 * (phi[0] - phi[1]) / mass, abs=0.01)  # 1.251
    assert (TruncNormal(4.0, 0.0, 4.0, 4.0).sample(np.random.default_rng(0), 3) == 4.0).all()


def test_presets_accept_overrides() -> None:
    assert SyntheticConfig.small(seed=7).seed == 7
    large = SyntheticConfig.large(duration=30.0)
    assert large.on_ramp and large.duration == 30.0
    assert dataclasses.replace(large, seed=2).digest() != large.digest()


# ----------------------------------------------------------------------------------------------------------------------
# geometry and loading


def test_synthetic_roadway_matches_the_lanes() -> None:
    config = SyntheticConfig.small(on_ramp=True)
    roadway = synthetic_roadway(config)
    assert roadway.num_lanes == config.n_lanes + 1
    assert roadway.lanes[-1].length == pytest.approx(config.ramp_end)
    df = simulate_traffic(config)
    centred = np.isclose((df.Local_X * FT) % config.lane_width, config.lane_width / 2)
    rows = df[centred & (df.Local_Y * FT > 1.0) & (df.Local_Y * FT < config.road_length - 1.0)]
    f = roadway.project(rows.Local_Y.to_numpy() * FT, -rows.Local_X.to_numpy() * FT)
    np.testing.assert_allclose(f.t, 0.0, atol=1e-4)
    assert (f.lane == rows.Lane_ID.to_numpy() - 1).all()


def test_round_trip_through_the_ngsim_loader(tmp_path: Path) -> None:
    config = SyntheticConfig.small()
    df = simulate_traffic(config)
    scenes = synthetic_scenes(config, cache_dir=tmp_path, loader_kwargs={"smoothing_time": 0.0})
    (path,) = tmp_path.iterdir()
    assert path.name == f"trajectories-synthetic-{config.digest()}.txt"
    assert len(scenes) == 1
    scene = scenes[0].validate()
    assert scene.num_vehicles == df.Vehicle_ID.nunique()
    assert scene.num_frames == round(config.duration * 10)
    assert scene.present.sum() == len(df)
    ids = scene.vehicle_ids
    assert set(ids) == set(df.Vehicle_ID)
    # unsmoothed, the scene holds the centres: the front moved back by half a length
    row = by_vehicle(df).groupby("Vehicle_ID").head(1).set_index("Vehicle_ID").loc[ids]
    first, _ = scene.present_span()
    x0 = scene.x[np.arange(len(ids)), first]
    np.testing.assert_allclose(x0, (row.Local_Y - row.v_Length / 2).to_numpy() * FT, atol=0.05)
    np.testing.assert_allclose(scene.length, row.v_Length.to_numpy() * FT, atol=2e-3)  # written to 0.01 ft
    # cached: a second call reads the same file again
    mtime = path.stat().st_mtime_ns
    again = synthetic_scenes(config, cache_dir=tmp_path, loader_kwargs={"smoothing_time": 0.0})
    assert path.stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(again[0].x, scene.x)
    # overrides make another file; without cache_dir nothing is kept
    unsmoothed = {"smoothing_time": 0.0}
    synthetic_scenes(config, cache_dir=tmp_path, loader_kwargs=unsmoothed, seed=3)
    assert len(list(tmp_path.iterdir())) == 2
    assert len(synthetic_scenes(SyntheticConfig.small(duration=5.0), loader_kwargs=unsmoothed)) == 1


@pytest.mark.slow
def test_large_preset_scene_has_100_agents_through_20_s() -> None:
    (scene,) = synthetic_scenes(SyntheticConfig.large())
    p = scene.present.astype(np.int64)
    run = np.cumsum(p, axis=1)
    window = run[:, WINDOW_FRAMES - 1 :] - np.concatenate([np.zeros((len(p), 1), np.int64), run[:, :-WINDOW_FRAMES]], axis=1)
    assert (window == WINDOW_FRAMES).sum(axis=0).max() >= 100
