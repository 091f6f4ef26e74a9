"""What a discriminator must offer the adversarial trainer: :class:`WGANGPDiscriminator`, a subclass, or a module with its
interface.

The trainer builds ``discriminator_class(observation_dim, action_dim, **discriminator_kwargs)``; the reward wrapper, the
discriminator trainer and the diagnostics then use only the members listed here (a subclass that keeps
``score_normalized`` also gets the fused update of :class:`~sb3_psgail.adversarial.discriminator.DiscriminatorTrainer`;
any other goes through autograd).
"""

from __future__ import annotations

from typing import Any

import torch as th

from sb3_psgail.adversarial.discriminator import WGANGPDiscriminator

#: What the trainer, the reward and the discriminator trainer use of a discriminator besides ``nn.Module``.
DISCRIMINATOR_METHODS: tuple[str, ...] = ("fit_input_normalization", "normalize_inputs", "score_normalized", "predict_scores")
DISCRIMINATOR_ATTRIBUTES: tuple[str, ...] = ("observation_dim", "action_dim", "input_mean", "input_std")


def check_discriminator_class(discriminator_class: Any) -> type[WGANGPDiscriminator]:
    """``discriminator_class`` if it is :class:`WGANGPDiscriminator`, a subclass, or an ``nn.Module`` with its methods.

    :param discriminator_class: the class to check
    :raises TypeError: naming ``discriminator_class`` and what it lacks
    """
    if not isinstance(discriminator_class, type):
        raise TypeError(
            f"discriminator_class must be a class (WGANGPDiscriminator or a subclass), got {discriminator_class!r}"
        )
    if issubclass(discriminator_class, WGANGPDiscriminator):
        return discriminator_class
    if not issubclass(discriminator_class, th.nn.Module):
        raise TypeError(
            f"discriminator_class must subclass WGANGPDiscriminator (or torch.nn.Module with its interface), got "
            f"{discriminator_class}"
        )
    missing = [m for m in DISCRIMINATOR_METHODS if not callable(getattr(discriminator_class, m, None))]
    if missing:
        raise TypeError(
            f"discriminator_class {discriminator_class.__qualname__} is not a WGANGPDiscriminator subclass and lacks its "
            f"methods {missing}; "
            "subclass sb3_psgail.adversarial.WGANGPDiscriminator instead"
        )
    return discriminator_class  # type: ignore[return-value]


def check_discriminator_instance(
    discriminator: Any, discriminator_class: type, obs_dim: int, act_dim: int, sequence_length: int = 1
) -> None:
    """Check a built discriminator: its attributes, and dimensions (and window length) that match the env's.

    :raises TypeError: an attribute of the interface is missing
    :raises ValueError: the dimensions differ
    """
    missing = [a for a in DISCRIMINATOR_ATTRIBUTES if not hasattr(discriminator, a)]
    if missing:
        raise TypeError(f"discriminator_class {discriminator_class.__qualname__}: its instances lack the attributes {missing}")
    if (discriminator.observation_dim, discriminator.action_dim) != (obs_dim, act_dim):
        raise ValueError(
            f"discriminator_class {discriminator_class.__qualname__} built a discriminator of "
            f"observation_dim={discriminator.observation_dim}, "
            f"action_dim={discriminator.action_dim} for an env of {obs_dim} and {act_dim}"
        )
    if getattr(discriminator, "sequence_length", 1) != sequence_length:
        raise ValueError(
            f"discriminator_sequence_length={sequence_length}: discriminator_class {discriminator_class.__qualname__} "
            f"built a discriminator of sequence_length={getattr(discriminator, 'sequence_length', 1)}"
        )


__all__ = ["DISCRIMINATOR_ATTRIBUTES", "DISCRIMINATOR_METHODS", "check_discriminator_class", "check_discriminator_instance"]
