"""The WGAN-GP discriminator of (PS-)GAIL, its gradient penalty and the loop that trains it.

The discriminator scores an (observation, action) pair; the score is high on expert pairs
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

Its parts:

- :mod:`~sb3_psgail.adversarial.discriminator.network`: :class:`WGANGPDiscriminator`, :class:`UniformDropout`,
  :func:`gradient_penalty`;
- :mod:`~sb3_psgail.adversarial.discriminator.fused_gradients`: the hand-written gradients of one update of a ReLU MLP;
- :mod:`~sb3_psgail.adversarial.discriminator.trainer`: :class:`DiscriminatorTrainer` and :func:`compute_discriminator_stats`.
"""

from sb3_psgail.adversarial.discriminator.network import (
    WINDOW_ENCODERS,
    UniformDropout,
    WGANGPDiscriminator,
    gradient_penalty,
)
from sb3_psgail.adversarial.discriminator.trainer import (
    DiscriminatorTrainer,
    compute_discriminator_stats,
    discriminator_optimizer_kwargs,
)

__all__ = [
    "WINDOW_ENCODERS",
    "DiscriminatorTrainer",
    "UniformDropout",
    "WGANGPDiscriminator",
    "compute_discriminator_stats",
    "discriminator_optimizer_kwargs",
    "gradient_penalty",
]
