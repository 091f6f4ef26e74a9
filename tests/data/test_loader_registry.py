"""The loaders registry: a format registered from outside the package is detected, loaded and cached by load_scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.data import load_scenes, register_loader, registered_formats, unregister_loader
from sb3_psgail.data.loading import detect_format, loader_spec
from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.datatypes.roadway import Lane, Roadway
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.testing.scenes import write_random_ngsim_txt

#: a toy format: a magic first line, then one "x speed" line per vehicle; every vehicle drives along one lane
MAGIC = b"TOYSCENE v1"
CALLS: list[tuple[str, int, float]] = []


def _is_toy(path: Path, head: bytes) -> bool:
    return head.startswith(MAGIC)


def load_toy(path: str | Path, num_frames: int = 5, lane_width: str | None = None) -> Scene:
    """One scene: vehicle k starts at x_k and keeps its speed; ``lane_width`` names a file holding the lane width."""
    width = float(Path(lane_width).read_text()) if lane_width is not None else 3.5
    CALLS.append((Path(path).name, num_frames, width))
    rows = np.loadtxt(path, skiprows=1, ndmin=2)
    x0, v = rows[:, 0], rows[:, 1]
    t = np.arange(num_frames) * 0.1
    x = x0[:, None] + v[:, None] * t[None, :]
    n = len(x0)
    road = Roadway((Lane(np.array([[-100.0, 0.0], [1000.0, 0.0]]), width),), name="toy")
    return Scene(
        Path(path).stem, 0.1, road, np.arange(1, n + 1), np.full(n, 4.5), np.full(n, 1.8), x, np.zeros_like(x),
        np.zeros_like(x), np.repeat(v[:, None], num_frames, axis=1), np.ones_like(x, dtype=bool), 0, str(path),
    )  # fmt: skip


def _toy_extra_files(options: dict) -> list[Path]:
    return [Path(options["lane_width"])] if options.get("lane_width") else []


@pytest.fixture
def toy_format():
    CALLS.clear()
    spec = register_loader("toy", _is_toy, load_toy, extra_files=_toy_extra_files, description="a toy scene")
    try:
        yield spec
    finally:
        unregister_loader("toy")


def _write_toy(path: Path, rows: str = "0 10\n30 12\n") -> Path:
    path.write_bytes(MAGIC + b"\n" + rows.encode())
    return path


def test_builtin_formats_are_registered_through_the_registry():
    assert registered_formats()[:2] == ("commonroad", "ngsim")
    assert loader_spec("ngsim").description == "NGSIM txt/csv"
    with pytest.raises(KeyError, match="no loader for format 'nope'; registered: commonroad, ngsim"):
        loader_spec("nope")


def test_a_registered_format_loads_through_load_scenes(tmp_path, toy_format):
    toy = _write_toy(tmp_path / "b_toy.dat")
    write_random_ngsim_txt(tmp_path / "a_ngsim.txt")
    assert registered_formats()[-1] == "toy" and detect_format(toy) == "toy"
    assert detect_format(tmp_path / "a_ngsim.txt") == "ngsim"  # the built-in detectors still come first
    (scene,) = load_scenes(toy, cache_dir=None, num_frames=4)
    assert scene.scene_id == "b_toy" and scene.x.shape == (2, 4)
    np.testing.assert_allclose(scene.x[1], 30 + 12 * 0.1 * np.arange(4))
    # a folder mixes formats, each file to its own loader; an option only one loader takes is an error, before loading
    with pytest.raises(TypeError, match=r"'num_frames' do not apply to ngsim file .*a_ngsim\.txt"):
        load_scenes(tmp_path, cache_dir=None, num_frames=4)
    scenes = load_scenes(tmp_path, cache_dir=None)
    assert [s.scene_id for s in scenes][-1] == "b_toy" and len(scenes) == 2
    with pytest.raises(TypeError, match=r"'smoothing_time' do not apply to toy file .*takes: num_frames, lane_width"):
        load_scenes(toy, cache_dir=None, smoothing_time=0.5)


def test_a_registered_format_is_cached_with_its_extra_files(tmp_path, toy_format):
    toy = _write_toy(tmp_path / "toy.dat")
    width = tmp_path / "width.txt"
    width.write_text("3.0")
    store = tmp_path / "cache"
    first = load_scenes(toy, cache_dir=store, lane_width=str(width))
    again = load_scenes(toy, cache_dir=store, lane_width=str(width))
    assert len(CALLS) == 1 and again[0].roadway.lanes[0].width[0] == first[0].roadway.lanes[0].width[0] == 3.0
    width.write_text("3.25")  # an extra file changed: the cache entry is stale
    (rebuilt,) = load_scenes(toy, cache_dir=store, lane_width=str(width))
    assert len(CALLS) == 2 and rebuilt.roadway.lanes[0].width[0] == 3.25


def test_a_loader_named_by_module_path_and_unregistering(tmp_path):
    toy = _write_toy(tmp_path / "toy.dat")
    (tmp_path / "notes.md").write_text("not a recording\n")
    spec = register_loader("toy", _is_toy, f"{__name__}:load_toy", description="a toy scene")  # imported on first use
    try:
        (scene,) = load_scenes(toy, cache_dir=None, num_frames=3)
        assert scene.x.shape == (2, 3)
        with pytest.raises(DataError, match=r"notes\.md \(expected CommonRoad XML or NGSIM txt/csv or a toy scene;"):
            load_scenes(tmp_path, cache_dir=None)
    finally:
        assert unregister_loader("toy") is spec
    assert detect_format(toy) is None
    with pytest.raises(DataError, match=r"not a recognised recording \(expected CommonRoad XML or NGSIM txt/csv\)"):
        load_scenes(toy, cache_dir=None)


def test_register_loader_names_the_bad_argument(toy_format):
    with pytest.raises(ValueError, match="format 'toy' is already registered"):
        register_loader("toy", _is_toy, load_toy)
    with pytest.raises(ValueError, match="name must be a non-empty string"):
        register_loader("", _is_toy, load_toy)
    with pytest.raises(TypeError, match="detect must be callable"):
        register_loader("other", "not callable", load_toy)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="load must be a callable or 'module:attribute'"):
        register_loader("other", _is_toy, "no_colon")
    with pytest.raises(TypeError, match="extra_files must be callable"):
        register_loader("other", _is_toy, load_toy, extra_files=["a"])  # type: ignore[arg-type]
    with pytest.raises(KeyError, match="no format 'other'"):
        unregister_loader("other")
    replaced = register_loader("toy", _is_toy, load_toy, replace=True)
    assert loader_spec("toy") is replaced and registered_formats().count("toy") == 1
