"""Fixtures of the visualisation tests: hand-built scenes with known pictures, and real US-101 scenes when present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_roadway
from sb3_psgail.datatypes.scene import Scene

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
#: the real scenes of the pixel tests: a sparse one (2 vehicles) and a dense one (22 vehicles, 10 s)
REAL_FILES = ("USA_US101-1_1_T-1.xml", "USA_US101-4_1_T-1.xml")


def hand_scene(x: np.ndarray, y: np.ndarray, present: np.ndarray | None = None, scene_id: str = "hand") -> Scene:
    """A scene on a straight 3-lane road from (num_vehicles, num_frames) positions, heading 0 at 20 m/s.

    :param present: where each vehicle is in the recording (default: everywhere); absent frames hold NaN
    """
    x = np.asarray(x, dtype=np.float64).copy()
    y = np.asarray(y, dtype=np.float64).copy()
    n, f = x.shape
    present = np.ones((n, f), dtype=bool) if present is None else np.asarray(present, dtype=bool)
    heading, speed = np.zeros((n, f)), np.full((n, f), 20.0)
    for a in (x, y, heading, speed):
        a[~present] = np.nan
    return Scene(
        scene_id=scene_id,
        dt=0.1,
        roadway=make_straight_roadway(3, road_length=float(np.nanmax(x) + 200.0)),
        vehicle_ids=np.arange(1, n + 1, dtype=np.int64),
        length=np.full(n, 4.5),
        width=np.full(n, 1.9),
        x=x,
        y=y,
        heading=heading,
        speed=speed,
        present=present,
        source="hand_scene",
    ).validate()


def two_car_positions(collide: bool, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Two cars at 20 m/s in neighbouring lanes; with ``collide`` the second one jumps onto the first at frames 15-16,
    ``offset`` metres to its left (below the 1.9 m width: the boxes overlap)."""
    frames = np.arange(40)
    x = np.tile(10.0 + 2.0 * frames, (2, 1))
    y = np.zeros((2, 40))
    y[1] = 3.7
    if collide:
        y[1, 15:17] = offset
    return x, y


@pytest.fixture(scope="session")
def make_scene():
    """The :func:`hand_scene` factory (a fixture, so test modules need not import conftest)."""
    return hand_scene


@pytest.fixture(scope="session")
def two_cars():
    """The :func:`two_car_positions` factory."""
    return two_car_positions


@pytest.fixture(scope="session")
def real_scenes() -> list[Scene]:
    """The real US-101 scenes through the CommonRoad loader (skipped when the shared data is absent)."""
    if not all((DATA / name).is_file() for name in REAL_FILES):
        pytest.skip(f"real US-101 scenes {REAL_FILES} not under {DATA}")
    from sb3_psgail.data.commonroad import load_commonroad

    return [load_commonroad(DATA / name) for name in REAL_FILES]
