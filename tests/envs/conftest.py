"""Fixtures shared by the environment tests: real US-101 scenes, a large synthetic scene, expert actions."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.simulator import Simulator, SimState

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad"
#: The four recordings with the most vehicles present over a whole window of the tests' 40-step horizon (34, 34, 45
#: and 37): enough for 10 agents per instance. Four of the 21 keep the simulator's one-off log projection near 3 s.
REAL_FILES = ("USA_US101-10_1_T-1.xml", "USA_US101-18_1_T-1.xml", "USA_US101-23_1_T-1.xml", "USA_US101-24_1_T-1.xml")
ExpertFn = Callable[[SimState, tuple[Scene, ...], dynamics.DynamicsConfig], np.ndarray]


@pytest.fixture(scope="session")
def real_files() -> list[Path]:
    """Paths of the real recordings used here, or a skip when the shared data is absent."""
    paths = [DATA / name for name in REAL_FILES]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"real CommonRoad US-101 scenes not found at {DATA}")
    return paths


@pytest.fixture(scope="session")
def real_scenes(real_files: list[Path]) -> tuple[Scene, ...]:
    """Four real US-101 scenes (skipped only when the data is absent: a loader error fails every test using them)."""
    from sb3_psgail.data.commonroad import load_commonroad

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # what the loader skipped is tested with the loader
        return tuple(load_commonroad(p) for p in real_files)


@pytest.fixture(scope="session")
def real_sim(real_scenes: tuple[Scene, ...]) -> Simulator:
    """One simulator over the real scenes, shared by the envs of all tests (projecting the logs takes seconds)."""
    return Simulator(real_scenes)


@pytest.fixture(scope="session")
def big_scene() -> Scene:
    """A straight 3-lane road with 160 vehicles present over all 120 frames: room for 1 instance of 100 agents."""
    return make_straight_road_scene(num_vehicles=160, num_frames=120, rng=np.random.default_rng(0), num_lanes=3)


def logged_actions(state: SimState, scenes: tuple[Scene, ...], config: dynamics.DynamicsConfig) -> np.ndarray:
    """The logged (expert) action of every slot's vehicle at its current frame, normalised to the policy's [-1, 1].

    Gathered from the state: slot ``i`` is vehicle ``state.vid[c[i]]`` of scene ``specs[inst].scene`` at frame
    ``state.frame[c[i]]``; its action is :func:`dynamics.inverse` between that frame and the next.

    :return: (num_slots, 2) float32
    """
    c = state.controlled
    scene_of = np.array([s.scene for s in state.specs])[state.inst[c]]
    frame, vid = state.frame[c], state.vid[c]
    out = np.zeros((len(c), 2))
    for k in np.unique(scene_of):  # once per recording in use, vectorised over its vehicles
        m = scene_of == k
        s = scenes[k]
        rows, cols = vid[m, None], frame[m, None] + np.arange(2)  # (n, 1), (n, 2): this frame and the next
        accel, turn = dynamics.inverse(s.heading[rows, cols], s.speed[rows, cols], s.dt)
        out[m] = dynamics.normalize_action(accel[:, 0], turn[:, 0], config)
    return out.astype(np.float32)


@pytest.fixture(scope="session")
def expert() -> ExpertFn:
    """:func:`logged_actions`, as a fixture so that every test file can use it."""
    return logged_actions
