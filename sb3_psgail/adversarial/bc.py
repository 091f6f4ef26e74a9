"""Behaviour cloning of the recurrent policy on the demonstrations: a warm start for GAIL and PS-GAIL.

Adversarial imitation that starts far from the expert spends its first iterations, and sometimes all of them, on a
discriminator that separates the two by trivial cues; starting the generator from a behaviour-cloned policy is the standard
remedy (e.g. Jena et al. 2020, "Augmenting GAIL with BC for sample efficient imitation learning",
https://arxiv.org/abs/2001.07798). Here the GRU policy is fitted by maximum likelihood of the expert actions along
each logged vehicle's track, cut into windows of ``seq_len`` steps that start from a zero hidden state, as an
episode of the env does.

With ``squash_actions`` the policy's Gaussian is over the pre-``tanh`` action, so the targets are
``atanh(clip(a, -1 + eps, 1 - eps))``; the Jacobian of the change of variables does not depend on the policy's
parameters, so the gradient is that of the likelihood of the expert action itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.logger import Logger

from sb3_psgail.common.recurrent.parameters import actor_parameters

#: How close to ±1 a squashed target may come (atanh(1 - 1e-3) = 3.8).
_SQUASH_EPS = 1e-3


@dataclass(frozen=True)
class BCResult:
    """What :func:`behavior_clone` did.

    :param n_epochs: passes over the windows
    :param n_windows: training windows (sequences of at most ``seq_len`` steps)
    :param n_pairs: expert pairs used (every pair of every sequence: none is dropped)
    :param nll: mean negative log-likelihood per step after each epoch, on the training windows
    :param action_mse: mean squared error of the policy's mean action (as the env sees it) after the last epoch
    """

    n_epochs: int
    n_windows: int
    n_pairs: int
    nll: list[float]
    action_mse: float


def _windows(sequences: Sequence[tuple[np.ndarray, np.ndarray]], seq_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut every sequence into windows of ``seq_len`` steps; the last window of a sequence is padded and masked.

    :return: observations (n_windows, seq_len, obs_dim), actions (n_windows, seq_len, act_dim), mask (n_windows, seq_len)
    """
    obs_parts, act_parts, mask_parts = [], [], []
    for obs, acts in sequences:
        n = len(obs)
        n_win = -(-n // seq_len)
        pad = n_win * seq_len - n
        obs_parts.append(np.pad(obs, ((0, pad), (0, 0))).reshape(n_win, seq_len, obs.shape[1]))
        act_parts.append(np.pad(acts, ((0, pad), (0, 0))).reshape(n_win, seq_len, acts.shape[1]))
        mask_parts.append((np.arange(n_win * seq_len) < n).reshape(n_win, seq_len))
    return np.concatenate(obs_parts), np.concatenate(act_parts), np.concatenate(mask_parts)


def behavior_clone(
    policy: RecurrentActorCriticPolicy,
    sequences: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    n_epochs: int = 10,
    seq_len: int = 40,
    batch_size: int = 64,
    learning_rate: float = 1e-3,
    l2_weight: float = 0.0,
    seed: int | None = None,
    logger: Logger | None = None,
) -> BCResult:
    """Fit the actor of a recurrent policy (features extractor, GRU, action head, log-std) to expert sequences.

    The value function is left as it is. The policy is in eval mode again afterwards.

    :param policy: a contrib recurrent policy (the GRU policy); ``squash_actions`` is honoured when it has it
    :param sequences: one ``(observations (T, obs_dim), actions (T, act_dim))`` pair per logged track, in order
    :param n_epochs: passes over the windows
    :param seq_len: steps per window (the env's horizon is a good choice: the policy starts each from a zero state)
    :param batch_size: windows per gradient step
    :param learning_rate: Adam learning rate
    :param l2_weight: weight of an L2 penalty on the actor's parameters
    :param seed: seed of the window order (None: torch's global generator)
    :param logger: SB3 logger: records ``bc/nll`` and ``bc/action_mse`` after training
    :return: the losses (see :class:`BCResult`)
    """
    for name, value in (("n_epochs", n_epochs), ("seq_len", seq_len), ("batch_size", batch_size)):
        if value < 1:
            raise ValueError(f"behaviour cloning: {name} must be >= 1, got {value}")
    if not learning_rate > 0 or l2_weight < 0:
        raise ValueError(f"behaviour cloning: need learning_rate > 0 and l2_weight >= 0, got {learning_rate}, {l2_weight}")
    seqs = [(np.asarray(o, np.float32), np.asarray(a, np.float32)) for o, a in sequences if len(o) > 0]
    if not seqs:
        raise ValueError("behaviour cloning needs at least one non-empty expert sequence")
    obs_w, act_w, mask_w = _windows(seqs, seq_len)
    squash = bool(getattr(policy, "squash_actions", False))
    targets = np.arctanh(np.clip(act_w, -1 + _SQUASH_EPS, 1 - _SQUASH_EPS)) if squash else act_w
    device = policy.device
    obs_t = th.as_tensor(obs_w, device=device)
    target_t = th.as_tensor(targets, dtype=th.float32, device=device)
    act_t = th.as_tensor(act_w, device=device)
    mask_t = th.as_tensor(mask_w, dtype=th.float32, device=device)
    n_win = len(obs_w)
    rnn = policy.lstm_actor
    params = actor_parameters(policy)
    optimizer = th.optim.Adam(params, lr=learning_rate)
    generator = th.Generator(device="cpu")
    if seed is None:
        generator.seed()
    else:
        generator.manual_seed(seed)

    def evaluate(idx: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Log-likelihoods (len(idx), seq_len) and mean env actions of the windows ``idx``."""
        n = len(idx)
        states = th.zeros(rnn.num_layers, n, rnn.hidden_size, device=device)
        starts = th.zeros(n, seq_len, device=device)
        starts[:, 0] = 1.0
        dist, _ = policy.get_distribution(obs_t[idx].reshape(n * seq_len, -1), (states, states), starts.reshape(-1))
        log_prob = dist.log_prob(target_t[idx].reshape(n * seq_len, -1)).reshape(n, seq_len)
        mean = dist.distribution.mean.reshape(n, seq_len, -1)  # type: ignore[union-attr]
        return log_prob, th.tanh(mean) if squash else th.clamp(mean, -1.0, 1.0)

    policy.set_training_mode(True)
    nll_curve: list[float] = []
    for _ in range(n_epochs):
        perm = th.randperm(n_win, generator=generator).to(device)
        total, count = 0.0, 0.0
        for lo in range(0, n_win, batch_size):
            idx = perm[lo : lo + batch_size]
            log_prob, _ = evaluate(idx)
            mask = mask_t[idx]
            loss = -(log_prob * mask).sum() / mask.sum()
            if l2_weight > 0:
                loss = loss + l2_weight * sum(p.pow(2).sum() for p in params)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(-(log_prob.detach() * mask).sum())
            count += float(mask.sum())
        nll_curve.append(total / count)
    policy.set_training_mode(False)
    with th.no_grad():
        sq_err, count = 0.0, 0.0
        for lo in range(0, n_win, 1024):
            idx = th.arange(lo, min(lo + 1024, n_win), device=device)
            _, mean_act = evaluate(idx)
            mask = mask_t[idx]
            sq_err += float(((mean_act - act_t[idx]).pow(2).sum(-1) * mask).sum())
            count += float(mask.sum())
    result = BCResult(n_epochs, n_win, int(mask_w.sum()), nll_curve, sq_err / count)
    if logger is not None:
        logger.record("bc/nll", nll_curve[-1])
        logger.record("bc/action_mse", result.action_mse)
    return result
