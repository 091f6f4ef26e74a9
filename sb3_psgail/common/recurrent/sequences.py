"""Sequence helpers of recurrent training: observation tensors, contrib's state pairs, sequence subsets, masked means.

Moved here from ``trpo_recurrent/trpo_recurrent.py``, which still imports every name (under its old private name).
"""

from __future__ import annotations

import torch as th
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples, RNNStates
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs


def as_obs_tensor(obs: VecEnvObs | None, device: th.device) -> th.Tensor:
    """Observation batch as a tensor (Dict observations are rejected in ``_setup_model``)."""
    tensor = obs_as_tensor(obs, device)  # type: ignore[arg-type]
    assert isinstance(tensor, th.Tensor), "RecurrentTRPO only supports array observations"
    return tensor


def state_pair(states: tuple[th.Tensor, ...]) -> tuple[th.Tensor, th.Tensor]:
    """Contrib's ``(h, c)`` state pair, typed as a pair (``RNNStates`` declares variable-length tuples)."""
    return states[0], states[1]


def every_kth_sequence(data: RecurrentRolloutBufferSamples, k: int) -> RecurrentRolloutBufferSamples:
    """
    Keep sequences ``0, k, 2k, ...`` of a sample whose tensors are flattened sequence-major.

    :param data: sample with tensors (n_seq * max_length, ...) and states (n_layers, n_seq, hidden_size)
    :param k: keep one sequence in ``k``
    :return: the same sample restricted to ``ceil(n_seq / k)`` sequences
    """
    n_seq = data.lstm_states.pi[0].shape[1]

    def select(tensor: th.Tensor) -> th.Tensor:
        # (n_seq * max_length, ...) -> (n_seq, max_length, ...) -> (n_kept, max_length, ...) -> (n_kept * max_length, ...)
        return tensor.reshape(n_seq, -1, *tensor.shape[1:])[::k].flatten(0, 1)

    def select_states(states: tuple[th.Tensor, ...]) -> tuple[th.Tensor, ...]:
        # (n_layers, n_seq, hidden_size) -> (n_layers, n_kept, hidden_size)
        return tuple(state[:, ::k].contiguous() for state in states)

    return RecurrentRolloutBufferSamples(
        observations=select(data.observations),
        actions=select(data.actions),
        old_values=select(data.old_values),
        old_log_prob=select(data.old_log_prob),
        advantages=select(data.advantages),
        returns=select(data.returns),
        lstm_states=RNNStates(select_states(data.lstm_states.pi), select_states(data.lstm_states.vf)),
        episode_starts=select(data.episode_starts),
        mask=select(data.mask),
    )


def masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Mean over the entries that are real steps, not padding.

    :param values: (padded_batch_size,)
    :param mask: (padded_batch_size,) boolean
    :return: scalar
    """
    return values[mask].mean()
