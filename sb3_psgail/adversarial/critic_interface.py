"""What a critic must offer the adversarial trainer: :class:`WGANGPCritic`, a subclass, or a module with its interface.

The trainer builds ``critic_class(observation_dim, action_dim, **critic_kwargs)``; the reward wrapper, the critic
trainer and the diagnostics then use only the members listed here (a subclass that keeps ``score_normalized`` also
gets the fused update of :class:`~sb3_psgail.adversarial.critic.CriticTrainer`; any other goes through autograd).
"""

from __future__ import annotations

from typing import Any

import torch as th

from sb3_psgail.adversarial.critic import WGANGPCritic

#: What the trainer, the reward and the critic trainer use of a critic besides ``nn.Module``.
CRITIC_METHODS: tuple[str, ...] = ("fit_input_normalization", "normalize_inputs", "score_normalized", "predict_scores")
CRITIC_ATTRIBUTES: tuple[str, ...] = ("observation_dim", "action_dim", "input_mean", "input_std")


def check_critic_class(critic_class: Any) -> type[WGANGPCritic]:
    """``critic_class`` if it is :class:`WGANGPCritic`, a subclass, or an ``nn.Module`` with its methods.

    :param critic_class: the class to check
    :raises TypeError: naming ``critic_class`` and what it lacks
    """
    if not isinstance(critic_class, type):
        raise TypeError(f"critic_class must be a class (WGANGPCritic or a subclass), got {critic_class!r}")
    if issubclass(critic_class, WGANGPCritic):
        return critic_class
    if not issubclass(critic_class, th.nn.Module):
        raise TypeError(f"critic_class must subclass WGANGPCritic (or torch.nn.Module with its interface), got {critic_class}")
    missing = [m for m in CRITIC_METHODS if not callable(getattr(critic_class, m, None))]
    if missing:
        raise TypeError(
            f"critic_class {critic_class.__qualname__} is not a WGANGPCritic subclass and lacks its methods {missing}; "
            "subclass sb3_psgail.adversarial.WGANGPCritic instead"
        )
    return critic_class  # type: ignore[return-value]


def check_critic_instance(critic: Any, critic_class: type, obs_dim: int, act_dim: int) -> None:
    """Check a built critic: its attributes, and dimensions that match the env's.

    :raises TypeError: an attribute of the interface is missing
    :raises ValueError: the dimensions differ
    """
    missing = [a for a in CRITIC_ATTRIBUTES if not hasattr(critic, a)]
    if missing:
        raise TypeError(f"critic_class {critic_class.__qualname__}: its instances lack the attributes {missing}")
    if (critic.observation_dim, critic.action_dim) != (obs_dim, act_dim):
        raise ValueError(
            f"critic_class {critic_class.__qualname__} built a critic of observation_dim={critic.observation_dim}, "
            f"action_dim={critic.action_dim} for an env of {obs_dim} and {act_dim}"
        )


__all__ = ["CRITIC_ATTRIBUTES", "CRITIC_METHODS", "check_critic_class", "check_critic_instance"]
