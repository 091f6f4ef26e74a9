"""Rollout buffer that hands the whole rollout to a recurrent update as one sequence per env slot."""

from collections.abc import Callable, Generator

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples, RNNStates


class RecurrentSequenceRolloutBuffer(RecurrentRolloutBuffer):
    """
    :class:`RecurrentRolloutBuffer` whose full-batch sample keeps each env slot's steps as one unpadded sequence.

    ``get(batch_size=None)`` yields a single sample with ``n_envs`` sequences of ``n_steps`` steps, flattened
    sequence-major like contrib's padded samples. Episode boundaries stay inside the sequences and are marked by
    ``episode_starts``; the policy resets its state there (contrib's ``_process_sequence`` and the GRU policy both
    do). Contrib instead cuts a sequence at every episode start and pads all pieces to the longest one, which can
    double the padded batch when episodes end mid-rollout; here ``mask`` is all ones. ``get(batch_size)`` with a
    minibatch size is contrib's padded minibatch sampling, unchanged.

    The constructor arguments are those of :class:`RecurrentRolloutBuffer`: ``hidden_state_shape`` is
    ``(n_steps, n_layers, n_envs, hidden_size)``.
    """

    #: The arrays SB3 and contrib allocate afresh in every ``reset()``; here they are allocated once and zeroed.
    _STORAGE = (
        "observations",
        "actions",
        "rewards",
        "returns",
        "episode_starts",
        "values",
        "log_probs",
        "advantages",
        "hidden_states_pi",
        "cell_states_pi",
        "hidden_states_vf",
        "cell_states_vf",
    )

    def reset(self) -> None:
        """Empty the buffer; the storage is allocated by the first call and zeroed in place by the later ones.

        SB3's ``reset()`` allocates every array again for each rollout (and ``get(batch_size)`` replaces them with
        flattened copies); at the paper's 40 000-pair fine-tune batch that is ~50 MB of fresh pages per iteration.
        Here the first arrays are kept and put back, zeroed, so the buffer's memory is allocated once (except
        ``returns``, which SB3's ``compute_returns_and_advantage`` assigns as ``advantages + values``: one scalar
        per step).
        """
        storage: dict[str, np.ndarray] | None = getattr(self, "_storage", None)
        if storage is None:
            super().reset()
            self._storage = {name: getattr(self, name) for name in self._STORAGE}
            return
        for name, array in storage.items():
            array.fill(0)
            setattr(self, name, array)
        self.generator_ready = False
        self.pos = 0
        self.full = False

    def get(self, batch_size: int | None = None) -> Generator[RecurrentRolloutBufferSamples, None, None]:  # type: ignore[override]
        """
        Yield samples from the full buffer.

        :param batch_size: None for one sample holding every env slot's whole sequence; otherwise contrib's padded
            minibatches of about ``batch_size`` steps
        :return: generator of samples; with ``batch_size=None`` it yields exactly one sample whose tensors are
            (n_envs * n_steps, ...) and whose states are (n_layers, n_envs, hidden_size)
        """
        if batch_size is not None:
            yield from super().get(batch_size)
            return
        assert self.full, "Rollout buffer must be full before sampling from it"
        yield self.get_env_sequences()

    def get_env_sequences(self) -> RecurrentRolloutBufferSamples:
        """
        Return the whole buffer with one sequence per env slot, in order, without padding.

        Works both before and after contrib's ``get(batch_size)`` has flattened the storage in place.

        :return: sample with observations (n_envs * n_steps, *obs_shape), actions (n_envs * n_steps, action_dim),
            scalars (n_envs * n_steps,), and states ``RNNStates(pi=(h, c), vf=(h, c))`` each
            (n_layers, n_envs, hidden_size), taken at each slot's first step of the rollout
        """
        n_samples = self.buffer_size * self.n_envs
        to_env_major: Callable[[np.ndarray], np.ndarray]
        first_state: Callable[[np.ndarray], np.ndarray]
        if self.generator_ready:
            # contrib's get() already flattened everything env-major: (n_envs * n_steps, ...)
            def to_env_major(array: np.ndarray) -> np.ndarray:
                return array

            def first_state(states: np.ndarray) -> np.ndarray:
                # (n_envs * n_steps, n_layers, hidden) -> (n_envs, n_layers, hidden) -> (n_layers, n_envs, hidden)
                return states[:: self.buffer_size].swapaxes(0, 1)

        else:
            # (n_steps, n_envs, ...) -> (n_envs, n_steps, ...) -> (n_envs * n_steps, ...)
            to_env_major = self.swap_and_flatten

            def first_state(states: np.ndarray) -> np.ndarray:
                # (n_steps, n_layers, n_envs, hidden) -> (n_layers, n_envs, hidden)
                return states[0]

        def state(states: np.ndarray) -> th.Tensor:
            return self.to_torch(np.ascontiguousarray(first_state(states))).contiguous()

        def scalars(array: np.ndarray) -> th.Tensor:
            return self.to_torch(to_env_major(array)).flatten()

        return RecurrentRolloutBufferSamples(
            observations=self.to_torch(to_env_major(self.observations)).reshape((n_samples, *self.obs_shape)),
            actions=self.to_torch(to_env_major(self.actions)).reshape((n_samples, self.action_dim)),
            old_values=scalars(self.values),
            old_log_prob=scalars(self.log_probs),
            advantages=scalars(self.advantages),
            returns=scalars(self.returns),
            lstm_states=RNNStates(
                (state(self.hidden_states_pi), state(self.cell_states_pi)),
                (state(self.hidden_states_vf), state(self.cell_states_vf)),
            ),
            episode_starts=scalars(self.episode_starts),
            mask=th.ones(n_samples, device=self.device),
        )
