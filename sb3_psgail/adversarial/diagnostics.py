"""Per-iteration diagnostics of adversarial training: is the policy saturating, and does the discriminator see the action?

Two failure modes were measured on this library's first models (see the realism ablation on the benchmarks page): the
policy's acceleration mean drifting beyond the action bound, where every sample is clipped to the same action and the
discriminator's score no longer depends on it (a dead zone), and a discriminator that scores the state and ignores the
action. Both show in these numbers long before an evaluation does:

- ``diag/accel_at_bound``: fraction of executed accelerations at the bound (|a| ≥ 0.999 in [-1, 1] units);
- ``diag/raw_accel_beyond_bound``: fraction of the policy's raw samples beyond ±1 (the dead zone when clipping);
- ``diag/hard_accel_frac``: fraction of executed steps with |accel| > ``hard_accel`` (3 m/s²; the log: ~0.1 %);
- ``diag/mean_abs_accel``, ``diag/mean_abs_turn_rate`` and their ``expert_`` counterparts (m/s², rad/s);
- ``diag/action_std_accel``, ``diag/action_std_turn``: the policy's standard deviations (pre-squash units);
- ``diag/disc_accel_sensitivity``: on fixed expert observations, the mean range of the discriminator's score as the
  acceleration sweeps [-1, 1] (turn rate at its expert value), divided by the standard deviation of the score across
  those states; near 0 means the discriminator ignores the action. For a discriminator of windows the states are
  expert windows and the swept acceleration is that of the window's last pair, the one the reward is for.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: Sweep points of the acceleration for the discriminator's sensitivity.
_SWEEP = np.linspace(-1.0, 1.0, 9, dtype=np.float32)


def action_statistics(
    executed: np.ndarray, raw: np.ndarray, accel_bound: float, turn_bound: float, hard_accel: float = 3.0
) -> dict[str, float]:
    """Saturation and magnitude statistics of a batch of actions.

    :param executed: (n, 2) actions as the env applies them, in [-1, 1]
    :param raw: (n, 2) the policy's samples before clipping or squashing
    :param accel_bound: acceleration of a normalised action of 1. Units: m/s²
    :param turn_bound: turn rate of a normalised action of 1. Units: rad/s
    :param hard_accel: threshold of a hard acceleration or brake. Units: m/s²
    :return: ``diag/...`` key -> value
    """
    accel = np.clip(executed[:, 0], -1.0, 1.0)
    turn = np.clip(executed[:, 1], -1.0, 1.0)
    return {
        "diag/accel_at_bound": float(np.mean(np.abs(accel) >= 0.999)),
        "diag/raw_accel_beyond_bound": float(np.mean(np.abs(raw[:, 0]) > 1.0)),
        "diag/hard_accel_frac": float(np.mean(np.abs(accel) * accel_bound > hard_accel)),
        "diag/mean_abs_accel": float(np.mean(np.abs(accel)) * accel_bound),
        "diag/mean_abs_turn_rate": float(np.mean(np.abs(turn)) * turn_bound),
    }


def discriminator_action_sensitivity(
    score_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], expert_obs: np.ndarray, expert_acts: np.ndarray
) -> float:
    """Mean score range over an acceleration sweep, relative to the spread of scores across states.

    :param score_fn: ``(obs, acts) -> scores`` of the discriminator (as the reward sees it)
    :param expert_obs: (n, obs_dim) expert observations, or (n, L, obs_dim) expert windows
    :param expert_acts: (n, 2) their actions (the turn rate is kept, the acceleration swept), or (n, L, 2) (the last
        pair's acceleration swept)
    :return: the ratio (0 when the score does not depend on the acceleration)
    """
    n = len(expert_obs)
    obs = np.repeat(expert_obs, len(_SWEEP), axis=0)
    acts = np.repeat(expert_acts, len(_SWEEP), axis=0).copy()
    if acts.ndim == 3:
        acts[:, -1, 0] = np.tile(_SWEEP, n)
    else:
        acts[:, 0] = np.tile(_SWEEP, n)
    scores = np.asarray(score_fn(obs, acts), dtype=np.float64).reshape(n, len(_SWEEP))
    spread = float(np.std(score_fn(expert_obs, expert_acts)))
    return float(np.mean(scores.max(axis=1) - scores.min(axis=1)) / max(spread, 1e-8))
