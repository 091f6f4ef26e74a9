"""Hand-written parameter gradients of one WGAN-GP update for a ReLU-MLP critic (no autograd double backward).

:class:`~sb3_psgail.adversarial.critic.trainer.CriticTrainer` uses them for the default critic
(``fused_relu_gradients``); they equal autograd's up to floating-point rounding (``tests/adversarial/test_critic.py``).
"""

from __future__ import annotations

import torch as th
from torch import nn

from sb3_psgail.adversarial.critic.network import UniformDropout, WGANGPCritic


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


def _relu_mlp_update_grads(
    hidden: list[tuple[nn.Linear, float]],
    output: nn.Linear,
    z: th.Tensor,
    alpha: th.Tensor,
    gp_weight: float,
    training: bool,
) -> tuple[list[th.Tensor], th.Tensor, th.Tensor]:
    """Parameter gradients of one WGAN-GP critic update, by hand, for a ReLU MLP (no autograd, no double backward).

    Computes what ``loss.backward()`` computes in
    :meth:`~sb3_psgail.adversarial.critic.trainer.CriticTrainer._autograd_update` for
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
    ``th.rand`` call, which yields the same numbers as the separate calls; the keep test ``u >= p`` is done as
    ``floor(u - p) + 1``, which is exactly 1 or 0 (the sign of a float difference is exact) and avoids slow bool
    tensors on CPU.

    :param hidden: [(hidden linear, dropout probability), ...] from :func:`_relu_mlp_layers`
    :param output: the output linear (one unit)
    :param z: (2 * half, input_dim) normalised inputs, expert half first
    :param alpha: (half, 1) interpolation coefficients of the gradient penalty
    :param gp_weight: λ
    :param training: whether dropout is on (the critic's mode)
    :return: gradients in the order of [hidden weights and biases..., output weight, output bias], the (2 * half,)
        scores and the penalty (without λ)
    """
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
