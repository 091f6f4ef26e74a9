"""A model's own random stream for the parts of training that draw from torch's and numpy's global generators.

sb3-contrib's conjugate-gradient solver starts from ``th.randn_like``, its recurrent minibatches split the rollout at
``np.random.randint``, and dropout draws from torch's global generator. Run under :func:`seeded_from`, those draws
come from the model's generator instead, so a training step does not depend on what else used the global streams
(another model, a user's own sampling), and the global streams are left as they were.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th


def make_generator(seed: int | None, stream: int) -> th.Generator:
    """A CPU generator for one purpose of a model, seeded from the model's seed.

    :param seed: the model's seed; None draws one from torch's global generator (so that ``th.manual_seed`` before
        building the model still makes it reproducible)
    :param stream: a constant per purpose, so that two generators of one seed do not repeat each other's numbers
    :return: the generator
    """
    if seed is None:
        seed = int(th.randint(0, 2**62, (1,)).item())
    state = np.random.SeedSequence([seed, stream]).generate_state(2, np.uint32)
    generator = th.Generator()
    generator.manual_seed(int(state[0]) << 32 | int(state[1]))
    return generator


@contextmanager
def seeded_from(generator: th.Generator, device: th.device) -> Iterator[None]:
    """Run a block with torch's global generator (of ``device``) and numpy's seeded from ``generator``; both are put
    back afterwards.

    :param generator: the model's generator; one number is drawn from it per call
    :param device: the device whose torch generator the block uses (CPU always; a CUDA device too)
    """
    seed = int(th.randint(0, 2**62, (1,), generator=generator).item())
    numpy_state = np.random.get_state()
    fork_devices = [device] if device.type == "cuda" else []
    with th.random.fork_rng(devices=fork_devices, device_type=device.type):
        # seed only the generators that were forked, so that no other device's stream changes
        th.random.default_generator.manual_seed(seed)
        if device.type == "cuda":
            with th.cuda.device(device):
                th.cuda.manual_seed(seed)
        np.random.seed(seed % 2**32)
        try:
            yield
        finally:
            np.random.set_state(numpy_state)
