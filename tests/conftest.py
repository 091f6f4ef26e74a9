"""Shared fixtures: a seeded generator, a CSV logger, and single-threaded torch for every test."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import Logger, configure


@pytest.fixture(autouse=True, scope="session")
def torch_single_threaded_session() -> Iterator[None]:
    """Tiny networks gain nothing from threads; on a 2-core machine they only add contention."""
    n_threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n_threads)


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
