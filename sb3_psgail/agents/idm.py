"""The Intelligent Driver Model and MOBIL, written once for every vehicle at a time (models from the literature).

- IDM (Treiber, Hennecke & Helbing 2000):

  .. math:: \\dot v = a\\left[1 - (v / v_0)^\\delta - (s^*(v, \\Delta v) / s)^2\\right], \\quad
            s^* = s_0 + \\max\\left(0, vT + \\frac{v \\Delta v}{2\\sqrt{ab}}\\right)

  with the gap :math:`s` (bumper to bumper) and the approach rate :math:`\\Delta v = v - v_{lead}`.
- MOBIL (Kesting, Treiber & Helbing 2007): a lane change is worth it when
  :math:`\\tilde a_c - a_c + p\\,[(\\tilde a_n - a_n) + (\\tilde a_o - a_o)] > \\Delta a_{th}` (c: the changer, n: its
  new follower, o: its old follower; a tilde marks the value after the change) and safe when
  :math:`\\tilde a_n \\ge -b_{safe}`.

Every argument is a scalar or an array broadcasting against the others; the functions hold no state.
"""

from __future__ import annotations

import numpy as np

ArrayLike = np.ndarray | float


def idm_acceleration(
    v: np.ndarray,
    v0: ArrayLike,
    gap: np.ndarray,
    dv: np.ndarray,
    *,
    max_accel: ArrayLike,
    comfortable_decel: ArrayLike,
    time_headway: ArrayLike,
    min_gap: ArrayLike,
    delta: ArrayLike | None = None,
    gap_floor: float = 0.01,
) -> np.ndarray:
    """IDM acceleration of vehicles at speed ``v`` behind a leader ``gap`` ahead that they approach at ``dv``.

    :param v: speed. Units: m/s
    :param v0: desired speed, > 0. Units: m/s
    :param gap: bumper-to-bumper gap to the leader; ``inf`` is a free road (and NaN gives NaN). Units: m
    :param dv: approach rate ``v - v_lead``. Units: m/s
    :param max_accel: :math:`a`. Units: m/s²
    :param comfortable_decel: :math:`b`. Units: m/s²
    :param time_headway: :math:`T`. Units: s
    :param min_gap: :math:`s_0`, the gap kept when stopped. Units: m
    :param delta: acceleration exponent :math:`\\delta`, raised with ``np.power``; None is the usual exponent 4 by
        plain products (bit-identical on every CPU, unlike a SIMD ``pow``; the two differ in the last bit)
    :param gap_floor: gaps below this are taken as this (a gap of 0 or less would divide by zero), > 0. Units: m
    :return: the acceleration, broadcast shape of the arguments. Units: m/s²
    """
    if not gap_floor > 0:
        raise ValueError(f"gap_floor must be > 0 m, got {gap_floor}")
    sqrt_ab = np.sqrt(max_accel * comfortable_decel)
    s_star = min_gap + np.maximum(v * time_headway + v * dv / (2.0 * sqrt_ab), 0.0)
    r = np.maximum(v, 0.0) / v0
    if delta is None:
        r2 = r * r
        free = 1.0 - r2 * r2
    else:
        free = 1.0 - r**delta
    inter = s_star / np.maximum(gap, gap_floor)  # 0 on a free road (gap = inf)
    return max_accel * (free - inter * inter)


def mobil_incentive(
    accel_after: np.ndarray,
    accel: np.ndarray,
    new_follower_change: np.ndarray,
    old_follower_change: np.ndarray,
    politeness: ArrayLike,
) -> np.ndarray:
    """MOBIL's incentive :math:`\\tilde a_c - a_c + p\\,[(\\tilde a_n - a_n) + (\\tilde a_o - a_o)]`.

    :param accel_after: :math:`\\tilde a_c`, the changer's acceleration in the target lane. Units: m/s²
    :param accel: :math:`a_c`, its acceleration now. Units: m/s²
    :param new_follower_change: :math:`\\tilde a_n - a_n` (0 where there is no new follower). Units: m/s²
    :param old_follower_change: :math:`\\tilde a_o - a_o` (0 where there is no old follower). Units: m/s²
    :param politeness: :math:`p` (0 selfish, 1 altruistic)
    :return: the advantage of the change, to compare with the threshold :math:`\\Delta a_{th}`. Units: m/s²
    """
    return accel_after - accel + politeness * (new_follower_change + old_follower_change)


def mobil_is_safe(new_follower_accel: np.ndarray, safe_decel: ArrayLike) -> np.ndarray:
    """MOBIL's safety criterion :math:`\\tilde a_n \\ge -b_{safe}`: the new follower brakes no harder than ``safe_decel``.

    :param new_follower_accel: :math:`\\tilde a_n`, the new follower's acceleration after the change. Units: m/s²
    :param safe_decel: :math:`b_{safe}`, > 0. Units: m/s²
    :return: bool, broadcast shape of the arguments
    """
    return np.asarray(new_follower_accel >= -safe_decel)
