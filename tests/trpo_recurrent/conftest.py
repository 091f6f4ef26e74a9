"""Fixtures shared by the RecurrentTRPO tests."""

from collections.abc import Iterator

import pytest
import torch as th


@pytest.fixture(autouse=True, scope="session")
def torch_single_threaded() -> Iterator[None]:
    """Run torch on one thread: the tests use tiny tensors, and threads only add contention on a shared machine."""
    n_threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n_threads)
