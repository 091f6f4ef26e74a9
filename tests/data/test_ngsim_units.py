"""NGSIM units decided per vehicle by v_Class: trucks, motorcycles and a single metric vehicle in a file in feet.

The files are real NGSIM rows (an I-80 leader-follower pair, the Peachtree portal CSV) with the vehicle sizes and
classes of the case under test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.data.ngsim import TXT_COLUMNS, load_ngsim, write_ngsim_txt
from sb3_psgail.datatypes.errors import ColumnError

FT = 0.3048
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
PAIR = DATA / "ngsim_i80_pairs" / "trajectories-i80-pair-101-92.txt"
PEACHTREE = DATA / "ngsim_raw_format" / "NGSIM_peachtree_5000rows.csv"


def needs(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"shared data {path} not present (tests read ../shared/data next to the repository)")


def real_pair() -> pd.DataFrame:
    """The I-80 pair 101-92 as published: follower 101, leader 92, both autos (v_Class 2), in feet."""
    needs(PAIR)
    return pd.read_csv(PAIR, sep=r"\s+", header=None, names=list(TXT_COLUMNS))


def with_sizes(df: pd.DataFrame, sizes: dict[int, tuple[float, float, int]]) -> pd.DataFrame:
    """The rows with each listed vehicle's (v_Length, v_Width, v_Class) replaced."""
    df = df.copy()
    for vid, (length, width, cls) in sizes.items():
        m = df["Vehicle_ID"] == vid
        df.loc[m, "v_Length"], df.loc[m, "v_Width"], df.loc[m, "v_Class"] = length, width, cls
    return df


def first_line_of(df: pd.DataFrame, vid: int) -> int:
    return int(np.flatnonzero(df["Vehicle_ID"].to_numpy() == vid)[0]) + 1


def test_two_truck_pair_loads_in_feet(tmp_path):
    """A leader-follower pair of two trucks (v_Length 41 ft, v_Class 3, as in the I-80 recording) was refused as a
    unit mistake in feet, and again in metres."""
    path = write_ngsim_txt(with_sizes(real_pair(), {101: (41.0, 8.5, 3), 92: (41.0, 8.5, 3)}), tmp_path / "trucks.txt")
    (scene,) = load_ngsim(path)
    assert scene.meta["units"] == "ft"
    np.testing.assert_allclose(scene.length, [41 * FT, 41 * FT])
    np.testing.assert_allclose(scene.width, [8.5 * FT, 8.5 * FT])
    (explicit,) = load_ngsim(path, units="ft")
    np.testing.assert_array_equal(explicit.x, scene.x)
    # in metres a 41 m truck is no road vehicle: refused, and the advice is the unit that fits
    with pytest.raises(ColumnError, match=r"trucks\.txt: .* is the file in feet\? pass units='ft' \(--units ft\)"):
        load_ngsim(path, units="m")


def test_motorcycles_only_file_loads_in_feet_at_their_size(tmp_path):
    """Motorcycles (7 ft by 2.5 ft) were refused in feet with the advice units='m', which loaded them 3.28 times too
    large, their speeds too."""
    df = with_sizes(real_pair(), {101: (7.0, 2.5, 1), 92: (6.5, 2.8, 1)})
    path = write_ngsim_txt(df, tmp_path / "motorcycles.txt")
    (scene,) = load_ngsim(path)
    assert scene.meta["units"] == "ft"
    np.testing.assert_allclose(scene.length, [6.5 * FT, 7.0 * FT])  # vehicles in id order: 92, 101
    np.testing.assert_allclose(scene.width, [2.8 * FT, 2.5 * FT])
    (cars,) = load_ngsim(PAIR)  # the same motion as the published pair: speeds in m/s, not ft/s read as m/s
    np.testing.assert_allclose(scene.speed[scene.present], cars.speed[cars.present], atol=0.05)
    assert np.nanmax(scene.speed) < 20.0
    with pytest.raises(ColumnError, match=r"is the file in feet\? pass units='ft'"):
        load_ngsim(path, units="m")


def test_one_metric_vehicle_in_a_feet_file_names_vehicle_and_line(tmp_path):
    """One vehicle in metres (4.66 m by 2.56 m) inside a file in feet loaded silently as a 1.4 m by 0.78 m car."""
    pair = real_pair()
    df = with_sizes(pair, {92: (15.289 * FT, 8.399 * FT, 2)})
    path = write_ngsim_txt(df, tmp_path / "mixed.txt")
    line = first_line_of(df, 92)
    pattern = (
        rf"mixed\.txt: line {line}: vehicle 92: v_Length 4\.66 ft and v_Width 2\.56 ft are 1\.42 m by 0\.78 m, not the "
        r"size of an auto \(v_Class 2\) .* in metres it would be 4\.66 m by 2\.56 m: is this vehicle in metres"
    )
    for units in ("auto", "ft"):
        with pytest.raises(ColumnError, match=pattern) as err:
            load_ngsim(path, units=units)  # type: ignore[arg-type]
        assert "units='m'" not in str(err.value)  # metres would make the other vehicle 15 m wide
    pattern = rf"line {first_line_of(df, 101)}: vehicle 101: v_Length 16\.8 m .* in feet it would be 5\.12 m by 2\.56 m"
    with pytest.raises(ColumnError, match=pattern) as err:
        load_ngsim(path, units="m")
    assert "units='ft'" not in str(err.value)


def test_a_size_implausible_in_both_units_suggests_no_setting(tmp_path):
    df = with_sizes(real_pair(), {101: (200.0, 6.0, 2)})  # 61 m in feet, 200 m in metres
    path = write_ngsim_txt(df, tmp_path / "long.txt")
    pattern = rf"long\.txt: line {first_line_of(df, 101)}: vehicle 101: v_Length 200 ft .* not the size of an auto"
    with pytest.raises(ColumnError, match=pattern) as err:
        load_ngsim(path)
    assert "units=" not in str(err.value) and "would be" not in str(err.value)


def test_metric_file_loads_as_metres_with_auto_and_is_refused_as_feet(tmp_path):
    pair = real_pair()
    metric = pair.copy()
    for col in ("Local_X", "Local_Y", "Global_X", "Global_Y", "v_Length", "v_Width", "v_Vel", "v_Acc"):
        metric[col] = metric[col] * FT
    path = write_ngsim_txt(metric, tmp_path / "metric.txt")
    (scene,) = load_ngsim(path)
    (feet,) = load_ngsim(PAIR)
    assert (scene.meta["units"], feet.meta["units"]) == ("m", "ft")
    np.testing.assert_allclose(scene.length, feet.length, atol=0.01)
    np.testing.assert_allclose(scene.x[scene.present], feet.x[feet.present], atol=0.01)
    with pytest.raises(ColumnError, match=r"is the file in metres\? pass units='m' \(--units m\)"):
        load_ngsim(path, units="ft")


@pytest.mark.filterwarnings("ignore:.*dropped")
def test_portal_csv_with_trucks_loads_and_without_v_class_metric_cars_are_ambiguous(tmp_path):
    needs(PEACHTREE)
    portal = pd.read_csv(PEACHTREE)
    assert set(portal["v_Class"]) == {2, 3} and portal["v_length"].max() > 40  # real trucks of 42.6 ft
    scenes = load_ngsim(PEACHTREE, short_tracks="drop")
    assert {s.meta["units"] for s in scenes} == {"ft"}
    cars = portal[portal["v_Class"] == 2].copy()
    for col in ("Local_X", "Local_Y", "Global_X", "Global_Y", "v_length", "v_Width", "v_Vel"):
        cars[col] = cars[col] * FT
    cars.to_csv(tmp_path / "metric.csv", index=False)
    assert {s.meta["units"] for s in load_ngsim(tmp_path / "metric.csv", short_tracks="drop")} == {"m"}
    # without v_Class a car in metres read in feet is motorcycle-sized: refused, naming both settings
    cars.drop(columns=["v_Class"]).to_csv(tmp_path / "noclass.csv", index=False)
    with pytest.raises(ColumnError, match=r"noclass\.csv: the vehicle sizes are plausible both in feet and in metres"):
        load_ngsim(tmp_path / "noclass.csv", short_tracks="drop")
    assert {s.meta["units"] for s in load_ngsim(tmp_path / "noclass.csv", units="m", short_tracks="drop")} == {"m"}


def test_bad_units_option():
    with pytest.raises(ValueError, match="units must be 'auto', 'ft' or 'm', got 'yd'"):
        load_ngsim(PAIR, units="yd")  # type: ignore[arg-type]


def test_portal_csv_with_an_empty_v_class_treats_the_vehicle_as_of_unknown_class(tmp_path):
    needs(PEACHTREE)
    portal = pd.read_csv(PEACHTREE).head(200)
    portal["v_Class"] = portal["v_Class"].astype(float)
    portal.loc[portal["Vehicle_ID"] == portal["Vehicle_ID"].iloc[0], "v_Class"] = np.nan
    portal.to_csv(tmp_path / "empty_class.csv", index=False)
    scenes = load_ngsim(tmp_path / "empty_class.csv", short_tracks="drop")
    assert {s.meta["units"] for s in scenes} == {"ft"}
    # and a size no road vehicle has is named as one of unknown class
    portal.loc[portal["Vehicle_ID"] == portal["Vehicle_ID"].iloc[0], "v_length"] = 150.0
    portal.to_csv(tmp_path / "huge.csv", index=False)
    vid = int(portal["Vehicle_ID"].iloc[0])
    with pytest.raises(
        ColumnError, match=rf"line 2: vehicle {vid}: .* not the size of a vehicle of unknown class \(no v_Class\)"
    ):
        load_ngsim(tmp_path / "huge.csv", short_tracks="drop")


def test_a_wrong_v_class_is_judged_as_a_vehicle_of_unknown_class(tmp_path):
    """The real I-80 recording labels a 5.9 ft x 5.1 ft vehicle (1.8 m x 1.55 m) a motorcycle: too wide for one in
    either unit, it is judged by the size of any road vehicle, so the file loads in feet instead of being refused."""
    path = write_ngsim_txt(with_sizes(real_pair(), {101: (5.9, 5.1, 1)}), tmp_path / "mislabelled.txt")
    (scene,) = load_ngsim(path)
    assert scene.meta["units"] == "ft"
    np.testing.assert_allclose(scene.length[scene.vehicle_ids.tolist().index(101)], 5.9 * FT)


def test_all_real_i80_pairs_load():
    """Every pair of the shared I-80 folder loads (one of them holds a wrong v_Class)."""
    needs(PAIR)
    from sb3_psgail.data import load_scenes

    with pytest.warns(UserWarning, match="README.md"):
        scenes = load_scenes(PAIR.parent, ignore_unknown=True)
    assert len(scenes) == 70
