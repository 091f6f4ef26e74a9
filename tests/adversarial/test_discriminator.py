"""Tests of the WGAN-GP discriminator, its gradient penalty, the discriminator trainer and the policy-sample replay memory."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from torch import nn

from sb3_psgail.adversarial.discriminator import fused_gradients as fused_gradients_module
from sb3_psgail.adversarial.discriminator import trainer as discriminator_trainer_module
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, UniformDropout, WGANGPDiscriminator, gradient_penalty
from sb3_psgail.adversarial.sample_memory import PolicySampleReplay

OBS_DIM, ACT_DIM = 4, 2


def _gaussians(rng: np.random.Generator, n: int, shift: float) -> tuple[np.ndarray, np.ndarray]:
    """(obs, acts) with obs ~ N(shift, 1) and acts ~ U[-1, 1], float32."""
    obs = rng.normal(shift, 1.0, size=(n, OBS_DIM)).astype(np.float32)
    acts = rng.uniform(-1, 1, size=(n, ACT_DIM)).astype(np.float32)
    return obs, acts


def _small_trainer(expert: tuple[np.ndarray, np.ndarray], seed: int = 0, **kwargs) -> DiscriminatorTrainer:
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 32))
    params = {"n_epochs": 2, "batch_size": 256, "device": "cpu", "seed": seed, **kwargs}
    return DiscriminatorTrainer(discriminator, *expert, **params)


# --- gradient penalty --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fitted", [False, True], ids=["identity_norm", "fitted_norm"])
@pytest.mark.parametrize("alpha", [0.3, "per_row"])
def test_gradient_penalty_matches_finite_differences(rng: np.random.Generator, fitted: bool, alpha: float | str) -> None:
    batch = 6
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(16, 8), dropout=0.0).double().eval()
    expert = np.concatenate(_gaussians(rng, batch, 1.0), axis=1).astype(np.float64)
    generated = np.concatenate(_gaussians(rng, batch, -1.0), axis=1).astype(np.float64)
    mean, std = np.zeros(OBS_DIM + ACT_DIM), np.ones(OBS_DIM + ACT_DIM)
    if fitted:
        fit_obs, fit_acts = _gaussians(rng, 500, 3.0)
        discriminator.fit_input_normalization(fit_obs * 2.0, fit_acts)
        mean, std = discriminator.input_mean.numpy(), discriminator.input_std.numpy()
    coef = rng.uniform(size=(batch, 1)) if alpha == "per_row" else np.full((batch, 1), alpha)

    penalty = gradient_penalty(
        discriminator, th.as_tensor(expert), th.as_tensor(generated), alpha=th.as_tensor(coef) if alpha == "per_row" else alpha
    )

    # Central differences of the score, in the normalised space where the penalty is defined.
    z_hat = coef * np.clip((expert - mean) / std, -10, 10) + (1 - coef) * np.clip((generated - mean) / std, -10, 10)
    h = 1e-6
    eye = np.eye(OBS_DIM + ACT_DIM) * h
    plus = th.as_tensor((z_hat[:, None, :] + eye).reshape(-1, OBS_DIM + ACT_DIM))  # (batch * dim, dim)
    minus = th.as_tensor((z_hat[:, None, :] - eye).reshape(-1, OBS_DIM + ACT_DIM))
    with th.no_grad():
        grad = (
            ((discriminator.score_normalized(plus) - discriminator.score_normalized(minus)) / (2 * h))
            .numpy()
            .reshape(batch, -1)
        )
    expected = np.mean((np.linalg.norm(grad, axis=1) - 1.0) ** 2)
    assert penalty.item() == pytest.approx(expected, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("weight_norm, expected", [(1.0, 0.0), (3.0, 4.0), (0.5, 0.25)])
def test_gradient_penalty_of_linear_critic(weight_norm: float, expected: float) -> None:
    """A linear discriminator has the same slope everywhere: GP = (||w|| - 1)^2, whatever the inputs."""
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(), dropout=0.0)
    with th.no_grad():
        weight = th.arange(1.0, OBS_DIM + ACT_DIM + 1).unsqueeze(0)
        discriminator.net[0].weight.copy_(weight / weight.norm() * weight_norm)
    penalty = gradient_penalty(discriminator, th.randn(50, OBS_DIM + ACT_DIM), th.randn(50, OBS_DIM + ACT_DIM))
    assert penalty.item() == pytest.approx(expected, abs=1e-5)
    assert penalty.requires_grad  # differentiable into the parameters (create_graph)


def test_gradient_penalty_rejects_mismatched_batches() -> None:
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM)
    with pytest.raises(ValueError, match="same shape"):
        gradient_penalty(discriminator, th.zeros(4, OBS_DIM + ACT_DIM), th.zeros(3, OBS_DIM + ACT_DIM))


# --- discriminator module ---


def test_critic_architecture_defaults() -> None:
    discriminator = WGANGPDiscriminator(66, 2)
    linears = [m for m in discriminator.net if isinstance(m, th.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(68, 128), (128, 128), (128, 64), (64, 1)]
    assert [m.p for m in discriminator.net if isinstance(m, UniformDropout)] == [0.2, 0.2, 0.2]
    assert discriminator(th.zeros(5, 68)).shape == (5,)
    custom = WGANGPDiscriminator(3, 1, net_arch=(7,), activation_fn=th.nn.Tanh, dropout=0.0)
    assert isinstance(custom.net[1], th.nn.Tanh) and len(custom.net) == 3
    with pytest.raises(ValueError, match="dropout"):
        WGANGPDiscriminator(3, 1, dropout=1.0)
    with pytest.raises(ValueError, match="expects inputs"):
        discriminator(th.zeros(5, 67))


def test_fit_input_normalization(rng: np.random.Generator) -> None:
    obs, acts = _gaussians(rng, 2000, 5.0)
    obs[:, 1] *= 30.0
    obs[:, 2] = 7.0  # constant in the expert data: centred, not scaled
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM)
    raw = th.as_tensor(np.concatenate([obs, acts], axis=1))
    assert th.equal(discriminator.normalize_inputs(raw), raw)  # identity (and no clipping) before fitting

    discriminator.fit_input_normalization(obs, acts)
    z = discriminator.normalize_inputs(raw).numpy()
    np.testing.assert_allclose(z[:, [0, 1, 3]].mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z[:, [0, 1, 3]].std(axis=0), 1.0, atol=1e-4)
    np.testing.assert_array_equal(z[:, 2], 0.0)
    np.testing.assert_allclose(z[:, OBS_DIM:], acts)  # actions are left as they are by default
    outlier = raw[:1].clone()
    outlier[0, 0] = 1e6
    assert discriminator.normalize_inputs(outlier)[0, 0].item() == pytest.approx(10.0)

    discriminator.fit_input_normalization(obs, acts, normalize_actions=True)
    np.testing.assert_allclose(discriminator.normalize_inputs(raw).numpy()[:, OBS_DIM:].std(axis=0), 1.0, atol=1e-4)


def test_predict_scores_is_eval_mode_and_restores_mode(rng: np.random.Generator) -> None:
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM).train()
    obs, acts = _gaussians(rng, 64, 0.0)
    first, second = discriminator.predict_scores(obs, acts), discriminator.predict_scores(obs, acts)
    np.testing.assert_array_equal(first, second)  # no dropout
    assert first.shape == (64,) and first.dtype == np.float32
    assert discriminator.training
    with th.no_grad():
        np.testing.assert_allclose(
            discriminator.eval().scores_expert_is_high(th.as_tensor(obs), th.as_tensor(acts)).numpy(), first, rtol=1e-6
        )


def test_save_load_state_dict_reproduces_scores(rng: np.random.Generator) -> None:
    expert = _gaussians(rng, 1000, 1.0)
    trainer = _small_trainer(expert)
    trainer.discriminator.fit_input_normalization(*expert)
    trainer.train(*_gaussians(rng, 512, -1.0))
    held_out = _gaussians(rng, 100, 0.0)
    buffer = io.BytesIO()
    th.save(trainer.discriminator.state_dict(), buffer)
    buffer.seek(0)

    restored = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 32))
    restored.load_state_dict(th.load(buffer))
    np.testing.assert_array_equal(restored.predict_scores(*held_out), trainer.discriminator.predict_scores(*held_out))
    assert restored.input_clip.item() == 10.0  # normalisation buffers travel with the state_dict


@pytest.mark.parametrize("where", ["obs", "acts"])
def test_nan_inputs_raise(rng: np.random.Generator, where: str) -> None:
    obs, acts = _gaussians(rng, 10, 0.0)
    (obs if where == "obs" else acts)[3, 1] = np.nan
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM)
    with pytest.raises(ValueError, match=rf"non-finite {where} .*rows \[3\]"):
        discriminator.predict_scores(obs, acts)
    with pytest.raises(ValueError, match="non-finite"):
        discriminator.fit_input_normalization(obs, acts)
    with pytest.raises(ValueError, match="expert data: non-finite"):
        DiscriminatorTrainer(discriminator, obs, acts, device="cpu")
    trainer = _small_trainer(_gaussians(rng, 100, 1.0))
    with pytest.raises(ValueError, match="policy samples: non-finite"):
        trainer.train(obs, acts)


def test_non_finite_training_raises(rng: np.random.Generator) -> None:
    trainer = _small_trainer(_gaussians(rng, 300, 1.0))
    with th.no_grad():
        trainer.discriminator.net[0].weight[0, 0] = np.nan
    with pytest.raises(FloatingPointError, match="discriminator training diverged"):
        trainer.train(*_gaussians(rng, 300, -1.0))


def test_bad_shapes_and_arguments_raise(rng: np.random.Generator) -> None:
    expert = _gaussians(rng, 100, 1.0)
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM)
    with pytest.raises(ValueError, match=r"expected obs \(n, 4\)"):
        DiscriminatorTrainer(discriminator, expert[0][:, :3], expert[1], device="cpu")
    with pytest.raises(ValueError, match="even number"):
        DiscriminatorTrainer(discriminator, *expert, batch_size=1001, device="cpu")
    with pytest.raises(ValueError, match="outside the action bounds"):
        DiscriminatorTrainer(discriminator, expert[0], expert[1] * 2, action_space=spaces.Box(-1, 1, (ACT_DIM,)), device="cpu")


# --- trainer -----------------------------------------------------------------------------------------------------------


def test_critic_learns_to_rank_separable_gaussians(rng: np.random.Generator) -> None:
    expert = _gaussians(rng, 4000, 1.0)
    trainer = _small_trainer(expert, n_epochs=3)
    history = [trainer.train(*_gaussians(rng, 2000, -1.0)) for _ in range(4)]

    assert history[-1]["disc/wasserstein"] > history[0]["disc/wasserstein"] + 0.5
    assert history[-1]["disc/loss"] < history[0]["disc/loss"] - 0.5
    assert not trainer.discriminator.training  # left ready to score rewards
    scores_expert = trainer.discriminator.predict_scores(*_gaussians(rng, 500, 1.0))
    scores_gen = trainer.discriminator.predict_scores(*_gaussians(rng, 500, -1.0))
    assert scores_expert.mean() > scores_gen.mean() + 1.0
    # Held-out ranking: an expert pair outscores a policy pair almost always (AUC).
    assert (scores_expert[:, None] > scores_gen[None, :]).mean() > 0.95


def test_trainer_counts_updates_per_epoch_as_the_original(rng: np.random.Generator) -> None:
    trainer = _small_trainer(_gaussians(rng, 300, 1.0), n_epochs=2, batch_size=200)
    stats = trainer.train(*_gaussians(rng, 250, -1.0))
    assert stats["disc/n_updates"] == 2 * math.ceil(250 / 100)
    stats = trainer.train(*_gaussians(rng, 100, -1.0))  # the epoch follows the *new* samples, not the replay union
    assert stats["disc/n_updates"] == 6 + 2 * 1
    fixed = _small_trainer(_gaussians(rng, 300, 1.0), n_epochs=3, n_batches_per_epoch=1)
    assert fixed.train(*_gaussians(rng, 5000, -1.0))["disc/n_updates"] == 3


def test_trainer_is_reproducible_and_keeps_global_rng(rng: np.random.Generator) -> None:
    expert, gen = _gaussians(rng, 600, 1.0), _gaussians(rng, 400, -1.0)
    results = []
    for seed in (0, 0, 1):
        th.manual_seed(1234)  # the discriminator's initial weights
        trainer = _small_trainer(expert, seed=seed)
        global_state = th.get_rng_state()
        stats = trainer.train(*gen)
        assert th.equal(th.get_rng_state(), global_state)
        results.append((stats, th.cat([p.detach().flatten() for p in trainer.discriminator.parameters()])))
    assert results[0][0] == results[1][0]
    assert th.equal(results[0][1], results[1][1])
    assert not th.equal(results[0][1], results[2][1])


def test_trainer_records_to_logger(rng: np.random.Generator) -> None:
    logger = Logger(folder=None, output_formats=[])
    trainer = _small_trainer(_gaussians(rng, 300, 1.0), logger=logger)
    stats = trainer.train(*_gaussians(rng, 300, -1.0))
    expected_keys = {
        "disc/loss",
        "disc/gradient_penalty",
        "disc/wasserstein",
        "disc/score_expert_mean",
        "disc/score_gen_mean",
        "disc/grad_norm",
        "disc/n_updates",
    }
    assert set(stats) == expected_keys
    assert logger.name_to_value.keys() >= expected_keys
    assert logger.name_to_value["disc/wasserstein"] == pytest.approx(
        stats["disc/score_expert_mean"] - stats["disc/score_gen_mean"], abs=1e-5
    )
    assert "tensorboard" in logger.name_to_excluded["disc/n_updates"]
    assert stats["disc/gradient_penalty"] >= 0 and stats["disc/grad_norm"] > 0


def test_trainer_clips_policy_actions_and_accepts_rmsprop(rng: np.random.Generator) -> None:
    trainer = _small_trainer(
        _gaussians(rng, 300, 1.0),
        action_space=spaces.Box(-1, 1, (ACT_DIM,)),
        optimizer_class=th.optim.RMSprop,
        optimizer_kwargs={"alpha": 0.9},
    )
    obs, acts = _gaussians(rng, 200, -1.0)
    trainer.train(obs, acts * 3)
    assert np.abs(trainer.replay.arrays()[1]).max() == 1.0
    assert isinstance(trainer.optimizer, th.optim.RMSprop) and trainer.optimizer.defaults["lr"] == 4e-4


def test_trainer_state_dict_round_trip(rng: np.random.Generator) -> None:
    expert, gen = _gaussians(rng, 300, 1.0), _gaussians(rng, 300, -1.0)
    trainer = _small_trainer(expert)
    trainer.train(*gen)
    state = trainer.state_dict()
    clone = _small_trainer(expert, seed=99)
    clone.load_state_dict(state)
    assert clone.n_updates == trainer.n_updates
    held_out = _gaussians(rng, 50, 0.0)
    np.testing.assert_array_equal(
        clone.discriminator.predict_scores(*held_out), trainer.discriminator.predict_scores(*held_out)
    )


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device")
def test_trainer_on_cuda(rng: np.random.Generator) -> None:
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 32))
    trainer = DiscriminatorTrainer(
        discriminator, *_gaussians(rng, 1000, 1.0), n_epochs=2, batch_size=256, device="cuda", seed=0
    )
    stats = trainer.train(*_gaussians(rng, 512, -1.0))
    assert trainer.discriminator.device.type == "cuda" and np.isfinite(list(stats.values())).all()
    assert trainer.discriminator.predict_scores(*_gaussians(rng, 10, 0.0)).shape == (10,)


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("options", [{"dropout_rng": "pcg64"}, {"compute_dtype": "bfloat16"}], ids=["pcg64", "bf16"])
def test_trainer_speed_options_on_cuda(rng: np.random.Generator, options: dict) -> None:
    # the opt-in speed options: pcg64 draws the masks on the host and copies them over; bf16 products on the device
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 32))
    trainer = DiscriminatorTrainer(
        discriminator, *_gaussians(rng, 1000, 1.0), n_epochs=2, batch_size=256, device="cuda", seed=0, **options
    )
    stats = trainer.train(*_gaussians(rng, 512, -1.0))
    assert trainer.discriminator.device.type == "cuda" and np.isfinite(list(stats.values())).all()


# --- hand-written gradients of a ReLU discriminator ---


def _reference_update_grads(
    discriminator: WGANGPDiscriminator, x_expert: th.Tensor, x_gen: th.Tensor, alpha: th.Tensor, gp_weight: float
) -> tuple[list[th.Tensor], th.Tensor, th.Tensor]:
    """The discriminator update as it was written before the hand-written path: autograd with the double backward."""
    half = len(x_expert)
    discriminator.zero_grad(set_to_none=True)
    scores = discriminator(th.cat([x_expert, x_gen]))
    penalty = gradient_penalty(discriminator, x_expert, x_gen, alpha=alpha)
    loss = scores[half:].mean() - scores[:half].mean() + gp_weight * penalty
    loss.backward()
    return [p.grad.clone() for p in discriminator.parameters()], scores.detach(), penalty.detach()


@pytest.mark.parametrize("net_arch", [(16, 8, 4), (8,), ()], ids=["3_hidden", "1_hidden", "linear"])
@pytest.mark.parametrize("dropout", [0.0, 0.3])
@pytest.mark.parametrize("training", [True, False], ids=["train_mode", "eval_mode"])
def test_relu_mlp_gradients_match_autograd(
    rng: np.random.Generator, net_arch: tuple[int, ...], dropout: float, training: bool
) -> None:
    half, gp_weight = 64, 2.0
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=net_arch, dropout=dropout).double().train(training)
    fit_obs, fit_acts = _gaussians(rng, 500, 3.0)
    discriminator.fit_input_normalization(fit_obs * 2.0, fit_acts)
    x_expert = th.as_tensor(np.concatenate(_gaussians(rng, half, 1.0), axis=1), dtype=th.float64)
    x_gen = th.as_tensor(np.concatenate(_gaussians(rng, half, -1.0), axis=1), dtype=th.float64)
    alpha = th.as_tensor(rng.uniform(size=(half, 1)))
    layers = fused_gradients_module._relu_mlp_layers(discriminator)
    assert layers is not None

    th.manual_seed(7)  # the same dropout masks for both paths
    expected, expected_scores, expected_penalty = _reference_update_grads(discriminator, x_expert, x_gen, alpha, gp_weight)
    th.manual_seed(7)
    with th.no_grad():
        z = discriminator.normalize_inputs(th.cat([x_expert, x_gen]))
        grads, scores, penalty = fused_gradients_module._relu_mlp_update_grads(*layers, z, alpha, gp_weight, training)

    assert expected_penalty.item() > 1e-3  # the penalty's gradient is really exercised
    th.testing.assert_close(scores, expected_scores, rtol=1e-12, atol=1e-12)
    th.testing.assert_close(penalty, expected_penalty, rtol=1e-12, atol=1e-12)
    assert len(grads) == len(expected)
    for grad, ref in zip(grads, expected, strict=True):
        th.testing.assert_close(grad, ref, rtol=1e-10, atol=1e-12)


def _previous_relu_mlp_update_grads(
    hidden: list[tuple[nn.Linear, float]], output: nn.Linear, z: th.Tensor, alpha: th.Tensor, gp_weight: float, training: bool
) -> tuple[list[th.Tensor], th.Tensor, th.Tensor]:
    """``_relu_mlp_update_grads`` as it was before the workspace and the fused mask construction (commit 805cfda)."""
    n = z.shape[0]
    half = n // 2
    z_hat = alpha * z[:half] + (1 - alpha) * z[half:]
    n_uniforms = 3 * half * sum(linear.out_features for linear, p in hidden if p > 0)
    uniforms = th.rand(n_uniforms, device=z.device, dtype=z.dtype) if training and n_uniforms > 0 else None

    def forward(x: th.Tensor, offset: int) -> tuple[list[th.Tensor], list[th.Tensor], int]:
        inputs, masks = [], []
        for linear, p in hidden:
            inputs.append(x)
            a = th.addmm(linear.bias, x, linear.weight.t())
            if uniforms is not None and p > 0:
                u = uniforms[offset : offset + a.numel()].view_as(a)
                offset += a.numel()
                # Exactly 1.0 where u >= p and 0.0 elsewhere, as UniformDropout's mask, then its scale.
                keep = th.sub(u, p).floor_().add_(1.0).mul_(1.0 / (1.0 - p))
            else:
                keep = th.ones_like(a)
            mask = th.ops.aten.threshold_backward(keep, a, 0.0)  # keep where a > 0, else 0
            masks.append(mask)
            x = a * mask
        inputs.append(x)
        return inputs, masks, offset

    # Scoring pass on expert ⊕ policy, then its backward for mean(D(gen)) - mean(D(expert)).
    h, c, offset = forward(z, 0)
    scores = th.addmm(output.bias, h[-1], output.weight.t()).squeeze(-1)
    weights = [linear.weight for linear, _ in hidden] + [output.weight]
    r = th.full((n, 1), 1.0 / half, device=z.device, dtype=z.dtype)
    r[:half] = -1.0 / half
    grad_w: list[th.Tensor] = [th.empty(0)] * len(weights)
    grad_b: list[th.Tensor] = [th.empty(0)] * len(weights)
    d_a = r
    for layer in range(len(weights) - 1, -1, -1):
        grad_w[layer] = d_a.t() @ h[layer]
        grad_b[layer] = d_a.sum(dim=0)
        if layer > 0:
            # The output layer's (n, 1) @ (1, width) product is a broadcast multiplication.
            d_a = (d_a * weights[layer] if layer == len(weights) - 1 else d_a @ weights[layer]).mul_(c[layer - 1])

    # Gradient penalty on the interpolates: input gradient g, then ∂GP/∂W through the linear chain that made g.
    _, c_hat, _ = forward(z_hat, offset)
    deltas = [th.empty(0)] * len(weights)
    delta = th.ones(half, 1, device=z.device, dtype=z.dtype)
    deltas[-1] = delta
    for layer in range(len(weights) - 1, 0, -1):
        delta = (
            c_hat[layer - 1] * weights[layer] if layer == len(weights) - 1 else (delta @ weights[layer]).mul_(c_hat[layer - 1])
        )
        deltas[layer - 1] = delta
    g = weights[0].expand(half, -1) if len(weights) == 1 else delta @ weights[0]  # (half, input_dim)
    # The tiny offset keeps sqrt finite where the gradient vanishes, as in gradient_penalty().
    slopes = th.sqrt(g.pow(2).sum(dim=1) + 1e-12)
    penalty = (slopes - 1.0).pow(2).mean()
    d_g = g * ((slopes - 1.0) / slopes * (2.0 * gp_weight / half)).unsqueeze(1)
    for layer in range(len(weights)):
        grad_w[layer] = grad_w[layer].add_(deltas[layer].t() @ d_g)
        if layer < len(weights) - 1:
            d_g = (d_g @ weights[layer].t()).mul_(c_hat[layer])
    grads = []
    for w, b in zip(grad_w, grad_b, strict=True):
        grads += [w, b]
    return grads, scores, penalty


@pytest.mark.parametrize(
    ("net_arch", "dropout", "dtype", "training"),
    [
        ((32, 32, 16), 0.2, th.float32, True),
        ((16, 8), 0.3, th.float64, True),
        ((8,), 0.0, th.float32, True),
        ((), 0.2, th.float32, True),
        ((16, 16), 0.2, th.float32, False),
    ],
    ids=["default_like", "float64", "no_dropout", "linear", "eval_mode"],
)
def test_relu_mlp_gradients_are_bitwise_the_previous_ones(
    rng: np.random.Generator, net_arch: tuple[int, ...], dropout: float, dtype: th.dtype, training: bool
) -> None:
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=net_arch, dropout=dropout).to(dtype)
    layers = fused_gradients_module._relu_mlp_layers(discriminator)
    assert layers is not None
    z = th.as_tensor(rng.normal(size=(200, OBS_DIM + ACT_DIM)), dtype=dtype)
    alpha = th.as_tensor(rng.uniform(size=(100, 1)), dtype=dtype)
    workspace: dict[str, th.Tensor] = {}
    for call in range(3):  # the workspace is reused across calls, as in DiscriminatorTrainer
        th.manual_seed(call)
        with th.no_grad():
            expected = _previous_relu_mlp_update_grads(*layers, z, alpha, 2.0, training)
        th.manual_seed(call)
        got = fused_gradients_module._relu_mlp_update_grads(*layers, z, alpha, 2.0, training, workspace=workspace)
        for grad, ref in zip(got[0], expected[0], strict=True):
            assert th.equal(grad, ref)
        assert th.equal(got[1], expected[1]) and th.equal(got[2], expected[2])
    assert workspace  # the buffers were really reused


def test_pcg64_keep_test_has_torch_float32_keep_probability() -> None:
    p = 0.2
    threshold = math.ceil(float(np.float32(p)) * 2**24)  # k / 2**24 >= float32(p) exactly from this k on
    words = (np.array([threshold - 1, threshold, 0, 2**24 - 1], dtype=np.uint64) << 8).astype(np.uint32)
    words[:2] |= np.uint32(0xFF)  # the low 8 bits do not matter
    out = np.empty(4, dtype=np.float32)
    fused_gradients_module._pcg64_keep_fractions(words, p, out)
    np.testing.assert_array_equal(out, [0.0, 1.0, 0.0, 1.0])
    assert (np.float32((threshold - 1) / 2**24) >= np.float32(p), np.float32(threshold / 2**24) >= np.float32(p)) == (
        False,
        True,
    )
    bits = np.random.Generator(np.random.PCG64(0)).bit_generator.random_raw(500_000).view(np.uint32)
    kept = np.empty(len(bits), dtype=np.float32)
    fused_gradients_module._pcg64_keep_fractions(bits, p, kept)
    assert kept.mean() == pytest.approx(0.8, abs=4 * math.sqrt(0.16 / len(bits)))


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
def test_pcg64_masks_are_the_torch_masks_of_the_uniforms_they_stand_for(rng: np.random.Generator, dtype: th.dtype) -> None:
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(16, 8), dropout=0.3).to(dtype)
    layers = fused_gradients_module._relu_mlp_layers(discriminator)
    assert layers is not None
    half = 64
    z = th.as_tensor(rng.normal(size=(2 * half, OBS_DIM + ACT_DIM)), dtype=dtype)
    alpha = th.as_tensor(rng.uniform(size=(half, 1)), dtype=dtype)
    grads, _, _ = fused_gradients_module._relu_mlp_update_grads(
        *layers, z, alpha, 2.0, True, dropout_rng=np.random.default_rng(3)
    )
    # The same update with the torch path fed the masks' uniforms: words -> the uniforms they stand for.
    n = 3 * half * 24
    word = np.uint32 if dtype == th.float32 else np.uint64
    bits = np.random.default_rng(3).bit_generator.random_raw(-(-n * np.dtype(word).itemsize // 8)).view(word)[:n]
    uniforms = (bits >> 8) / 2**24 if word is np.uint32 else (bits >> 11) / 2**53
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(th.Tensor, "uniform_", lambda self: self.copy_(th.as_tensor(uniforms)))
        expected, _, _ = fused_gradients_module._relu_mlp_update_grads(*layers, z, alpha, 2.0, True)
    for grad, ref in zip(grads, expected, strict=True):
        assert th.equal(grad, ref)


def test_pcg64_dropout_rng_trains_reproducibly_on_its_own_stream(rng: np.random.Generator) -> None:
    expert, policy = _gaussians(rng, 600, 1.0), _gaussians(rng, 400, -1.0)
    params = {}
    for name, option, seed in (("a", "pcg64", 0), ("b", "pcg64", 0), ("torch", "torch", 0), ("seed1", "pcg64", 1)):
        th.manual_seed(1234)
        trainer = _small_trainer(expert, seed=seed, dropout_rng=option)
        stats = trainer.train(*policy)
        assert np.isfinite(list(stats.values())).all()
        params[name] = th.cat([p.detach().flatten() for p in trainer.discriminator.parameters()])
    assert th.equal(params["a"], params["b"])
    assert not th.equal(params["a"], params["torch"]) and not th.equal(params["a"], params["seed1"])


def test_bf16_compute_dtype_is_close_to_the_exact_update(rng: np.random.Generator) -> None:
    th.manual_seed(0)
    discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(64, 64, 32), dropout=0.2)
    layers = fused_gradients_module._relu_mlp_layers(discriminator)
    assert layers is not None
    z = th.as_tensor(rng.normal(size=(512, OBS_DIM + ACT_DIM)), dtype=th.float32)
    alpha = th.as_tensor(rng.uniform(size=(256, 1)), dtype=th.float32)
    th.manual_seed(5)
    exact = fused_gradients_module._relu_mlp_update_grads(*layers, z, alpha, 2.0, True)
    th.manual_seed(5)
    bf16 = fused_gradients_module._relu_mlp_update_grads(*layers, z, alpha, 2.0, True, compute_dtype=th.bfloat16)
    for grad, ref in zip(bf16[0], exact[0], strict=True):
        assert grad.dtype == th.float32
        # bf16 keeps 8 bits and the two loss terms partly cancel (worst here: a bias gradient, ~11 % off); the output
        # bias's gradient is exactly 0 in both (the ±1 / half weights sum to 0)
        if ref.norm() > 0:
            assert th.nn.functional.cosine_similarity(grad.flatten(), ref.flatten(), dim=0) >= 0.98
    flat_bf16, flat_exact = th.cat([g.flatten() for g in bf16[0]]), th.cat([g.flatten() for g in exact[0]])
    assert 0 < (flat_bf16 - flat_exact).norm() <= 0.05 * flat_exact.norm()  # another computation, close
    th.testing.assert_close(bf16[1], exact[1], rtol=0.02, atol=0.02)
    th.testing.assert_close(bf16[2], exact[2], rtol=0.03, atol=1e-3)


def test_speed_options_are_validated(rng: np.random.Generator) -> None:
    expert = _gaussians(rng, 300, 1.0)
    with pytest.raises(ValueError, match="dropout_rng must be"):
        _small_trainer(expert, dropout_rng="mt19937")
    with pytest.raises(ValueError, match="compute_dtype must be"):
        _small_trainer(expert, compute_dtype="float16")
    trainer = _small_trainer(expert, compute_dtype="bfloat16", dropout_rng="pcg64")
    assert trainer.compute_dtype is th.bfloat16
    assert np.isfinite(list(trainer.train(*_gaussians(rng, 300, -1.0)).values())).all()
    tanh = DiscriminatorTrainer(
        WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(8,), activation_fn=nn.Tanh),
        *expert,
        batch_size=64,
        compute_dtype="bfloat16",
    )
    with pytest.raises(ValueError, match="need the hand-written path"):
        tanh.train(*_gaussians(rng, 100, -1.0))


def test_relu_mlp_layers_recognises_only_relu_mlps() -> None:
    assert (
        fused_gradients_module._relu_mlp_layers(WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(8, 8), dropout=0.1))
        is not None
    )
    assert fused_gradients_module._relu_mlp_layers(WGANGPDiscriminator(OBS_DIM, ACT_DIM, activation_fn=nn.Tanh)) is None
    assert fused_gradients_module._relu_mlp_layers(WGANGPDiscriminator(OBS_DIM, ACT_DIM, activation_fn=nn.LeakyReLU)) is None


@pytest.mark.parametrize("activation_fn", [nn.ReLU, nn.Tanh])
def test_trainer_hand_written_path_matches_autograd_path(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch, activation_fn: type[nn.Module]
) -> None:
    expert = _gaussians(rng, 600, 1.0)
    batches = [_gaussians(rng, 400, -1.0), _gaussians(rng, 300, -0.5)]
    calls = []
    real = fused_gradients_module._relu_mlp_update_grads
    monkeypatch.setattr(
        discriminator_trainer_module,
        "_relu_mlp_update_grads",
        lambda *args, **kwargs: calls.append(1) or real(*args, **kwargs),
    )
    results = {}
    for fused in (True, False):
        th.manual_seed(1234)
        discriminator = WGANGPDiscriminator(OBS_DIM, ACT_DIM, net_arch=(32, 32), activation_fn=activation_fn)
        discriminator.fit_input_normalization(*expert)
        trainer = DiscriminatorTrainer(discriminator, *expert, n_epochs=3, batch_size=256, device="cpu", seed=0)
        trainer.fused_relu_gradients = fused
        stats = [trainer.train(*batch) for batch in batches]
        results[fused] = stats, th.cat([p.detach().flatten() for p in trainer.discriminator.parameters()])
    # Only the ReLU discriminator with fused_relu_gradients takes the hand-written path: 3 epochs x (4 + 3) updates.
    assert len(calls) == (21 if activation_fn is nn.ReLU else 0)
    (stats_fused, params_fused), (stats_ref, params_ref) = results[True], results[False]
    th.testing.assert_close(params_fused, params_ref, rtol=1e-5, atol=1e-6)
    for fused_call, ref_call in zip(stats_fused, stats_ref, strict=True):
        assert fused_call.keys() == ref_call.keys()
        for key, value in ref_call.items():
            assert fused_call[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key


def test_matmul_precision_is_scoped_to_the_updates(rng: np.random.Generator) -> None:
    trainer = _small_trainer(_gaussians(rng, 300, 1.0))
    trainer.matmul_precision = "medium"
    seen = []
    real = fused_gradients_module._relu_mlp_update_grads

    def spy(*args: object, **kwargs: object) -> tuple[list[th.Tensor], th.Tensor, th.Tensor]:
        seen.append(th.get_float32_matmul_precision())
        return real(*args, **kwargs)  # type: ignore[arg-type]

    before = th.get_float32_matmul_precision()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(discriminator_trainer_module, "_relu_mlp_update_grads", spy)
        stats = trainer.train(*_gaussians(rng, 300, -1.0))
    assert seen and set(seen) == {"medium"}
    assert th.get_float32_matmul_precision() == before and np.isfinite(list(stats.values())).all()
    trainer.matmul_precision = "bf16"
    with pytest.raises(ValueError, match="matmul_precision must be"):
        trainer.train(*_gaussians(rng, 300, -1.0))
    assert th.get_float32_matmul_precision() == before


# --- replay memory -----------------------------------------------------------------------------------------------------


def test_replay_keeps_exactly_the_last_iterations(rng: np.random.Generator) -> None:
    replay = PolicySampleReplay(n_iterations=3)
    sizes = [5, 10, 20, 30, 40]
    for iteration, size in enumerate(sizes):
        replay.add(np.full((size, OBS_DIM), iteration), np.full((size, ACT_DIM), -iteration))
    assert replay.num_iterations == 3
    assert replay.iteration_sizes == [20, 30, 40]
    assert replay.num_samples == 90
    obs, acts = replay.arrays()
    assert set(np.unique(obs)) == {2, 3, 4}
    np.testing.assert_array_equal(obs[:, 0], -acts[:, 0])  # pairs stay aligned

    sample_obs, sample_acts = replay.sample(9000, rng)
    np.testing.assert_array_equal(sample_obs[:, 0], -sample_acts[:, 0])
    # Uniform over the union: each iteration is drawn in proportion to its size.
    fractions = [np.mean(sample_obs[:, 0] == it) for it in (2, 3, 4)]
    np.testing.assert_allclose(fractions, [20 / 90, 30 / 90, 40 / 90], atol=0.02)


def test_replay_copies_and_validates() -> None:
    replay = PolicySampleReplay(n_iterations=2)
    obs, acts = np.zeros((4, OBS_DIM)), np.zeros((4, ACT_DIM))
    replay.add(obs, acts)
    obs[:] = 5.0
    assert replay.arrays()[0].max() == 0.0
    with pytest.raises(ValueError, match="n_iterations"):
        PolicySampleReplay(n_iterations=0)
    with pytest.raises(ValueError, match="same num_samples"):
        replay.add(np.zeros((4, OBS_DIM)), np.zeros((3, ACT_DIM)))
    with pytest.raises(ValueError, match="dims changed"):
        replay.add(np.zeros((4, OBS_DIM + 1)), np.zeros((4, ACT_DIM)))
    with pytest.raises(ValueError, match="non-finite values in policy obs at rows \\[1\\]"):
        replay.add(np.array([[0.0] * OBS_DIM, [np.inf] * OBS_DIM]), np.zeros((2, ACT_DIM)))
    replay.clear()
    with pytest.raises(ValueError, match="empty"):
        replay.arrays()


def test_replay_is_preallocated_and_equals_the_concatenated_iterations(rng: np.random.Generator) -> None:
    replay = PolicySampleReplay(n_iterations=3)
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    # Growing, shrinking and tiny batches (a drop of 3 rows moves the others in many chunks).
    for size in [50, 80, 3, 200, 120, 7, 7, 300]:
        obs, acts = rng.normal(size=(size, OBS_DIM)), rng.normal(size=(size, ACT_DIM))
        replay.add(obs, acts)
        kept = [*kept, (obs, acts)][-3:]
        union_obs, union_acts = replay.arrays()
        np.testing.assert_array_equal(union_obs, np.concatenate([o for o, _ in kept]).astype(np.float32))
        np.testing.assert_array_equal(union_acts, np.concatenate([a for _, a in kept]).astype(np.float32))
        assert replay.capacity >= replay.num_samples
    assert not union_obs.flags.writeable  # a view of the memory: writing to it would corrupt later iterations

    constant = PolicySampleReplay(n_iterations=3)
    constant.add(rng.normal(size=(100, OBS_DIM)), rng.normal(size=(100, ACT_DIM)))
    block = constant.arrays()[0].base
    for _ in range(6):
        constant.add(rng.normal(size=(100, OBS_DIM)), rng.normal(size=(100, ACT_DIM)))
    assert constant.arrays()[0].base is block and constant.capacity == 300  # allocated once, never regrown
    constant.clear()
    constant.add(np.zeros((4, OBS_DIM + 1)), np.zeros((4, ACT_DIM)))  # after clear() the dims may change
    assert constant.arrays()[0].shape == (4, OBS_DIM + 1)


def test_uniform_dropout_keeps_each_element_with_probability_one_minus_p():
    th.manual_seed(0)
    drop = UniformDropout(0.2).train()
    out = drop(th.ones(200_000))
    kept = out != 0
    assert abs(kept.float().mean().item() - 0.8) < 0.005
    assert th.allclose(out[kept], th.full((int(kept.sum()),), 1 / 0.8))
    assert th.equal(drop.eval()(th.ones(10)), th.ones(10))
    # Bitwise the mask of the comparison it replaces, on the same uniforms.
    x = th.randn(1000, 64)
    state = th.get_rng_state()
    out = drop.train()(x)
    th.set_rng_state(state)
    assert th.equal(out, x * ((th.rand_like(x) >= 0.2).to(x.dtype) * (1.0 / 0.8)))
