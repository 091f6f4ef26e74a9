"""Shared reference for the expert-data tests: the logged actions recomputed from the scene, independently of
``extract_demonstrations``."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from sb3_psgail.experts.demonstrations import Demonstration
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.sim.config import DynamicsConfig


def _clipped_and_actions(scene: Scene, demos: Sequence[Demonstration]) -> tuple[int, list[np.ndarray]]:
    """How many action components of the demonstrations lie outside the model's bounds before clipping, and the
    normalised, clipped actions each demonstration should hold.

    Recomputed from the log in physical units: the accel is the speed difference over dt, the turn rate the wrapped
    heading difference over dt, each from frame f to f + 1.
    """
    cfg = DynamicsConfig()
    row = {int(v): i for i, v in enumerate(scene.vehicle_ids)}
    clipped = 0
    expected = []
    for d in demos:
        v, f = row[d.vehicle_id], d.frames
        accel = (scene.speed[v, f + 1] - scene.speed[v, f]) / scene.dt  # Units: m/s²
        dh = scene.heading[v, f + 1] - scene.heading[v, f]
        turn = np.arctan2(np.sin(dh), np.cos(dh)) / scene.dt  # Units: rad/s
        physical = np.stack([accel, turn], axis=-1)
        low = np.array([cfg.accel_bounds[0], cfg.turn_rate_bounds[0]])
        high = np.array([cfg.accel_bounds[1], cfg.turn_rate_bounds[1]])
        clipped += int(((physical < low) | (physical > high)).sum())
        expected.append(2 * (np.clip(physical, low, high) - low) / (high - low) - 1)
    return clipped, expected


@pytest.fixture
def expert_action_reference() -> Callable[[Scene, Sequence[Demonstration]], tuple[int, list[np.ndarray]]]:
    """``(scene, demos) -> (number of clipped action components, expected actions per demonstration)``."""
    return _clipped_and_actions
