"""Format detection, ``load_scenes`` on files and folders, and the preprocessed-scene cache."""

from __future__ import annotations

import functools
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sb3_psgail.testing.scenes import write_random_ngsim_txt as write_ngsim
from sb3_psgail.data import cache, ngsim
from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.data.loading import detect_format, load_scenes
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.datatypes.roadway import Lane, Roadway

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
COMMONROAD = DATA / "ngsim_us101_commonroad"
PEACHTREE = DATA / "ngsim_raw_format" / "NGSIM_peachtree_5000rows.csv"
MINI_XML = '<?xml version="1.0" encoding="UTF-8"?>\n<commonRoad commonRoadVersion="2020a" benchmarkID="X"></commonRoad>\n'


def assert_scenes_equal(a: list[Scene], b: list[Scene]) -> None:
    assert len(a) == len(b)
    for s, t in zip(a, b, strict=True):
        assert (s.scene_id, s.dt, s.first_frame, s.source) == (t.scene_id, t.dt, t.first_frame, t.source)
        assert s.meta == t.meta
        for name in ("vehicle_ids", "length", "width", "x", "y", "heading", "speed", "present"):
            u, v = getattr(s, name), getattr(t, name)
            assert u.dtype == v.dtype, name
            np.testing.assert_array_equal(u, v, err_msg=name)
        assert s.roadway.name == t.roadway.name and s.roadway.num_lanes == t.roadway.num_lanes
        for p, q in zip(s.roadway.lanes, t.roadway.lanes, strict=True):
            assert (p.left, p.right, p.lane_id) == (q.left, q.right, q.lane_id)
            np.testing.assert_array_equal(p.centerline, q.centerline)
            np.testing.assert_array_equal(p.width, q.width)


def tiny_scene(path) -> Scene:
    road = Roadway((Lane(np.array([[0.0, 0.0], [50.0, 0.0]]), 3.6),), name="fake")
    one = np.ones((1, 2))
    return Scene("fake", 0.1, road, np.array([1]), np.array([4.0]), np.array([2.0]), one, one, one, one, one > 0, 0, str(path))


# ----------------------------------------------------------------------------------------------------------------
# detection
def test_detect_format_by_content(tmp_path):
    write_ngsim(tmp_path / "trajectories.txt")
    write_ngsim(tmp_path / "ngsim_named.xml")  # content wins over the extension
    (tmp_path / "scenario.txt").write_text(MINI_XML)
    (tmp_path / "map.xml").write_text('<?xml version="1.0"?>\n<osm version="0.6"></osm>\n')
    (tmp_path / "broken.xml").write_text("<commonRoad")
    (tmp_path / "notes.txt").write_text("hello world\n")
    (tmp_path / "empty.txt").write_text("")
    (tmp_path / "sub").mkdir()
    pd.DataFrame({"Vehicle_ID": [1], "Frame_ID": [1], "Local_X": [0.0], "Local_Y": [0.0]}).to_csv(tmp_path / "p.csv")
    found = {p.name: detect_format(p) for p in tmp_path.iterdir()}
    assert found == {
        "trajectories.txt": "ngsim",
        "ngsim_named.xml": "ngsim",
        "scenario.txt": "commonroad",
        "map.xml": None,
        "broken.xml": None,
        "notes.txt": None,
        "empty.txt": None,
        "sub": None,
        "p.csv": "ngsim",
    }


def test_detect_shared_data():
    if not COMMONROAD.is_dir() or not PEACHTREE.is_file():
        pytest.skip(f"shared data not present under {DATA}")
    assert detect_format(next(iter(sorted(COMMONROAD.glob("*.xml"))))) == "commonroad"
    assert detect_format(PEACHTREE) == "ngsim"
    assert detect_format(DATA / "README.md") is None


# ----------------------------------------------------------------------------------------------------------------
# load_scenes
def test_load_scenes_file_is_load_ngsim(tmp_path):
    path = write_ngsim(tmp_path / "a.txt")
    assert_scenes_equal(
        load_scenes(path, cache_dir=None, max_frames_per_scene=20), ngsim.load_ngsim(path, max_frames_per_scene=20)
    )


def test_folder_sorted_and_unknown_entries_reported(tmp_path):
    write_ngsim(tmp_path / "b.txt", seed=1)
    write_ngsim(tmp_path / "a.txt", seed=2)
    (tmp_path / "README.md").write_text("# notes\n")
    (tmp_path / "extra").mkdir()
    with pytest.raises(DataError, match=r"2 entries are not a recognised recording: README\.md, extra/"):
        load_scenes(tmp_path, cache_dir=None)
    with pytest.warns(UserWarning, match=r"skipped 2 unrecognised entries: README\.md, extra"):
        scenes = load_scenes(tmp_path, cache_dir=None, ignore_unknown=True)
    assert [s.scene_id for s in scenes] == ["a", "b"]
    with pytest.raises(DataError, match=r"README\.md: not a recognised recording"):
        load_scenes(tmp_path / "README.md", cache_dir=None)
    with pytest.raises(DataError, match=r"nothing\.txt: no such file or folder"):
        load_scenes(tmp_path / "nothing.txt")


def test_unknown_options_are_named(tmp_path, monkeypatch):
    path = write_ngsim(tmp_path / "a.txt")
    with pytest.raises(TypeError, match=r"'smoothing', 'windows' do not apply to ngsim file .*a\.txt"):
        load_scenes(path, cache_dir=None, smoothing=0.5, windows=3)
    from sb3_psgail.data import commonroad  # an import error fails the test

    calls = []

    def fake(p, smoothing_time=0.5):
        calls.append((Path(p).name, smoothing_time))
        return tiny_scene(p)

    monkeypatch.setattr(commonroad, "load_commonroad", fake)
    (tmp_path / "s.xml").write_text(MINI_XML)
    with pytest.raises(TypeError, match=r"'geometry' do not apply to commonroad file .*s\.xml.*takes: smoothing_time"):
        load_scenes(tmp_path / "s.xml", cache_dir=None, geometry="x.txt")
    (scene,) = load_scenes(tmp_path / "s.xml", cache_dir=None, smoothing_time=0.2)
    assert scene.scene_id == "fake" and calls == [("s.xml", 0.2)]
    # a mixed folder: each file goes to its own loader, options checked for all before loading any
    scenes = load_scenes(tmp_path, cache_dir=None, smoothing_time=0.3)
    assert [s.scene_id for s in scenes] == ["a", "fake"] and calls[-1] == ("s.xml", 0.3)
    calls.clear()
    with pytest.raises(TypeError, match="'max_frames_per_scene' do not apply to commonroad"):
        load_scenes(tmp_path, cache_dir=None, max_frames_per_scene=10)
    assert calls == []


def test_load_real_commonroad_scene():
    """``load_scenes`` sends a .xml to the CommonRoad loader: the same scene as ``load_commonroad``, every obstacle."""
    if not COMMONROAD.is_dir():
        pytest.skip(f"shared data not present under {COMMONROAD}")
    from sb3_psgail.data.commonroad import load_commonroad  # an import error fails the test (it used to skip it)

    path = COMMONROAD / "USA_US101-1_1_T-1.xml"
    (scene,) = load_scenes(path, cache_dir=None)
    assert_scenes_equal([scene], [load_commonroad(path)])
    root = ET.parse(path).getroot()
    assert scene.num_vehicles == len(root.findall("dynamicObstacle")) and scene.scene_id == root.get("benchmarkID")
    assert scene.dt == pytest.approx(float(root.get("timeStepSize")))


# ----------------------------------------------------------------------------------------------------------------
# cache
@pytest.fixture
def count_ngsim_loads(monkeypatch):
    calls = []
    real = ngsim.load_ngsim

    @functools.wraps(real)  # keeps the signature that load_scenes checks options against
    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(ngsim, "load_ngsim", counted)
    return calls


def test_cache_hit_is_exact_and_rebuilds_nothing(tmp_path, count_ngsim_loads):
    """A hit returns the same scenes without parsing the file or rewriting the cache.

    Its timings: ``benchmarks/speed/data_loading.py``.
    """
    path = write_ngsim(tmp_path / "big.txt", n_vehicles=60, frames=200)
    store = tmp_path / "cache"
    first = load_scenes(path, cache_dir=store, max_frames_per_scene=300)
    assert len(count_ngsim_loads) == 1 and len(first) > 1
    assert sorted(p.suffix for p in store.iterdir()) == [".json", ".npz"]  # no temporaries left
    written = {p.name: p.stat().st_mtime_ns for p in store.iterdir()}
    second = load_scenes(path, cache_dir=store, max_frames_per_scene=300)
    assert len(count_ngsim_loads) == 1  # served from the cache
    assert {p.name: p.stat().st_mtime_ns for p in store.iterdir()} == written  # and the cache was not rebuilt
    assert_scenes_equal(first, second)
    assert all(s.roadway is second[0].roadway for s in second)  # windows still share one roadway


def test_cache_misses_on_changes(tmp_path, count_ngsim_loads):
    path = write_ngsim(tmp_path / "a.txt")
    store = tmp_path / "cache"
    load_scenes(path, cache_dir=store)
    load_scenes(path, cache_dir=store, smoothing_time=0.5)  # the default, spelled out: same entry
    assert len(count_ngsim_loads) == 1
    load_scenes(path, cache_dir=store, smoothing_time=0.3)
    assert len(count_ngsim_loads) == 2
    write_ngsim(path, seed=5)
    changed = load_scenes(path, cache_dir=store)
    assert len(count_ngsim_loads) == 3
    assert_scenes_equal(changed, load_scenes(path, cache_dir=None))
    road = Roadway((Lane(np.array([[0.0, 0.0], [200.0, 0.0]]), 3.7),), name="r")
    other = Roadway((Lane(np.array([[0.0, 0.0], [200.0, 0.0]]), 3.8),), name="r")
    assert cache.roadway_digest(road) != cache.roadway_digest(other)


def test_damaged_entry_is_rebuilt(tmp_path, count_ngsim_loads):
    path = write_ngsim(tmp_path / "a.txt")
    store = tmp_path / "cache"
    first = load_scenes(path, cache_dir=store)
    (npz,) = store.glob("*.npz")
    npz.write_bytes(npz.read_bytes()[:100])
    with pytest.warns(UserWarning, match="unreadable"):
        again = load_scenes(path, cache_dir=store)
    assert len(count_ngsim_loads) == 2
    assert_scenes_equal(first, again)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert_scenes_equal(first, load_scenes(path, cache_dir=store))  # rebuilt entry is whole again
    assert len(count_ngsim_loads) == 2


def test_default_cache_dir_and_disabling(tmp_path, monkeypatch, count_ngsim_loads):
    monkeypatch.setenv(cache.CACHE_ENV_VAR, str(tmp_path / "env-cache"))
    assert cache.default_cache_dir() == tmp_path / "env-cache"
    path = write_ngsim(tmp_path / "a.txt")
    load_scenes(path)
    assert len(list((tmp_path / "env-cache").glob("*.json"))) == 1
    monkeypatch.delenv(cache.CACHE_ENV_VAR)
    assert cache.default_cache_dir() == Path("~/.cache/sb3_psgail").expanduser()
    load_scenes(path, cache_dir=None)
    assert len(count_ngsim_loads) == 2
    assert cache.clear_cache(tmp_path / "env-cache") == 2 and not list((tmp_path / "env-cache").iterdir())


def test_cache_source_follows_the_given_path(tmp_path, monkeypatch):
    write_ngsim(tmp_path / "a.txt")
    store = tmp_path / "cache"
    (absolute,) = load_scenes(tmp_path / "a.txt", cache_dir=store)
    monkeypatch.chdir(tmp_path)
    (relative,) = load_scenes("a.txt", cache_dir=store)
    assert absolute.source == str(tmp_path / "a.txt") and relative.source == "a.txt"
