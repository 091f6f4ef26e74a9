"""Fixtures of the evaluation tests: hand-built scenes with known answers, and real CommonRoad scenes when present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene, make_straight_roadway
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.sim.simulator import Simulator

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
#: Real scenes used by the tests: the one the issue names and a denser one (22 vehicles, 10 s).
REAL_FILES = ("USA_US101-1_1_T-1.xml", "USA_US101-4_1_T-1.xml")


@pytest.fixture(scope="session")
def straight_scene() -> Scene:
    return make_straight_road_scene(num_vehicles=12, num_frames=80, rng=np.random.default_rng(0))


@pytest.fixture(scope="session")
def straight_sim(straight_scene: Scene) -> Simulator:
    return Simulator([straight_scene])


#: whether the real scenes are there; when not, the tests of ``real_scenes`` run on a synthetic road and say so in
#: their id (``[synthetic-no-real-data]`` instead of ``[real-us101]``)
HAVE_REAL = all((DATA / name).is_file() for name in REAL_FILES)


@pytest.fixture(scope="session", params=["real-us101" if HAVE_REAL else "synthetic-no-real-data"])
def real_scenes(request: pytest.FixtureRequest) -> list[Scene]:
    """Real US-101 scenes through the CommonRoad loader, or the synthetic straight road when the data is absent."""
    if request.param != "real-us101":
        return [make_straight_road_scene(num_vehicles=12, num_frames=80, rng=np.random.default_rng(0))]
    from sb3_psgail.data.commonroad import load_commonroad

    return [load_commonroad(DATA / name) for name in REAL_FILES]


@pytest.fixture(scope="session")
def real_sim(real_scenes: list[Scene]) -> Simulator:
    return Simulator(real_scenes)


def hand_scene(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    num_lanes: int = 3,
    scene_id: str = "hand",
) -> Scene:
    """A scene on the straight synthetic road from (num_vehicles, num_frames) arrays, every vehicle present throughout."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n, f = x.shape
    return Scene(
        scene_id=scene_id,
        dt=0.1,
        roadway=make_straight_roadway(num_lanes, road_length=float(np.nanmax(x) + 200.0)),
        vehicle_ids=np.arange(1, n + 1, dtype=np.int64),
        length=np.full(n, 4.5),
        width=np.full(n, 1.9),
        x=x,
        y=y,
        heading=np.zeros((n, f)) if heading is None else np.asarray(heading, dtype=np.float64),
        speed=np.full((n, f), 20.0) if speed is None else np.asarray(speed, dtype=np.float64),
        present=np.ones((n, f), dtype=bool),
        source="hand_scene",
    ).validate()


@pytest.fixture(scope="session")
def make_scene():
    """The :func:`hand_scene` factory (a fixture, so test modules need not import conftest)."""
    return hand_scene
