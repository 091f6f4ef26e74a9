"""Which parameters of a contrib recurrent actor-critic policy are the actor's and which the critic's, and how a flat
vector is written back into them.

A trust-region method moves the actor parameters only in its natural-gradient step and the critic parameters only in
the value fit (``RecurrentTRPO``); behaviour cloning trains the actor parameters (``adversarial/bc.py``). Moved here
from ``trpo_recurrent/trpo_recurrent.py``, which still imports every name.
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn


def actor_parameters(policy: RecurrentActorCriticPolicy) -> list[nn.Parameter]:
    """
    List the parameters that shape the action distribution, in a fixed order.

    These are the policy features extractor (shared with the critic when ``share_features_extractor``), the actor
    RNN, the policy MLP, the action head and ``log_std``. They move only in the trust-region step.

    :param policy: a contrib recurrent policy (the GRU policy, or contrib's LSTM policies)
    :return: the actor parameters, without duplicates
    """
    modules: list[nn.Module] = [
        policy.pi_features_extractor,
        policy.lstm_actor,
        policy.mlp_extractor.policy_net,
        policy.action_net,
    ]
    params = unique_parameters(param for module in modules for param in module.parameters())
    log_std = getattr(policy, "log_std", None)
    if isinstance(log_std, nn.Parameter):
        params.append(log_std)
    return params


def critic_parameters(policy: RecurrentActorCriticPolicy) -> list[nn.Parameter]:
    """
    List the parameters of the value function that are not also actor parameters.

    A shared features extractor, and contrib's ``shared_lstm``, belong to the actor: the critic reads them (the
    shared LSTM output detached, as contrib does) but the value loss never moves them, otherwise the critic step
    would change the policy outside the trust region.

    :param policy: a contrib recurrent policy
    :return: the critic parameters, without duplicates
    """
    modules: list[nn.Module] = [policy.mlp_extractor.value_net, policy.value_net]
    if policy.lstm_critic is not None:
        modules.append(policy.lstm_critic)
    if policy.critic is not None:
        modules.append(policy.critic)
    if not policy.share_features_extractor:
        modules.append(policy.vf_features_extractor)
    return unique_parameters(param for module in modules for param in module.parameters())


def unique_parameters(params: Any) -> list[nn.Parameter]:
    """Deduplicate parameters by identity, keeping the first occurrence's order."""
    seen: set[int] = set()
    unique = []
    for param in params:
        if id(param) not in seen:
            seen.add(id(param))
            unique.append(param)
    return unique


def check_parameter_split(policy: RecurrentActorCriticPolicy) -> None:
    """Raise if some trainable parameter is neither actor nor critic, or both (e.g. a custom module)."""
    actor = {id(param) for param in actor_parameters(policy)}
    critic = {id(param) for param in critic_parameters(policy)}
    names = {id(param): name for name, param in policy.named_parameters()}
    missing = [name for key, name in names.items() if key not in actor and key not in critic]
    both = [names[key] for key in actor & critic]
    if missing or both:
        raise ValueError(
            f"{type(policy).__name__}: RecurrentTRPO must know whether each parameter is actor or critic; "
            f"not covered: {missing}, in both: {both}. Custom modules must live in the attributes contrib's "
            "RecurrentActorCriticPolicy uses (pi/vf features extractors, lstm_actor, lstm_critic, critic, "
            "mlp_extractor.policy_net/value_net, action_net, value_net, log_std)."
        )


def assign_flat_(params: list[nn.Parameter], flat: th.Tensor) -> None:
    """Copy a flat vector into the parameters in place (keeps the storage, so nn.GRU's flat weights stay valid)."""
    offset = 0
    with th.no_grad():
        for param in params:
            n_elements = param.numel()
            param.copy_(flat[offset : offset + n_elements].view_as(param))
            offset += n_elements
