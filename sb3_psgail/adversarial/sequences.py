"""Windows of the last L (observation, action) pairs of one vehicle, for a discriminator that scores sequences.

With ``discriminator_sequence_length = L > 1`` the discriminator scores, at step :math:`t`, the window
:math:`((o_{t-L+1}, a_{t-L+1}), \\dots, (o_t, a_t))` of one vehicle, and that score is the reward of step :math:`t`.
A window never crosses the start of a segment: an expert track (or a gap in its frames) or a policy episode. The
padding rule is the same for both, so that padding is no tell between them: **a window that would reach before its
segment's first pair repeats that first pair** (a vehicle that entered :math:`k < L - 1` steps ago has the window
:math:`(p_0, \\dots, p_0, p_1, \\dots, p_k)` with :math:`L - k` copies of its first pair :math:`p_0`).

The windows are index arrays into the rows of the pairs (built with numpy, no loop over vehicles or slots), gathered
when a batch is drawn, so a window costs L integers, not L copies of a pair.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def check_sequence_length(value: Any, name: str = "discriminator_sequence_length") -> int:
    """``value`` if it is an integer >= 1, else a ValueError naming ``name``.

    :param value: the length to check
    :param name: the argument's name, for the message
    :return: the length as an ``int``
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (1: score single pairs), got {value!r}")
    return int(value)


def check_sequence_options(length: Any, **component_kwargs: dict[str, Any]) -> int:
    """Check ``discriminator_sequence_length`` and that no component's ``*_kwargs`` sets the length itself.

    :param length: the trainer's ``discriminator_sequence_length``
    :param component_kwargs: ``name=kwargs`` of the components the trainer gives the length to
    :return: the length
    :raises ValueError: naming the argument
    """
    length = check_sequence_length(length)
    for name, kwargs in component_kwargs.items():
        if "sequence_length" in kwargs:  # one owner per setting
            raise ValueError(
                f"{name}['sequence_length'] is set by discriminator_sequence_length; pass "
                f"discriminator_sequence_length={kwargs['sequence_length']!r} instead"
            )
    return length


def check_windows(windows: Any, length: int, num_rows: int, what: str) -> np.ndarray:
    """``windows`` as int64 if it is a non-empty (num_windows, length) integer array of rows in [0, num_rows).

    :param windows: the windows to check
    :param length: L
    :param num_rows: rows the indices point into
    :param what: what they are, for the message
    :return: (num_windows, L) int64
    """
    array = np.asarray(windows)
    if (
        array.ndim != 2
        or array.shape[1] != length
        or len(array) == 0
        or not np.issubdtype(array.dtype, np.integer)
        or array.min() < 0
        or array.max() >= num_rows
    ):
        raise ValueError(
            f"{what} must be a non-empty (num_windows, {length}) integer array of rows in [0, {num_rows}), got shape "
            f"{array.shape}, dtype {array.dtype}"
        )
    return array.astype(np.int64, copy=False)


def expert_window_indices(is_start: np.ndarray | None, length: int) -> np.ndarray:
    """The expert windows, one ending at each expert pair (see :func:`window_indices`).

    :param is_start: (N,) segment starts of the expert rows, None when the demonstrations have no track structure
    :param length: L
    :return: (N, L) int64 row indices
    :raises ValueError: without track structure
    """
    if is_start is None:
        raise ValueError(
            f"discriminator_sequence_length={length} needs the demonstrations as tracks (Demonstration or imitation "
            "Trajectory objects); an (observations, actions) pair of arrays has no time order"
        )
    return window_indices(is_start, length)


def window_indices(is_start: np.ndarray, sequence_length: int) -> np.ndarray:
    """Row indices of the window of the last ``sequence_length`` pairs ending at each row, padded as the module says.

    The rows are time-major: ``is_start`` of shape (num_steps,) indexes rows ``0..num_steps-1`` (an expert set: the
    tracks one after the other); of shape (num_steps, num_envs) it indexes the flat rows ``t * num_envs + e`` of a
    ``(num_steps, num_envs, ...)`` array reshaped to ``(num_steps * num_envs, ...)`` (a rollout, one column per env
    slot). Row 0 of each column always starts a segment.

    :param is_start: (num_steps,) or (num_steps, num_envs) bool, True where a pair is the first of its segment
    :param sequence_length: L, pairs per window
    :return: (num_steps, L) or (num_steps, num_envs, L) int64 row indices, oldest pair first, the row itself last
    """
    check_sequence_length(sequence_length, "sequence_length")
    starts = np.asarray(is_start, dtype=bool)
    if starts.ndim not in (1, 2) or len(starts) == 0:
        raise ValueError(f"is_start must be a non-empty (num_steps,) or (num_steps, num_envs) array, got {starts.shape}")
    column = starts.ndim == 1
    if column:
        starts = starts[:, None]  # (num_steps,) -> (num_steps, 1)
    num_steps, num_envs = starts.shape
    t = np.arange(num_steps, dtype=np.int64)
    # the first row of the segment holding each row: the latest start at or before it (row 0 counts as one)
    first = np.maximum.accumulate(np.where(starts, t[:, None], 0), axis=0)  # (num_steps, num_envs)
    offsets = np.arange(1 - sequence_length, 1, dtype=np.int64)  # (L,): -(L-1) .. 0
    times = np.maximum(t[:, None, None] + offsets, first[:, :, None])  # (num_steps, num_envs, L)
    rows = times * num_envs + np.arange(num_envs, dtype=np.int64)[None, :, None]
    return rows[:, 0] if column else rows


def track_starts(lengths: np.ndarray, frames: list[np.ndarray] | None = None) -> np.ndarray:
    """Where segments start in tracks laid one after the other: each track's first pair and, given the frames, every
    pair whose frame does not follow the previous one's (a gap in the log).

    :param lengths: (num_tracks,) pairs per track
    :param frames: per track, (length,) int frame indices of its pairs (None: every track is gap-free)
    :return: (sum(lengths),) bool
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    starts = np.zeros(int(lengths.sum()), dtype=bool)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(lengths) else np.zeros(0, np.int64)
    starts[offsets[lengths > 0]] = True
    if frames is not None:
        if len(frames) != len(lengths) or any(len(f) != n for f, n in zip(frames, lengths, strict=True)):
            raise ValueError("track_starts: one frame index per pair of every track is needed")
        if len(frames):
            flat = np.concatenate([np.asarray(f, dtype=np.int64) for f in frames])
            starts[1:] |= flat[1:] != flat[:-1] + 1
    return starts


def rollout_windows(
    history_obs: np.ndarray,
    history_acts: np.ndarray,
    obs: np.ndarray,
    acts: np.ndarray,
    episode_starts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows of a rollout with the L - 1 pairs before it, and the window of every step of the rollout.

    The history is what each slot's window held before the rollout's first step (its last L - 1 pairs, already padded
    by the reward wrapper), so a window that reaches back before the rollout is the one the reward was computed on; a
    slot whose episode starts at the rollout's first step ignores it.

    :param history_obs: (L - 1, num_envs, obs_dim) the pairs' observations before the rollout, oldest first
    :param history_acts: (L - 1, num_envs, act_dim) their actions
    :param obs: (num_steps, num_envs, obs_dim) the rollout's observations
    :param acts: (num_steps, num_envs, act_dim) the actions scored at them
    :param episode_starts: (num_steps, num_envs) True where the pair is the first of an episode
    :return: obs rows ((L - 1 + num_steps) * num_envs, obs_dim), act rows (same, act_dim), and the windows
        (num_steps * num_envs, L) as row indices, step-major (the order of the rollout buffer's flat arrays)
    """
    n_hist, num_envs = history_obs.shape[:2]
    num_steps = obs.shape[0]
    if (
        obs.shape[1] != num_envs
        or episode_starts.shape != (num_steps, num_envs)
        or history_acts.shape[:2] != (n_hist, num_envs)
    ):
        raise ValueError(
            f"rollout_windows: history {history_obs.shape}/{history_acts.shape}, observations {obs.shape} and episode "
            f"starts {episode_starts.shape} disagree on the number of slots or steps"
        )
    all_obs = np.concatenate([history_obs, obs], axis=0)  # (L - 1 + num_steps, num_envs, obs_dim)
    all_acts = np.concatenate([history_acts, acts], axis=0)
    starts = np.concatenate([np.zeros((n_hist, num_envs), dtype=bool), np.asarray(episode_starts, dtype=bool)], axis=0)
    windows = window_indices(starts, n_hist + 1)[n_hist:]  # (num_steps, num_envs, L)
    return (
        all_obs.reshape(-1, all_obs.shape[-1]),  # (T, E, d) -> (T * E, d)
        all_acts.reshape(-1, all_acts.shape[-1]),
        windows.reshape(num_steps * num_envs, n_hist + 1),  # (num_steps, E, L) -> (num_steps * E, L)
    )


__all__ = [
    "check_sequence_length",
    "check_sequence_options",
    "check_windows",
    "expert_window_indices",
    "rollout_windows",
    "track_starts",
    "window_indices",
]
