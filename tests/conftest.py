"""Shared fixtures: a seeded generator, a CSV logger, single-threaded torch for every test, and the expert-data
reference (the logged actions recomputed from the scene, independently of ``extract_demonstrations``)."""

from __future__ import annotations

import importlib.util
import logging
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import Logger, configure

from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.experts.demonstrations import Demonstration
from sb3_psgail.sim.config import DynamicsConfig


@pytest.fixture(autouse=True, scope="session")
def torch_single_threaded_session() -> Iterator[None]:
    """Tiny networks gain nothing from threads; on a 2-core machine they only add contention."""
    n_threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n_threads)


@pytest.fixture(scope="session")
def benchmark_script() -> Callable[[str], ModuleType]:
    """Import a script of ``benchmarks/realism`` by name (with its folder on the path while it imports its siblings)."""

    def load(name: str) -> ModuleType:
        path = Path(__file__).resolve().parents[1] / "benchmarks" / "realism" / f"{name}.py"
        sys.path.insert(0, str(path.parent))
        try:
            spec = importlib.util.spec_from_file_location(name, path)
            assert spec is not None and spec.loader is not None
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        finally:
            sys.path.remove(str(path.parent))
        return module

    return load


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture
def custom_logger(tmp_path) -> Logger:
    return configure(str(tmp_path), ["csv"])


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """One local 2-CPU Ray per test module (starting Ray costs seconds); envs there find it and do not own it."""
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'sb3-psgail[ray]')")
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR)
    yield
    ray.shutdown()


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
