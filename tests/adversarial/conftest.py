"""The trainers' small test world: a straight 4-lane road with 40 synthetic vehicles, and its demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_psgail.testing.scenes import make_straight_road_scene
from sb3_psgail.experts.demonstrations import Demonstration, extract_demonstrations
from sb3_psgail.datatypes.scene import Scene


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_straight_road_scene(40, 200, rng=np.random.default_rng(0), num_lanes=4)


@pytest.fixture(scope="module")
def demos(scene: Scene) -> list[Demonstration]:
    return extract_demonstrations([scene])
