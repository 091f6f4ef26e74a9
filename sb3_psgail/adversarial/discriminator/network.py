"""The WGAN-GP discriminator network: input normalisation, the MLP (after a GRU over a window of pairs, when it scores
sequences), its dropout and the gradient penalty.

The loss it is trained with is in :mod:`sb3_psgail.adversarial.discriminator`; the training loop in
:mod:`sb3_psgail.adversarial.discriminator.trainer`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch as th
from torch import nn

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


def _check_windows(obs: np.ndarray, acts: np.ndarray, obs_dim: int, act_dim: int, length: int, what: str) -> None:
    """Raise a ValueError naming the problem if (obs, acts) are not finite (n, L, obs_dim), (n, L, act_dim) windows."""
    if obs.ndim != 3 or acts.ndim != 3 or obs.shape[:2] != acts.shape[:2] or obs.shape[1:] != (length, obs_dim):
        raise ValueError(
            f"{what}: expected windows obs (n, {length}, {obs_dim}) and acts (n, {length}, {act_dim}), got {obs.shape} and "
            f"{acts.shape}"
        )
    _check_samples(obs.reshape(-1, obs_dim), acts.reshape(-1, act_dim), obs_dim, act_dim, what)


#: how a discriminator of windows encodes them (``WGANGPDiscriminator(window_encoder=...)``)
WINDOW_ENCODERS = ("gru", "flat")


class WindowGRU(nn.Module):
    """A one-layer GRU that returns its last hidden state, written with plain tensor operations.

    The same equations and parameter layout as ``nn.GRU`` (gates r, z, n; ``weight_ih``, ``weight_hh``, ``bias_ih``,
    ``bias_hh``) and its initialisation, U(-1/sqrt(H), 1/sqrt(H)). The gradient penalty differentiates the score's
    gradient once more; the fused RNN kernels (cuDNN's among them) provide no second derivative, these operations
    do on every device.

    :param input_size: features per step
    :param hidden_size: H, the hidden state's size
    """

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        if hidden_size < 1:
            raise ValueError(f"gru_hidden_size must be >= 1, got {hidden_size}")
        self.input_size, self.hidden_size = input_size, hidden_size
        self.weight_ih = nn.Parameter(th.empty(3 * hidden_size, input_size))
        self.weight_hh = nn.Parameter(th.empty(3 * hidden_size, hidden_size))
        self.bias_ih = nn.Parameter(th.empty(3 * hidden_size))
        self.bias_hh = nn.Parameter(th.empty(3 * hidden_size))
        bound = 1.0 / math.sqrt(hidden_size)
        for param in self.parameters():
            nn.init.uniform_(param, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """Run over the window from a zero state.

        :param x: (batch, L, input_size) the window, oldest step first
        :return: (batch, hidden_size) the hidden state after the last step
        """
        gates_x = th.nn.functional.linear(x, self.weight_ih, self.bias_ih)  # (batch, L, 3H), every step in one product
        h = x.new_zeros(x.shape[0], self.hidden_size)
        for t in range(x.shape[1]):
            x_r, x_z, x_n = gates_x[:, t].chunk(3, dim=-1)
            h_r, h_z, h_n = th.nn.functional.linear(h, self.weight_hh, self.bias_hh).chunk(3, dim=-1)
            r = th.sigmoid(x_r + h_r)
            z = th.sigmoid(x_z + h_z)
            n = th.tanh(x_n + r * h_n)
            h = (1 - z) * n + z * h
        return h

    def extra_repr(self) -> str:
        return f"{self.input_size}, {self.hidden_size}"


class UniformDropout(nn.Module):
    """Inverted dropout whose mask is ``uniform >= p``: the same Bernoulli(1 - p) keep mask as ``nn.Dropout``.

    Drawing uniforms and comparing is faster on CPU than ``bernoulli_`` (a visible share of a discriminator update), and
    the mask is exact, not an approximation of p. The default ReLU discriminator's training does not call this module:
    :func:`~sb3_psgail.adversarial.discriminator.fused_gradients._relu_mlp_update_grads` draws the same masks itself.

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


class WGANGPDiscriminator(nn.Module):
    """Wasserstein critic D(o, a) of PS-GAIL: an MLP on observation ⊕ action with a scalar score, expert is high.

    Paper: https://arxiv.org/abs/1803.01044 (PS-GAIL), https://arxiv.org/abs/1704.00028 (WGAN-GP)
    Code: https://github.com/sisl/ngsim_env (hyperparameters), https://github.com/sisl/hgail (``WassersteinCritic``)

    The input first goes through a fixed affine normalisation held in buffers (so it saves and loads with
    ``state_dict``): :math:`z = \\operatorname{clip}((x - \\mu) / \\sigma, -c, c)`. It is the identity until
    :meth:`fit_input_normalization` sets :math:`\\mu, \\sigma` from the expert data and :math:`c = 10` (the original
    z-scores expert features and clips at ±10 σ). The same transform is applied to expert and policy inputs, and the
    gradient penalty is taken in the normalised space ``z``, where the original code computed it.

    :param observation_dim: size of the flat observation (``NUM_FEATURES`` for the driving features)
    :param action_dim: size of the flat action (2: acceleration, turn rate, both in [-1, 1])
    :param net_arch: hidden layer widths
    :param activation_fn: activation after every hidden layer
    :param dropout: dropout probability after every hidden activation (the original keeps 0.8, so 0.2); active in
        ``train()`` mode only
    :param sequence_length: L, pairs per scored window (1: single pairs, the PS-GAIL discriminator). With L > 1 the
        input is a window (batch, L, input_dim) of one vehicle's last L pairs (see :mod:`sb3_psgail.adversarial.sequences`),
        normalised pair by pair; a :class:`WindowGRU` runs over it, and the MLP scores its last hidden state next to the
        window's last pair, so the current pair keeps the direct path it has at L = 1 and the GRU adds what the
        history says. The trainers set it from ``discriminator_sequence_length``
    :param gru_hidden_size: hidden size of the GRU (L > 1 with ``window_encoder="gru"`` only)
    :param window_encoder: how a window of L > 1 pairs reaches the MLP: ``"gru"`` (above) or ``"flat"``, the L
        normalised pairs side by side as one input of L * input_dim to the MLP. A flat window keeps the network a ReLU
        MLP, so it trains on the hand-written gradient path (:mod:`~sb3_psgail.adversarial.discriminator.fused_gradients`)
        instead of autograd's double backward through the GRU; it sees every pair of the window directly but has no
        notion of their order beyond their positions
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
        sequence_length: int = 1,
        gru_hidden_size: int = 64,
        window_encoder: str = "gru",
    ) -> None:
        super().__init__()
        if window_encoder not in WINDOW_ENCODERS:
            raise ValueError(f"window_encoder must be one of {', '.join(WINDOW_ENCODERS)}, got {window_encoder!r}")
        if isinstance(sequence_length, bool) or not isinstance(sequence_length, int | np.integer) or sequence_length < 1:
            raise ValueError(f"sequence_length must be an integer >= 1, got {sequence_length!r}")
        if observation_dim < 1 or action_dim < 1:
            raise ValueError(f"observation_dim and action_dim must be >= 1, got {observation_dim} and {action_dim}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        self.observation_dim = observation_dim
        self.action_dim = action_dim
        self.net_arch = tuple(net_arch)
        self.activation_fn = activation_fn
        self.dropout = dropout
        self.sequence_length = int(sequence_length)
        self.gru_hidden_size = gru_hidden_size
        self.window_encoder = window_encoder
        layers: list[nn.Module] = []
        last = self.input_dim
        # built only for windows, so that a per-pair discriminator draws the same initial weights as before
        self.gru: WindowGRU | None = None
        if self.sequence_length > 1 and window_encoder == "gru":
            self.gru = WindowGRU(self.input_dim, gru_hidden_size)
            last = gru_hidden_size + self.input_dim
        elif self.sequence_length > 1:
            last = self.sequence_length * self.input_dim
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
        _check_samples(obs, acts, self.observation_dim, self.action_dim, "expert data for the discriminator normalisation")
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
        """Apply the input normalisation (pair by pair: windows are normalised on their last axis).

        :param inputs: (batch, input_dim) raw observation ⊕ action, or (batch, L, input_dim) windows of them
        :return: normalised inputs ``z`` of the same shape
        """
        return th.clamp((inputs - self.input_mean) / self.input_std, -self.input_clip, self.input_clip)

    def score_normalized(self, z: th.Tensor) -> th.Tensor:
        """Score inputs that are already normalised.

        :param z: (batch, input_dim) normalised inputs; with ``sequence_length`` L > 1, (batch, L, input_dim) windows
        :return: (batch,) scores, expert is high
        """
        if self.gru is None:
            # a flat window: its pairs side by side, oldest first
            return self.net(z if z.ndim == 2 else z.flatten(1)).squeeze(-1)
        hidden = self.gru(z)  # (batch, L, input_dim) -> (batch, gru_hidden_size)
        return self.net(th.cat([hidden, z[:, -1]], dim=-1)).squeeze(-1)

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        """Score raw observation ⊕ action inputs.

        :param inputs: (batch, input_dim) observation ⊕ action; with ``sequence_length`` L > 1, (batch, L, input_dim)
            windows
        :return: (batch,) scores, expert is high
        """
        expected = (self.input_dim,) if self.sequence_length == 1 else (self.sequence_length, self.input_dim)
        if inputs.ndim != len(expected) + 1 or tuple(inputs.shape[1:]) != expected:
            raise ValueError(
                f"discriminator expects inputs (batch, {', '.join(map(str, expected))}), got {tuple(inputs.shape)}"
            )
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

        :param obs: (batch, obs_dim) observations; with ``sequence_length`` L > 1, (batch, L, obs_dim) windows
        :param acts: (batch, act_dim) actions; with L > 1, (batch, L, act_dim)
        :return: (batch,) float32 scores, expert is high
        """
        obs, acts = np.asarray(obs), np.asarray(acts)
        if self.sequence_length == 1:
            _check_samples(obs, acts, self.observation_dim, self.action_dim, "discriminator input")
        else:
            _check_windows(obs, acts, self.observation_dim, self.action_dim, self.sequence_length, "discriminator input")
        was_training = self.training
        self.eval()
        try:
            # inference_mode: no autograd bookkeeping at all (cheaper than no_grad); the scores are plain numbers.
            with th.inference_mode():
                inputs = th.as_tensor(np.concatenate([obs, acts], axis=-1), dtype=self.input_mean.dtype, device=self.device)
                scores = self(inputs)
        finally:
            self.train(was_training)
        return scores.cpu().numpy().astype(np.float32)


def gradient_penalty(
    discriminator: WGANGPDiscriminator,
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

    where ``z`` are the discriminator's normalised inputs and α is drawn per pair from U[0, 1] unless given. The result keeps
    its graph (``create_graph=True``), so it can be back-propagated into the discriminator's parameters. Dropout follows the
    discriminator's mode (in ``train()`` mode the penalised function is the dropped-out network, as in the original).

    With windows (batch, L, input_dim), α is drawn per window and the norm is taken over the whole window.

    :param discriminator: the discriminator
    :param expert: (batch, input_dim) raw expert observation ⊕ action, or (batch, L, input_dim) windows of them
    :param generated: (batch, input_dim) raw policy observation ⊕ action (or windows), same shape as ``expert``
    :param generator: torch generator (on the inputs' device) for α
    :param alpha: fixed interpolation coefficient: a float, or a (batch,) or (batch, 1) tensor
    :return: scalar tensor, the penalty
    """
    if expert.shape != generated.shape or expert.ndim not in (2, 3):
        raise ValueError(
            f"expert and generated must both be (batch, input_dim) or (batch, L, input_dim) of the same shape, got "
            f"{tuple(expert.shape)} and {tuple(generated.shape)}"
        )
    trailing = (1,) * (expert.ndim - 1)  # alpha broadcasts over a pair, or over a whole window
    if alpha is None:
        alpha = th.rand(expert.shape[0], *trailing, generator=generator, device=expert.device, dtype=expert.dtype)
    elif isinstance(alpha, th.Tensor):
        alpha = alpha.reshape(-1, *trailing) if alpha.ndim > 0 else alpha
    z_hat = alpha * discriminator.normalize_inputs(expert) + (1 - alpha) * discriminator.normalize_inputs(generated)
    z_hat = z_hat.detach().requires_grad_(True)
    scores = discriminator.score_normalized(z_hat)
    (grads,) = th.autograd.grad(scores.sum(), z_hat, create_graph=True)
    # The tiny offset keeps the backward pass finite where the gradient vanishes (sqrt'(0) is infinite).
    squares = grads.pow(2)
    slopes = th.sqrt((squares.sum(dim=1) if expert.ndim == 2 else squares.flatten(1).sum(dim=1)) + 1e-12)
    return (slopes - 1.0).pow(2).mean()
