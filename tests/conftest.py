"""Shared fixtures: a seeded generator, a CSV logger, and single-threaded torch for every test."""

from __future__ import annotations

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
