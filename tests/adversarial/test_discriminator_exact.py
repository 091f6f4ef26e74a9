"""The discriminator trainer's speed-ups are exact: the same parameters, bit for bit, as the loop they replaced."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator, discriminator_optimizer_kwargs
from sb3_psgail.adversarial.discriminator import fused_gradients

OBS_DIM, ACT_DIM = 5, 2


def _samples(rng: np.random.Generator, n: int, shift: float) -> tuple[np.ndarray, np.ndarray]:
    obs = rng.normal(shift, 1.0, size=(n, OBS_DIM)).astype(np.float32)
    acts = rng.uniform(-1, 1, size=(n, ACT_DIM)).astype(np.float32)
    return obs, acts


def _previous_train(trainer: DiscriminatorTrainer, gen_obs: np.ndarray, gen_acts: np.ndarray) -> None:
    """The update loop before the batch buffer, the in-place normalisation and the direct norm (torch dropout)."""
    trainer.replay.add(gen_obs, gen_acts)
    union_obs, union_acts = trainer.replay.arrays()
    gen_inputs = th.as_tensor(np.concatenate([union_obs, union_acts], axis=1), dtype=trainer._dtype)
    half = trainer.batch_size // 2
    n_updates = trainer.n_epochs * math.ceil(len(gen_obs) / half)
    gen_idx = th.randint(0, len(gen_inputs), (n_updates, half), generator=trainer.generator)
    expert_idx = trainer._expert_indices(n_updates * half).view(n_updates, half)
    alphas = th.rand(n_updates, half, 1, generator=trainer.generator, dtype=trainer._dtype)
    dropout_seed = int(th.randint(0, 2**62, (1,), generator=trainer.generator).item())
    layers = fused_gradients._relu_mlp_layers(trainer.discriminator)
    assert layers is not None
    hidden, output = layers
    params = [p for linear, _ in hidden for p in (linear.weight, linear.bias)] + [output.weight, output.bias]
    trainer.discriminator.train()
    with th.random.fork_rng(devices=[]):
        th.random.default_generator.manual_seed(dropout_seed)
        for update in range(n_updates):
            x_expert = th.index_select(trainer._expert_inputs, 0, expert_idx[update])
            x_gen = th.index_select(gen_inputs, 0, gen_idx[update])
            trainer.optimizer.zero_grad(set_to_none=True)
            with th.no_grad():
                z = trainer.discriminator.normalize_inputs(th.cat([x_expert, x_gen]))
                grads, _, _ = fused_gradients._relu_mlp_update_grads(
                    hidden, output, z, alphas[update], trainer.gp_weight, training=True
                )
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad
            max_norm = trainer.max_grad_norm if trainer.max_grad_norm is not None else math.inf
            th.nn.utils.clip_grad_norm_(trainer.discriminator.parameters(), max_norm)
            trainer.optimizer.step()
    trainer.discriminator.eval()


@pytest.mark.parametrize("max_grad_norm", [40.0, 0.05, None], ids=["paper_norm", "clipping", "no_clipping"])
@pytest.mark.parametrize("fitted", [False, True], ids=["identity_norm", "fitted_clipped_norm"])
def test_trainer_is_bitwise_the_previous_loop_and_per_tensor_adam(
    rng: np.random.Generator, max_grad_norm: float | None, fitted: bool
) -> None:
    expert, iterations = _samples(rng, 700, 1.0), [_samples(rng, 300, -0.5) for _ in range(3)]
    trainers = []
    for foreach in (True, False):
        th.manual_seed(7)
        discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 16), dropout=0.2)
        if fitted:
            discriminator.fit_input_normalization(*expert, clip_std=1.5)  # clipping of the normalised inputs is active
        kwargs = {} if foreach else {"optimizer_kwargs": {"foreach": False}}
        trainers.append(
            DiscriminatorTrainer(
                discriminator, *expert, n_epochs=3, batch_size=128, max_grad_norm=max_grad_norm, seed=3, device="cpu", **kwargs
            )
        )
    new, previous = trainers
    assert new.optimizer.defaults["foreach"] is True and previous.optimizer.defaults["foreach"] is False
    for gen in iterations:
        new.train(*gen)
        _previous_train(previous, *gen)
        for got, expected in zip(new.discriminator.parameters(), previous.discriminator.parameters(), strict=True):
            assert th.equal(got, expected)
    # the updates really moved the discriminator
    th.manual_seed(7)
    initial = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 16), dropout=0.2)
    assert not th.equal(next(initial.parameters()), next(new.discriminator.parameters()))


def test_direct_norm_is_clip_grad_norm(rng: np.random.Generator) -> None:
    from sb3_psgail.adversarial.discriminator.trainer import _clip_grad_norm

    shapes = [(32, 7), (32,), (1, 32), (1,)]
    grads = [th.as_tensor(rng.normal(scale=3.0, size=shape), dtype=th.float32) for shape in shapes]
    params = [th.nn.Parameter(th.zeros(shape)) for shape in shapes]
    for max_norm in (40.0, 1.0):
        for param, grad in zip(params, grads, strict=True):
            param.grad = grad.clone()
        copies = [grad.clone() for grad in grads]
        expected = th.nn.utils.clip_grad_norm_(params, max_norm)
        assert th.equal(_clip_grad_norm(copies, max_norm), expected)
        assert all(th.equal(c, p.grad) for c, p in zip(copies, params, strict=True))
        assert max_norm == 40.0 or not th.equal(copies[0], grads[0])  # max_norm 1 really clipped
    copies = [grad.clone() for grad in grads]
    assert th.equal(_clip_grad_norm(copies, None), th.nn.utils.get_total_norm(grads))
    assert all(th.equal(c, g) for c, g in zip(copies, grads, strict=True))


def test_critic_optimizer_defaults() -> None:
    assert discriminator_optimizer_kwargs(th.optim.Adam, None) == {"lr": 4e-4, "foreach": True}
    assert discriminator_optimizer_kwargs(th.optim.Adam, {"foreach": False, "lr": 1e-3}) == {"lr": 1e-3, "foreach": False}
    assert discriminator_optimizer_kwargs(th.optim.RMSprop, None) == {"lr": 4e-4}
