"""Hand-written parameter gradients of one WGAN-GP update for a ReLU-MLP discriminator (no autograd double backward).

:class:`~sb3_psgail.adversarial.discriminator.trainer.DiscriminatorTrainer` uses them for the default discriminator
(``fused_relu_gradients``); they equal autograd's up to floating-point rounding (``tests/adversarial/test_critic.py``).
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
from torch import nn

from sb3_psgail.adversarial.discriminator.network import UniformDropout, WGANGPDiscriminator


def _relu_mlp_layers(discriminator: WGANGPDiscriminator) -> tuple[list[tuple[nn.Linear, float]], nn.Linear] | None:
    """The discriminator's layers if its network is ``(Linear, ReLU[, UniformDropout]) * k, Linear``, else None.

    That structure is what :func:`_relu_mlp_update_grads` differentiates by hand; any other network (another
    activation, a subclass with its own ``score_normalized``, a GRU over windows) is trained through autograd; a flat
    window (``window_encoder="flat"``) is an MLP on the L pairs side by side, and is differentiated here.

    :param discriminator: the discriminator
    :return: ([(hidden linear, dropout probability), ...], output linear), or None
    """
    if type(discriminator).score_normalized is not WGANGPDiscriminator.score_normalized:
        return None
    if getattr(discriminator, "gru", None) is not None:  # a GRU over the window comes before the MLP
        return None
    modules = list(discriminator.net)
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
    """Parameter gradients of one WGAN-GP discriminator update, by hand, for a ReLU MLP (no autograd, no double backward).

    Computes what ``loss.backward()`` computes in :meth:`DiscriminatorTrainer._autograd_update` for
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
    :param training: whether dropout is on (the discriminator's mode)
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
