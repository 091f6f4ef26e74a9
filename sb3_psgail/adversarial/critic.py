"""The WGAN-GP critic of (PS-)GAIL, its gradient penalty and the loop that trains it.

The critic scores an (observation, action) pair; the score is high on expert pairs
(``scores_expert_is_high``). It is trained as a Wasserstein critic with a gradient penalty, minimising

.. math::

    L(D) = \\mathbb{E}_{x \\sim \\pi_\\theta}[D(x)] - \\mathbb{E}_{x \\sim \\pi_E}[D(x)]
        + \\lambda \\, \\mathbb{E}_{\\hat x}\\left[(\\lVert \\nabla_{\\hat x} D(\\hat x) \\rVert_2 - 1)^2\\right],
    \\qquad \\hat x = \\varepsilon x_E + (1 - \\varepsilon) x_\\pi, \\quad \\varepsilon \\sim U[0, 1],

with :math:`x = (o, a)` the observation ⊕ action, :math:`\\pi_E` the expert data, :math:`\\pi_\\theta` the policy's
samples and :math:`\\lambda = 2` (PS-GAIL, both the paper and the code). :math:`-L` without the penalty,
:math:`\\mathbb{E}_{\\pi_E}[D] - \\mathbb{E}_{\\pi_\\theta}[D]`, estimates the Wasserstein-1 distance between the two
distributions (Gulrajani et al. 2017, https://arxiv.org/abs/1704.00028, Algorithm 1). How the score becomes the
policy's reward is in :mod:`sb3_psgail.adversarial.reward_wrapper`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import get_device
from torch import nn

from sb3_psgail.adversarial.sample_memory import PolicySampleReplay

#: Features whose expert standard deviation is below this are only centred, not scaled (see ``fit_input_normalization``).
_MIN_STD = 1e-6


def _check_samples(obs: np.ndarray, acts: np.ndarray, obs_dim: int, act_dim: int, what: str) -> None:
    """Raise a ValueError naming the problem if (obs, acts) are not finite (n, obs_dim), (n, act_dim) arrays."""
    if obs.ndim != 2 or acts.ndim != 2 or obs.shape[1] != obs_dim or acts.shape[1] != act_dim or len(obs) != len(acts):
        raise ValueError(
            f"{what}: expected obs (n, {obs_dim}) and acts (n, {act_dim}) with the same n, got {obs.shape} and {acts.shape}"
        )
    for name, array in (("obs", obs), ("acts", acts)):
        finite = np.isfinite(array)
        if not finite.all():
            rows = np.flatnonzero(~finite.all(axis=1))
            cols = np.flatnonzero(~finite.all(axis=0))
            raise ValueError(
                f"{what}: non-finite {name} (NaN or inf) at rows {rows[:10].tolist()} (of {len(array)}), "
                f"columns {cols[:10].tolist()}"
            )


class UniformDropout(nn.Module):
    """Inverted dropout whose mask is ``uniform >= p``: the same Bernoulli(1 - p) keep mask as ``nn.Dropout``.

    Drawing uniforms and comparing is faster on CPU than ``bernoulli_`` (about 15 % of a critic update measured
    here), and the mask is exact, not an approximation of p. The default ReLU critic's training does not call this
    module: :func:`_relu_mlp_update_grads` draws the same masks itself.

    :param p: probability of zeroing an element
    """

    def __init__(self, p: float) -> None:
        super().__init__()
        if not 0 <= p < 1:
            raise ValueError(f"dropout probability must be in [0, 1), got {p}")
        self.p = p

    def forward(self, x: th.Tensor) -> th.Tensor:
        if not self.training or self.p == 0:
            return x
        # floor(u - p) + 1 is exactly 1.0 where u >= p and 0.0 elsewhere (the sign of a float difference is exact):
        # the same mask as (u >= p).to(dtype), without bool tensors, which are slow on CPU.
        keep = th.sub(th.rand_like(x), self.p).floor_().add_(1.0).mul_(1.0 / (1.0 - self.p))
        return x * keep

    def extra_repr(self) -> str:
        return f"p={self.p}"


class WGANGPCritic(nn.Module):
    """Wasserstein critic D(o, a) of PS-GAIL: an MLP on observation ⊕ action with a scalar score, expert is high.

    Paper: https://arxiv.org/abs/1803.01044 (PS-GAIL), https://arxiv.org/abs/1704.00028 (WGAN-GP)
    Code: https://github.com/sisl/ngsim_env (hyperparameters), https://github.com/sisl/hgail (``WassersteinCritic``)

    The input first goes through a fixed affine normalisation held in buffers (so it saves and loads with
    ``state_dict``): :math:`z = \\operatorname{clip}((x - \\mu) / \\sigma, -c, c)`. It is the identity until
    :meth:`fit_input_normalization` sets :math:`\\mu, \\sigma` from the expert data and :math:`c = 10` (the original
    z-scores expert features and clips at ±10 σ). The same transform is applied to expert and policy inputs, and the
    gradient penalty is taken in the normalised space ``z``, where the original code computed it.

    :param observation_dim: size of the flat observation (66 for the driving features)
    :param action_dim: size of the flat action (2: acceleration, turn rate, both in [-1, 1])
    :param net_arch: hidden layer widths
    :param activation_fn: activation after every hidden layer
    :param dropout: dropout probability after every hidden activation (the original keeps 0.8, so 0.2); active in
        ``train()`` mode only
    """

    input_mean: th.Tensor
    input_std: th.Tensor
    input_clip: th.Tensor

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        net_arch: Sequence[int] = (128, 128, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
        dropout: float = 0.2,
    ) -> None:
        super().__init__()
        if observation_dim < 1 or action_dim < 1:
            raise ValueError(f"observation_dim and action_dim must be >= 1, got {observation_dim} and {action_dim}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        self.observation_dim = observation_dim
        self.action_dim = action_dim
        self.net_arch = tuple(net_arch)
        self.dropout = dropout
        layers: list[nn.Module] = []
        last = self.input_dim
        for width in self.net_arch:
            layers += [nn.Linear(last, width), activation_fn()]
            if dropout > 0:
                layers.append(UniformDropout(dropout))
            last = width
        layers.append(nn.Linear(last, 1))
        self.net = nn.Sequential(*layers)
        self.register_buffer("input_mean", th.zeros(self.input_dim))
        self.register_buffer("input_std", th.ones(self.input_dim))
        # +inf until fitted: raw inputs (e.g. 50 m lidar ranges) must not be clipped by an identity normalisation.
        self.register_buffer("input_clip", th.tensor(math.inf))

    @property
    def input_dim(self) -> int:
        """Size of observation ⊕ action."""
        return self.observation_dim + self.action_dim

    @property
    def device(self) -> th.device:
        """Device of the parameters."""
        return self.input_mean.device

    def fit_input_normalization(
        self, obs: np.ndarray, acts: np.ndarray, clip_std: float = 10.0, normalize_actions: bool = False
    ) -> None:
        """Set the input normalisation to z-score the expert data, clipped at ``±clip_std`` standard deviations.

        Features that are constant in the expert data (std < 1e-6, e.g. ``timegap_is_avail``) are only centred: dividing
        by ~0 would turn any deviation of the policy into the clip value.

        :param obs: (num_expert, obs_dim) expert observations
        :param acts: (num_expert, act_dim) expert actions
        :param clip_std: clip the z-scores at this many standard deviations (10 in the original)
        :param normalize_actions: also z-score the actions; off by default because they are already in [-1, 1],
            the original left them as they were
        """
        obs, acts = np.asarray(obs, dtype=np.float64), np.asarray(acts, dtype=np.float64)
        _check_samples(obs, acts, self.observation_dim, self.action_dim, "expert data for the critic normalisation")
        if len(obs) < 2:
            raise ValueError(f"need at least 2 expert samples to fit the normalisation, got {len(obs)}")
        if clip_std <= 0:
            raise ValueError(f"clip_std must be > 0, got {clip_std}")
        inputs = np.concatenate([obs, acts], axis=1)
        mean, std = inputs.mean(axis=0), inputs.std(axis=0)
        std[std < _MIN_STD] = 1.0
        if not normalize_actions:
            mean[self.observation_dim :], std[self.observation_dim :] = 0.0, 1.0
        self.input_mean.copy_(th.as_tensor(mean))
        self.input_std.copy_(th.as_tensor(std))
        self.input_clip.fill_(clip_std)

    def normalize_inputs(self, inputs: th.Tensor) -> th.Tensor:
        """Apply the input normalisation.

        :param inputs: (batch, input_dim) raw observation ⊕ action
        :return: (batch, input_dim) normalised inputs ``z``
        """
        return th.clamp((inputs - self.input_mean) / self.input_std, -self.input_clip, self.input_clip)

    def score_normalized(self, z: th.Tensor) -> th.Tensor:
        """Score inputs that are already normalised.

        :param z: (batch, input_dim) normalised inputs
        :return: (batch,) scores, expert is high
        """
        return self.net(z).squeeze(-1)

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        """Score raw observation ⊕ action inputs.

        :param inputs: (batch, input_dim) observation ⊕ action
        :return: (batch,) scores, expert is high
        """
        if inputs.shape[-1] != self.input_dim:
            raise ValueError(f"critic expects inputs (batch, {self.input_dim}), got {tuple(inputs.shape)}")
        return self.score_normalized(self.normalize_inputs(inputs))

    def scores_expert_is_high(self, obs: th.Tensor, acts: th.Tensor) -> th.Tensor:
        """Score (observation, action) pairs.

        :param obs: (batch, obs_dim) observations
        :param acts: (batch, act_dim) actions
        :return: (batch,) scores, higher means more expert-like
        """
        return self(th.cat([obs, acts], dim=-1))

    def predict_scores(self, obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """Score numpy (observation, action) pairs in eval mode (no dropout), without gradients, in one batch.

        The previous train/eval mode is restored afterwards.

        :param obs: (batch, obs_dim) observations
        :param acts: (batch, act_dim) actions
        :return: (batch,) float32 scores, expert is high
        """
        obs, acts = np.asarray(obs), np.asarray(acts)
        _check_samples(obs, acts, self.observation_dim, self.action_dim, "critic input")
        was_training = self.training
        self.eval()
        try:
            # inference_mode: no autograd bookkeeping at all (cheaper than no_grad); the scores are plain numbers.
            with th.inference_mode():
                inputs = th.as_tensor(np.concatenate([obs, acts], axis=1), dtype=self.input_mean.dtype, device=self.device)
                scores = self(inputs)
        finally:
            self.train(was_training)
        return scores.cpu().numpy().astype(np.float32)


def gradient_penalty(
    critic: WGANGPCritic,
    expert: th.Tensor,
    generated: th.Tensor,
    *,
    generator: th.Generator | None = None,
    alpha: th.Tensor | float | None = None,
) -> th.Tensor:
    """WGAN-GP gradient penalty, without its weight λ.

    .. math::

        GP = \\mathbb{E}_{\\hat z}\\left[(\\lVert \\nabla_{\\hat z} D(\\hat z) \\rVert_2 - 1)^2\\right],
        \\qquad \\hat z = \\alpha z_E + (1 - \\alpha) z_\\pi,

    where ``z`` are the critic's normalised inputs and α is drawn per pair from U[0, 1] unless given. The result keeps
    its graph (``create_graph=True``), so it can be back-propagated into the critic's parameters. Dropout follows the
    critic's mode (in ``train()`` mode the penalised function is the dropped-out network, as in the original).

    :param critic: the critic
    :param expert: (batch, input_dim) raw expert observation ⊕ action
    :param generated: (batch, input_dim) raw policy observation ⊕ action, same shape as ``expert``
    :param generator: torch generator (on the inputs' device) for α
    :param alpha: fixed interpolation coefficient: a float, or a (batch,) or (batch, 1) tensor
    :return: scalar tensor, the penalty
    """
    if expert.shape != generated.shape or expert.ndim != 2:
        raise ValueError(
            f"expert and generated must both be (batch, input_dim) of the same shape, got {tuple(expert.shape)} "
            f"and {tuple(generated.shape)}"
        )
    if alpha is None:
        alpha = th.rand(expert.shape[0], 1, generator=generator, device=expert.device, dtype=expert.dtype)
    elif isinstance(alpha, th.Tensor):
        alpha = alpha.reshape(-1, 1) if alpha.ndim > 0 else alpha
    z_hat = alpha * critic.normalize_inputs(expert) + (1 - alpha) * critic.normalize_inputs(generated)
    z_hat = z_hat.detach().requires_grad_(True)
    scores = critic.score_normalized(z_hat)
    (grads,) = th.autograd.grad(scores.sum(), z_hat, create_graph=True)
    # The tiny offset keeps the backward pass finite where the gradient vanishes (sqrt'(0) is infinite).
    slopes = th.sqrt(grads.pow(2).sum(dim=1) + 1e-12)
    return (slopes - 1.0).pow(2).mean()


def _relu_mlp_layers(critic: WGANGPCritic) -> tuple[list[tuple[nn.Linear, float]], nn.Linear] | None:
    """The critic's layers if its network is ``(Linear, ReLU[, UniformDropout]) * k, Linear``, else None.

    That structure is what :func:`_relu_mlp_update_grads` differentiates by hand; any other network (another
    activation, a subclass with its own ``score_normalized``) is trained through autograd.

    :param critic: the critic
    :return: ([(hidden linear, dropout probability), ...], output linear), or None
    """
    if type(critic).score_normalized is not WGANGPCritic.score_normalized:
        return None
    modules = list(critic.net)
    hidden: list[tuple[nn.Linear, float]] = []
    i = 0
    while i < len(modules) - 1:
        linear = modules[i]
        if not (isinstance(linear, nn.Linear) and linear.bias is not None) or type(modules[i + 1]) is not nn.ReLU:
            return None
        i += 2
        p = 0.0
        dropout = modules[i] if i < len(modules) else None
        if isinstance(dropout, UniformDropout):
            p = dropout.p
            i += 1
        hidden.append((linear, p))
    if i != len(modules) - 1:
        return None
    output = modules[-1]
    if not (isinstance(output, nn.Linear) and output.out_features == 1 and output.bias is not None):
        return None
    return hidden, output


def _workspace_buffer(
    workspace: dict[str, th.Tensor], name: str, shape: tuple[int, ...], dtype: th.dtype, device: th.device
) -> th.Tensor:
    """The buffer ``workspace[name]``, (re)allocated when its shape, dtype or device differs from the request.

    Reusing the update's large intermediates across updates saves their allocation and first-touch page faults
    (megabytes each at the paper's batch); the values written into them are the same as in fresh tensors.

    :param workspace: name -> buffer, kept by the caller across updates
    :param name: the buffer's name
    :param shape: its shape
    :param dtype: its dtype
    :param device: its device
    :return: the uninitialised buffer
    """
    buffer = workspace.get(name)
    if buffer is None or buffer.shape != shape or buffer.dtype != dtype or buffer.device != device:
        buffer = workspace[name] = th.empty(shape, dtype=dtype, device=device)
    return buffer


def _dropout_segments(hidden: list[tuple[nn.Linear, float]], n: int) -> list[tuple[int, int, float]]:
    """Where each hidden layer's keep mask lies in the update's one draw of dropout numbers, equal p merged.

    Order: every hidden layer of the ``n``-row scoring pass, then every hidden layer of the ``n / 2``-row
    interpolated pass (the order in which the autograd path draws them).

    :param hidden: [(hidden linear, dropout probability), ...]
    :param n: rows of the scoring pass
    :return: [(offset, size, p), ...] covering ``[0, total)`` without gaps; layers with p = 0 take no numbers
    """
    segments: list[tuple[int, int, float]] = []
    offset = 0
    for rows in (n, n // 2):
        for linear, p in hidden:
            if p > 0:
                size = rows * linear.out_features
                if segments and segments[-1][2] == p:
                    start, length, _ = segments[-1]
                    segments[-1] = (start, length + size, p)
                else:
                    segments.append((offset, size, p))
                offset += size
    return segments


def _pcg64_keep_fractions(bits: np.ndarray, p: float, out: np.ndarray) -> None:
    """Write the Bernoulli(1 - p) keep test of uniform random words into ``out`` (1.0 keep, 0.0 drop).

    A float32 uniform of torch's CPU generator is ``k / 2**24`` with ``k`` uniform on ``[0, 2**24)`` (float64:
    ``k / 2**53``); ``u >= p`` is ``k >= ceil(p * 2**24)``. With ``k`` the top 24 (53) bits of a uniform 32 (64) bit
    word ``w``, that is ``w >= ceil(p * 2**24) << 8``: the same keep probability as torch's, exactly.

    :param bits: (size,) uint32 (for float32 masks) or uint64 (otherwise) uniform words
    :param p: dropout probability
    :param out: (size,) float array receiving the keep indicator
    """
    if bits.dtype == np.uint32:
        threshold: np.integer = np.uint32(math.ceil(float(np.float32(p)) * 2**24) << 8)
    else:
        threshold = np.uint64(math.ceil(p * 2**53) << 11)
    np.greater_equal(bits, threshold, out=out)


def _dropout_keep_masks(
    segments: list[tuple[int, int, float]],
    z: th.Tensor,
    dtype: th.dtype,
    dropout_rng: np.random.Generator | None,
    ws: dict[str, th.Tensor],
) -> th.Tensor | None:
    """All keep masks of one update in one flat tensor: ``1 / (1 - p)`` where kept, 0 where dropped.

    :param segments: what :func:`_dropout_segments` returned (empty: no dropout)
    :param z: the update's (2 * half, input_dim) inputs (their dtype and device)
    :param dtype: dtype of the returned masks
    :param dropout_rng: numpy generator to draw from (see :func:`_pcg64_keep_fractions`); None: torch's global one
    :param ws: workspace of the update
    :return: (total,) masks in ``dtype``, or None without dropout
    """
    n_uniforms = sum(size for _, size, _ in segments)
    keep: th.Tensor | None = None
    if n_uniforms > 0:
        if dropout_rng is None:
            # empty(n).uniform_() is what th.rand(n) does: the same numbers, into a reused buffer.
            keep = _workspace_buffer(ws, "uniforms", (n_uniforms,), z.dtype, z.device).uniform_()
            for start, size, p in segments:
                # Exactly 1.0 where u >= p and 0.0 elsewhere, as UniformDropout's mask, in place.
                th.ge(keep[start : start + size], p, out=keep[start : start + size])
        else:
            word = np.uint32 if z.dtype == th.float32 else np.uint64
            n_words = -(-n_uniforms * np.dtype(word).itemsize // 8)
            bits = dropout_rng.bit_generator.random_raw(n_words).view(word)[:n_uniforms]
            dt_host = th.float32 if word is np.uint32 else th.float64
            keep = _workspace_buffer(ws, "keep_host", (n_uniforms,), dt_host, th.device("cpu"))
            keep_np = keep.numpy()
            for start, size, p in segments:
                _pcg64_keep_fractions(bits[start : start + size], p, keep_np[start : start + size])
            keep = keep.to(z.device, z.dtype)
        for start, size, p in segments:
            keep[start : start + size].mul_(1.0 / (1.0 - p))
        if dtype != z.dtype:  # the float32 mask (0 or 1 / (1 - p)) rounded once
            keep = _workspace_buffer(ws, "keep", (n_uniforms,), dtype, z.device).copy_(keep)
    return keep


@th.no_grad()
def _relu_mlp_update_grads(
    hidden: list[tuple[nn.Linear, float]],
    output: nn.Linear,
    z: th.Tensor,
    alpha: th.Tensor,
    gp_weight: float,
    training: bool,
    *,
    dropout_rng: np.random.Generator | None = None,
    compute_dtype: th.dtype | None = None,
    workspace: dict[str, th.Tensor] | None = None,
) -> tuple[list[th.Tensor], th.Tensor, th.Tensor]:
    """Parameter gradients of one WGAN-GP critic update, by hand, for a ReLU MLP (no autograd, no double backward).

    Computes what ``loss.backward()`` computes in :meth:`CriticTrainer._autograd_update` for
    ``loss = mean(D(z_gen)) - mean(D(z_expert)) + gp_weight * gradient_penalty`` and returns the same gradients up
    to floating-point rounding. Exact because a ReLU network is piecewise linear: with ``c_l`` the combined
    ReLU-and-dropout mask of hidden layer ``l`` (``1 / (1 - p)`` where kept and active, else 0), the input gradient
    is ``g = δ_0 W_0`` with ``δ_l = c_l ⊙ (δ_{l+1} W_{l+1})``, ``δ_out = 1``; it is linear in each weight matrix and
    does not depend on the biases (the derivative of the masks is 0 almost everywhere, which is also what autograd
    uses for ReLU), so the penalty's gradient is a second, linear back-propagation of ``∂GP/∂g`` through the same
    chain. That needs 6 matrix products per hidden layer instead of autograd's double backward through the graph of
    the first backward, which also back-propagates zeros through the forward pass.

    The dropout masks are drawn from torch's global generator in the order the autograd path draws them (every
    hidden layer of the 2·half scoring pass, then every hidden layer of the half interpolated pass), from one
    uniform draw, which yields the same numbers as the separate calls; the keep test ``u >= p`` is done by
    ``th.ge`` into a float buffer (the same 1.0 / 0.0 as ``UniformDropout``'s ``floor(u - p) + 1``, without bool
    tensors, which are slow on CPU), scaled in place. ``workspace`` only changes where the intermediates are
    stored, not their values.

    :param hidden: [(hidden linear, dropout probability), ...] from :func:`_relu_mlp_layers`
    :param output: the output linear (one unit)
    :param z: (2 * half, input_dim) normalised inputs, expert half first
    :param alpha: (half, 1) interpolation coefficients of the gradient penalty
    :param gp_weight: λ
    :param training: whether dropout is on (the critic's mode)
    :param dropout_rng: draw the keep masks from this numpy generator's raw bits (see
        :func:`_pcg64_keep_fractions`) instead of torch's global generator: the same distribution, another stream
    :param compute_dtype: dtype of the matrix products' operands and of the activations and masks (e.g.
        ``th.bfloat16``); None: ``z``'s dtype (exact). The parameters, the returned gradients, the penalty and its
        derivative stay in ``z``'s dtype; a lower precision CHANGES THE MATHS (gradients rounded to it)
    :param workspace: buffers for the intermediates, kept by the caller across updates (None: fresh tensors); the
        returned weight gradients live in it until the next call
    :return: gradients in the order of [hidden weights and biases..., output weight, output bias], the (2 * half,)
        scores and the penalty (without λ)
    """
    n = z.shape[0]
    half = n // 2
    dtype = z.dtype if compute_dtype is None else compute_dtype
    exact = dtype == z.dtype
    ws: dict[str, th.Tensor] = {} if workspace is None else workspace

    def buf(name: str, *shape: int, dt: th.dtype = dtype) -> th.Tensor:
        return _workspace_buffer(ws, name, shape, dt, z.device)

    z_hat = alpha * z[:half] + (1 - alpha) * z[half:]
    segments = _dropout_segments(hidden, n) if training else []
    keep = _dropout_keep_masks(segments, z, dtype, dropout_rng, ws)

    # Operands of the matrix products (the parameters themselves when exact).
    weights_c = [linear.weight.to(dtype) for linear, _ in hidden] + [output.weight.to(dtype)]
    biases_c = [linear.bias.to(dtype) for linear, _ in hidden] + [output.bias.to(dtype)]

    def forward(x: th.Tensor, name: str, offset: int) -> tuple[list[th.Tensor], list[th.Tensor], int]:
        inputs, masks = [], []
        for layer, (linear, p) in enumerate(hidden):
            inputs.append(x)
            a = th.addmm(
                biases_c[layer], x, weights_c[layer].t(), out=buf(f"{name}_a{layer}", x.shape[0], linear.out_features)
            )
            if keep is not None and p > 0:
                k = keep[offset : offset + a.numel()].view_as(a)
                offset += a.numel()
            else:
                k = th.ones_like(a)
            # keep where a > 0, else 0
            mask = th.ops.aten.threshold_backward.grad_input(k, a, 0.0, grad_input=buf(f"{name}_c{layer}", *a.shape))
            masks.append(mask)
            x = a.mul_(mask)
        inputs.append(x)
        return inputs, masks, offset

    # Scoring pass on expert ⊕ policy, then its backward for mean(D(gen)) - mean(D(expert)).
    h, c, offset = forward(z.to(dtype), "score", 0)
    scores = th.addmm(biases_c[-1], h[-1], weights_c[-1].t()).squeeze(-1).to(z.dtype)
    n_layers = len(weights_c)
    w_out = output.weight  # the broadcast products with the one-unit output layer stay in z's dtype
    r = th.full((n, 1), 1.0 / half, device=z.device, dtype=z.dtype)
    r[:half] = -1.0 / half
    grad_w: list[th.Tensor] = [th.empty(0)] * n_layers
    grad_b: list[th.Tensor] = [th.empty(0)] * n_layers
    d_a = r
    for layer in range(n_layers - 1, -1, -1):
        if layer == n_layers - 1:  # d_a = r: the ±1 / half weights stay in z's dtype
            grad_w[layer] = th.mm(d_a.t(), h[layer].to(z.dtype), out=buf("grad_w_out", 1, h[layer].shape[1], dt=z.dtype))
        else:
            grad_w[layer] = th.mm(d_a.t(), h[layer], out=buf(f"grad_w{layer}", d_a.shape[1], h[layer].shape[1]))
            grad_w[layer] = grad_w[layer].to(z.dtype)
        grad_b[layer] = d_a.sum(dim=0).to(z.dtype)
        if layer > 0:
            if layer == n_layers - 1:
                # The output layer's (n, 1) @ (1, width) product is a broadcast multiplication.
                d_a = th.mul(d_a, w_out, out=buf("d_a_out", n, w_out.shape[1], dt=z.dtype))
                d_a = d_a.mul_(c[layer - 1]) if exact else buf("d_a_out_c", *d_a.shape).copy_(d_a).mul_(c[layer - 1])
            else:
                d_a = th.mm(d_a, weights_c[layer], out=buf(f"d_a{layer}", n, weights_c[layer].shape[1])).mul_(c[layer - 1])

    # Gradient penalty on the interpolates: input gradient g, then ∂GP/∂W through the linear chain that made g.
    _, c_hat, _ = forward(z_hat.to(dtype), "penalty", offset)
    deltas = [th.empty(0)] * n_layers
    delta = th.ones(half, 1, device=z.device, dtype=dtype)
    deltas[-1] = delta
    for layer in range(n_layers - 1, 0, -1):
        if layer == n_layers - 1:
            delta = th.mul(c_hat[layer - 1], weights_c[layer], out=buf("delta_out", half, w_out.shape[1]))
        else:
            delta = th.mm(delta, weights_c[layer], out=buf(f"delta{layer}", half, weights_c[layer].shape[1]))
            delta = delta.mul_(c_hat[layer - 1])
        deltas[layer - 1] = delta
    if n_layers == 1:
        g = output.weight.expand(half, -1)  # (half, input_dim)
    else:
        g = th.mm(delta, weights_c[0], out=buf("g", half, weights_c[0].shape[1])).to(z.dtype)  # (half, input_dim)
    # The tiny offset keeps sqrt finite where the gradient vanishes, as in gradient_penalty().
    slopes = th.sqrt(g.pow(2).sum(dim=1) + 1e-12)
    penalty = (slopes - 1.0).pow(2).mean()
    d_g = (g * ((slopes - 1.0) / slopes * (2.0 * gp_weight / half)).unsqueeze(1)).to(dtype)
    for layer in range(n_layers):
        grad_w[layer] = grad_w[layer].add_(th.mm(deltas[layer].t(), d_g).to(z.dtype))
        if layer < n_layers - 1:
            d_g = th.mm(d_g, weights_c[layer].t(), out=buf(f"d_g{layer}", half, weights_c[layer].shape[0])).mul_(c_hat[layer])
    grads = []
    for w, b in zip(grad_w, grad_b, strict=True):
        grads += [w, b]
    return grads, scores, penalty


@contextlib.contextmanager
def _float32_matmul_precision(precision: str | None) -> Iterator[None]:
    """Set ``th.set_float32_matmul_precision(precision)`` inside the block and restore the previous value (None: no-op).

    :param precision: "highest", "high" or "medium", or None
    """
    if precision is None:
        yield
        return
    if precision not in ("highest", "high", "medium"):
        raise ValueError(f"matmul_precision must be 'highest', 'high', 'medium' or None, got {precision!r}")
    previous = th.get_float32_matmul_precision()
    th.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        th.set_float32_matmul_precision(previous)


def compute_critic_stats(
    scores_expert: th.Tensor, scores_gen: th.Tensor, penalty: th.Tensor, loss: th.Tensor, grad_norm: th.Tensor
) -> dict[str, th.Tensor]:
    """Statistics of one critic update, as detached tensors (kept on the device: no sync per update).

    :param scores_expert: (half_batch,) scores of the expert half
    :param scores_gen: (half_batch,) scores of the policy half
    :param penalty: scalar gradient penalty, without λ
    :param loss: scalar total loss
    :param grad_norm: scalar L2 norm of the parameter gradients before clipping
    :return: ``critic/...`` key -> scalar tensor
    """
    expert_mean, gen_mean = scores_expert.detach().mean(), scores_gen.detach().mean()
    return {
        "critic/loss": loss.detach(),
        "critic/gradient_penalty": penalty.detach(),
        "critic/wasserstein": expert_mean - gen_mean,
        "critic/score_expert_mean": expert_mean,
        "critic/score_gen_mean": gen_mean,
        "critic/grad_norm": grad_norm.detach(),
    }


class CriticTrainer:
    """Trains a :class:`WGANGPCritic` once per policy iteration on expert data and replayed policy samples.

    Paper: https://arxiv.org/abs/1803.01044 (PS-GAIL, critic paragraph of the experiments)
    Code: https://github.com/sisl/hgail (``Critic.train``, ``CriticDataset.batches``)

    **What an epoch is.** As in the original ``CriticDataset``: one epoch is as many updates as it takes to see as
    many policy samples as the current iteration brought, ``ceil(num_new / (batch_size / 2))`` updates. Each
    update uses ``batch_size / 2`` policy pairs drawn uniformly, with replacement, from the union of the replay
    memory (the last ``n_replay_iterations`` iterations) and ``batch_size / 2`` expert pairs taken in order from a
    shuffled copy of the expert data, reshuffled whenever it runs out. With 10 000 new samples and the default batch
    of 2000 that is 10 updates per epoch, 400 per :meth:`train` call. The critic is in ``train()`` mode (dropout on)
    during the updates and is left in ``eval()`` mode afterwards, ready to score rewards.

    Cost: an update (1000 + 1000 pairs, 68 inputs, default network) takes 17-18 ms of CPU time on one core of the
    shared Xeon it was measured on under heavy load with the default hand-written gradients, against 24-28 ms through
    autograd and the double backward (``benchmarks/results/critic_update.json``). Of the hand-written update's CPU
    time (``benchmarks/results/critic_speed.json``), about half is matrix products and a quarter torch's CPU
    generator drawing the 960 000 dropout uniforms. ``dropout_rng="pcg64"`` (same distribution, another stream) and
    ``compute_dtype="bfloat16"`` (changes the maths) cut those; ``n_batches_per_epoch`` and ``matmul_precision``
    trade fidelity for speed too (``benchmarks/results/critic_options.json``, ``critic_options_dtype_rng.json``).

    Per update: the loss in the module docstring, ``loss.backward()``, gradient clipping to a global norm of
    ``max_grad_norm`` (the original code's ``critic_grad_rescale = 40``), one optimizer step.

    Reproducibility: given ``seed``, the batches, the interpolation coefficients and the dropout masks are the same
    from run to run (bitwise on CPU). Dropout draws from torch's global generator, so each :meth:`train` call forks
    it and seeds it from this trainer's generator, then restores it: training does not disturb anyone else's
    random stream. With ``dropout_rng="pcg64"`` the masks come from a numpy PCG64 stream seeded from the same
    generator, equally reproducible.

    :param critic: the critic to train; moved to ``device``
    :param expert_obs: (num_expert, obs_dim) expert observations (raw features: the critic normalises them)
    :param expert_acts: (num_expert, act_dim) expert actions, in the policy's [-1, 1] units
    :param n_epochs: epochs per :meth:`train` call (40 in PS-GAIL)
    :param n_batches_per_epoch: updates per epoch; None (default) sizes the epoch as the original does, from the
        number of new samples (see above). A fixed small number trades fidelity for speed: the cost of a call is
        ``n_epochs * n_batches_per_epoch`` updates
    :param batch_size: pairs per update, half expert and half policy (2000; the original code's ``critic_batch_size``
        of 1000 is the size of each half)
    :param gp_weight: λ, the weight of the gradient penalty (2 in PS-GAIL)
    :param optimizer_class: optimizer class (Adam in the paper text, RMSprop in the original code)
    :param optimizer_kwargs: optimizer keyword arguments; ``lr`` defaults to 4e-4
    :param max_grad_norm: clip the global gradient norm to this value (None: no clipping)
    :param n_replay_iterations: policy iterations kept in the replay memory (3; 1 trains on the latest samples only)
    :param action_space: if given, policy actions are clipped to its bounds before training (the env applies the
        clipped action and :class:`~sb3_psgail.adversarial.reward_wrapper.VecCriticReward` scores it; SB3's rollout
        buffer stores the unclipped Gaussian sample), and expert actions outside the bounds raise a ValueError
    :param device: torch device ("auto": CUDA when available)
    :param seed: seed of the trainer's generator (None: nondeterministic)
    :param logger: SB3 logger to record the statistics to, one mean per :meth:`train` call
    :param dropout_rng: where the hand-written ReLU path draws its dropout keep masks: ``"torch"`` (default) torch's
        global generator (forked and seeded per call, the same masks as the autograd path), or ``"pcg64"`` numpy's
        PCG64 raw bits seeded from this trainer's generator, compared with a 24-bit threshold (the resolution of a
        float32 uniform): the same Bernoulli(1 - p) distribution exactly, another random stream, about 3x cheaper to
        draw on CPU (``benchmarks/results/critic_speed.json``). Training stays reproducible given ``seed``
    :param compute_dtype: dtype of the operands of the hand-written path's matrix products, its activations and
        masks: None (default, the parameters' dtype: exact) or ``"bfloat16"`` (bf16 units, e.g. AMX on recent Xeons;
        the parameters, Adam and the penalty's derivative stay float32, the gradients are rounded to bf16). THIS
        CHANGES THE MATHS, an opt-in; its effect on learning is measured in ``benchmarks/results/critic_options.json``
    """

    def __init__(
        self,
        critic: WGANGPCritic,
        expert_obs: np.ndarray,
        expert_acts: np.ndarray,
        *,
        n_epochs: int = 40,
        n_batches_per_epoch: int | None = None,
        batch_size: int = 2000,
        gp_weight: float = 2.0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float | None = 40.0,
        n_replay_iterations: int = 3,
        action_space: spaces.Box | None = None,
        device: th.device | str = "auto",
        seed: int | None = None,
        logger: Logger | None = None,
        dropout_rng: str = "torch",
        compute_dtype: str | th.dtype | None = None,
    ) -> None:
        if n_epochs < 1:
            raise ValueError(f"n_epochs must be >= 1, got {n_epochs}")
        if n_batches_per_epoch is not None and n_batches_per_epoch < 1:
            raise ValueError(f"n_batches_per_epoch must be >= 1 or None, got {n_batches_per_epoch}")
        if batch_size < 2 or batch_size % 2 != 0:
            raise ValueError(f"batch_size must be an even number >= 2 (half expert, half policy), got {batch_size}")
        if gp_weight < 0:
            raise ValueError(f"gp_weight must be >= 0, got {gp_weight}")
        if dropout_rng not in ("torch", "pcg64"):
            raise ValueError(f"dropout_rng must be 'torch' or 'pcg64', got {dropout_rng!r}")
        if isinstance(compute_dtype, str):
            if compute_dtype not in ("bfloat16", "float32"):
                raise ValueError(f"compute_dtype must be None, 'bfloat16' or 'float32', got {compute_dtype!r}")
            compute_dtype = getattr(th, compute_dtype)
        if compute_dtype not in (None, th.bfloat16, th.float32):
            raise ValueError(f"compute_dtype must be None, 'bfloat16' or 'float32', got {compute_dtype!r}")
        if max_grad_norm is not None and max_grad_norm <= 0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {max_grad_norm}")
        expert_obs, expert_acts = np.asarray(expert_obs), np.asarray(expert_acts)
        _check_samples(expert_obs, expert_acts, critic.observation_dim, critic.action_dim, "expert data")
        if len(expert_obs) == 0:
            raise ValueError("expert data is empty")
        if action_space is not None:
            outside = (expert_acts < action_space.low - 1e-6) | (expert_acts > action_space.high + 1e-6)
            if outside.any():
                row, col = np.argwhere(outside)[0]
                raise ValueError(
                    f"expert action {expert_acts[row, col]} at row {row}, column {col} is outside the action bounds "
                    f"[{action_space.low[col]}, {action_space.high[col]}] ({int(outside.any(axis=1).sum())} rows in all)"
                )
        self.n_epochs = n_epochs
        self.n_batches_per_epoch = n_batches_per_epoch
        self.batch_size = batch_size
        self.gp_weight = gp_weight
        self.max_grad_norm = max_grad_norm
        self.action_space = action_space
        self.logger = logger
        self.device = get_device(device)
        self.critic = critic.to(self.device)
        self.optimizer = optimizer_class(self.critic.parameters(), **{"lr": 4e-4, **(optimizer_kwargs or {})})
        self.replay = PolicySampleReplay(n_replay_iterations)
        self.generator = th.Generator(device=self.device)
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(seed)
        self._dtype = self.critic.input_mean.dtype
        self._expert_inputs = th.as_tensor(
            np.concatenate([expert_obs, expert_acts], axis=1), dtype=self._dtype, device=self.device
        )  # (num_expert, input_dim)
        self._expert_perm = th.empty(0, dtype=th.long, device=self.device)
        self._expert_pos = 0
        self._n_updates = 0
        self.dropout_rng = dropout_rng
        self.compute_dtype: th.dtype | None = compute_dtype
        # Intermediates of the hand-written update, reused across updates and calls (see _relu_mlp_update_grads).
        self._workspace: dict[str, th.Tensor] = {}

    @property
    def num_expert(self) -> int:
        """Number of expert pairs."""
        return self._expert_inputs.shape[0]

    @property
    def n_updates(self) -> int:
        """Critic updates done so far, over all :meth:`train` calls."""
        return self._n_updates

    def set_logger(self, logger: Logger) -> None:
        """Record the statistics of later :meth:`train` calls to ``logger``.

        :param logger: SB3 logger
        """
        self.logger = logger

    def _expert_indices(self, n: int) -> th.Tensor:
        """Next ``n`` indices of the shuffled expert data, reshuffling each time it runs out.

        :param n: number of indices
        :return: (n,) long tensor on the device
        """
        pieces = []
        while n > 0:
            if self._expert_pos >= len(self._expert_perm):
                self._expert_perm = th.randperm(self.num_expert, generator=self.generator, device=self.device)
                self._expert_pos = 0
            take = min(n, len(self._expert_perm) - self._expert_pos)
            pieces.append(self._expert_perm[self._expert_pos : self._expert_pos + take])
            self._expert_pos += take
            n -= take
        return th.cat(pieces)

    #: Train a ReLU-MLP critic with :func:`_relu_mlp_update_grads` (the same gradients as autograd up to rounding,
    #: 1.3-1.4x faster on CPU, see ``benchmarks/critic_update.py``); False: autograd and the double backward, the
    #: reference formulation.
    fused_relu_gradients: bool = True
    #: ``th.set_float32_matmul_precision`` during the updates, restored afterwards; None (default) leaves torch's
    #: setting ("highest" unless changed). "medium" lets float32 matrix products run on bfloat16 units (AMX on recent
    #: Xeons: 2-3x faster products alone, ~1e-2 relative error, but only ~2 % less CPU per train call measured on the
    #: loaded 2-core machine, held-out separation unchanged): this CHANGES THE MATHS, an opt-in; measured in
    #: ``benchmarks/results/critic_options.json``.
    matmul_precision: str | None = None

    def _autograd_update(
        self, x_expert: th.Tensor, x_gen: th.Tensor, alpha: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Set the parameter gradients of one update through autograd (the reference formulation).

        :param x_expert: (half, input_dim) raw expert inputs
        :param x_gen: (half, input_dim) raw policy inputs
        :param alpha: (half, 1) interpolation coefficients of the gradient penalty
        :return: the (2 * half,) scores, expert first, the penalty without λ and the loss
        """
        half = x_expert.shape[0]
        # One forward pass for both halves; dropout masks stay independent per row.
        scores = self.critic(th.cat([x_expert, x_gen]))
        penalty = gradient_penalty(self.critic, x_expert, x_gen, alpha=alpha)
        loss = scores[half:].mean() - scores[:half].mean() + self.gp_weight * penalty
        loss.backward()
        return scores, penalty, loss

    def _relu_mlp_update(
        self,
        layers: tuple[list[tuple[nn.Linear, float]], nn.Linear],
        x_expert: th.Tensor,
        x_gen: th.Tensor,
        alpha: th.Tensor,
        dropout_rng: np.random.Generator | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Set the parameter gradients of one update by hand (:func:`_relu_mlp_update_grads`); see :meth:`_autograd_update`.

        :param layers: what :func:`_relu_mlp_layers` returned for the critic
        :param x_expert: (half, input_dim) raw expert inputs
        :param x_gen: (half, input_dim) raw policy inputs
        :param alpha: (half, 1) interpolation coefficients of the gradient penalty
        :param dropout_rng: numpy generator of the dropout masks (``dropout_rng="pcg64"``), None: torch's
        :return: the (2 * half,) scores, expert first, the penalty without λ and the loss
        """
        hidden, output = layers
        half = x_expert.shape[0]
        with th.no_grad():
            z = self.critic.normalize_inputs(th.cat([x_expert, x_gen]))
            grads, scores, penalty = _relu_mlp_update_grads(
                hidden,
                output,
                z,
                alpha,
                self.gp_weight,
                training=self.critic.training,
                dropout_rng=dropout_rng,
                compute_dtype=self.compute_dtype,
                workspace=self._workspace,
            )
            params = [p for linear, _ in hidden for p in (linear.weight, linear.bias)] + [output.weight, output.bias]
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad
            loss = scores[half:].mean() - scores[:half].mean() + self.gp_weight * penalty
        return scores, penalty, loss

    def train(self, gen_obs: np.ndarray, gen_acts: np.ndarray) -> dict[str, float]:
        """Add one iteration of policy samples to the replay memory and train the critic for ``n_epochs`` epochs.

        :param gen_obs: (num_new, obs_dim) observations of the policy's latest rollout (raw features)
        :param gen_acts: (num_new, act_dim) actions taken at them
        :return: ``critic/...`` key -> mean over this call's updates, measured on the training batches (dropout on)
            before each step; ``critic/n_updates`` is the running total
        """
        gen_obs, gen_acts = np.asarray(gen_obs), np.asarray(gen_acts)
        _check_samples(gen_obs, gen_acts, self.critic.observation_dim, self.critic.action_dim, "policy samples")
        if len(gen_obs) == 0:
            raise ValueError("policy samples are empty")
        if self.action_space is not None:
            # The env applies, and VecCriticReward scores, the clipped action: the critic must learn on the same one.
            gen_acts = np.clip(gen_acts, self.action_space.low, self.action_space.high)
        self.replay.add(gen_obs, gen_acts)
        union_obs, union_acts = self.replay.arrays()
        gen_inputs = th.as_tensor(np.concatenate([union_obs, union_acts], axis=1), dtype=self._dtype, device=self.device)

        # Draw every index and interpolation coefficient of the call up front: fewer small kernel launches per update.
        half = self.batch_size // 2
        n_batches = self.n_batches_per_epoch if self.n_batches_per_epoch is not None else math.ceil(len(gen_obs) / half)
        n_updates = self.n_epochs * n_batches
        gen_idx = th.randint(0, len(gen_inputs), (n_updates, half), generator=self.generator, device=self.device)
        expert_idx = self._expert_indices(n_updates * half).view(n_updates, half)
        alphas = th.rand(n_updates, half, 1, generator=self.generator, device=self.device, dtype=self._dtype)
        dropout_seed = int(th.randint(0, 2**62, (1,), generator=self.generator, device=self.device).item())

        # A ReLU MLP (the default critic) is differentiated by hand, without autograd's double backward.
        relu_mlp = _relu_mlp_layers(self.critic) if self.fused_relu_gradients else None
        if relu_mlp is None and (self.dropout_rng != "torch" or self.compute_dtype not in (None, self._dtype)):
            raise ValueError(
                f"dropout_rng={self.dropout_rng!r} and compute_dtype={self.compute_dtype} need the hand-written path of a "
                "ReLU MLP critic (fused_relu_gradients and (Linear, ReLU[, dropout]) layers); this critic is trained "
                "through autograd: leave them at 'torch' and None"
            )
        # dropout_rng="pcg64": a numpy stream seeded from the trainer's generator, so training stays reproducible.
        mask_rng = np.random.Generator(np.random.PCG64(dropout_seed)) if self.dropout_rng == "pcg64" else None
        fork_devices = [self.device] if self.device.type == "cuda" else []
        stats: list[dict[str, th.Tensor]] = []
        self.critic.train()
        with (
            th.random.fork_rng(devices=fork_devices, device_type=self.device.type),
            _float32_matmul_precision(self.matmul_precision),
        ):
            # Seed only the generator(s) that were forked, so that no other device's stream changes.
            th.random.default_generator.manual_seed(dropout_seed)
            if self.device.type == "cuda":
                with th.cuda.device(self.device):
                    th.cuda.manual_seed(dropout_seed)
            for update in range(n_updates):
                # index_select: the same rows as x[idx], about 4x faster on CPU.
                x_expert = th.index_select(self._expert_inputs, 0, expert_idx[update])  # (half, input_dim)
                x_gen = th.index_select(gen_inputs, 0, gen_idx[update])  # (half, input_dim)
                self.optimizer.zero_grad(set_to_none=True)
                if relu_mlp is not None:
                    scores, penalty, loss = self._relu_mlp_update(relu_mlp, x_expert, x_gen, alphas[update], mask_rng)
                else:
                    scores, penalty, loss = self._autograd_update(x_expert, x_gen, alphas[update])
                scores_expert, scores_gen = scores[:half], scores[half:]
                grad_norm = th.nn.utils.clip_grad_norm_(
                    self.critic.parameters(), self.max_grad_norm if self.max_grad_norm is not None else math.inf
                )
                self.optimizer.step()
                stats.append(compute_critic_stats(scores_expert, scores_gen, penalty, loss, grad_norm))
        # Scoring rewards happens next, and it must be deterministic (no dropout).
        self.critic.eval()
        self._n_updates += n_updates

        # A single device -> host copy for the whole call.
        keys = list(stats[0])
        means = th.stack([th.stack([s[k] for s in stats]) for k in keys]).mean(dim=1).cpu().numpy()
        result = {key: float(value) for key, value in zip(keys, means, strict=True)}
        if not np.isfinite(means).all():
            raise FloatingPointError(
                f"critic training diverged: non-finite statistics {result} after {self._n_updates} updates "
                "(inputs were checked finite; try a lower learning rate or a smaller max_grad_norm)"
            )
        result["critic/n_updates"] = float(self._n_updates)
        if self.logger is not None:
            for key, value in result.items():
                self.logger.record(key, value, exclude="tensorboard" if key == "critic/n_updates" else None)
        return result

    def state_dict(self) -> dict[str, Any]:
        """Critic, optimizer, update counter and generator state, for ``th.save`` (the replay memory is not saved).

        :return: state dictionary
        """
        return {
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "n_updates": self._n_updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        :param state: state dictionary
        """
        self.critic.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._n_updates = int(state["n_updates"])
        self.generator.set_state(state["generator"])
        self._expert_perm = th.empty(0, dtype=th.long, device=self.device)
        self._expert_pos = 0

    def training_state(self) -> dict[str, Any]:
        """What the next :meth:`train` call draws from beyond :meth:`state_dict`: the replay memory, the position in
        the shuffled expert data and the generator, so that a resumed training continues exactly (on CPU tensors).

        :return: picklable state for :meth:`set_training_state`
        """
        return {
            "replay": self.replay.get_state(),
            "expert_perm": self._expert_perm.cpu(),
            "expert_pos": self._expert_pos,
            "generator": self.generator.get_state(),
            "n_updates": self._n_updates,
        }

    def set_training_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`training_state` returned (the expert data must be the same as when it was taken).

        :param state: state dictionary
        """
        perm = state["expert_perm"]
        if len(perm) not in (0, self.num_expert):
            raise ValueError(
                f"the saved critic trainer state was taken over {len(perm)} expert pairs, this trainer has {self.num_expert}: "
                "give the same demonstrations to resume exactly"
            )
        self.replay.set_state(state["replay"])
        self._expert_perm = perm.to(self.device)
        self._expert_pos = int(state["expert_pos"])
        self.generator.set_state(state["generator"])
        self._n_updates = int(state["n_updates"])
