"""Accel/turn-rate dynamics: forward propagation and its inverse on a logged trajectory."""

from __future__ import annotations

import numpy as np

from sb3_psgail.sim.config import DynamicsConfig
from sb3_psgail.datatypes.operations import wrap_angle


def forward(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    accel: np.ndarray,
    turn_rate: np.ndarray,
    config: DynamicsConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Propagate vehicles one period with constant acceleration and turn rate, in Euler sub-steps.

    Each sub-step of length :math:`\\delta = dt / n`: :math:`x \\mathrel{+}= v\\cos\\theta\\,\\delta`,
    :math:`y \\mathrel{+}= v\\sin\\theta\\,\\delta`, :math:`\\theta \\mathrel{+}= \\omega\\delta`,
    :math:`v \\mathrel{+}= a\\delta`. Speed is not clamped: reversing is reported by the negative_velocity feature.

    :param x: (...,) position x. Units: m
    :param y: (...,) position y. Units: m
    :param heading: (...,) heading. Units: rad
    :param speed: (...,) speed. Units: m/s
    :param accel: (...,) longitudinal acceleration, already within bounds. Units: m/s²
    :param turn_rate: (...,) global turn rate, already within bounds. Units: rad/s
    :param config: period and number of sub-steps
    :return: ``(x, y, heading, speed)`` after one period, heading wrapped to [-π, π)
    """
    config = config or DynamicsConfig()
    delta = config.dt / config.n_substeps
    for _ in range(config.n_substeps):
        x = x + speed * np.cos(heading) * delta
        y = y + speed * np.sin(heading) * delta
        heading = heading + turn_rate * delta
        speed = speed + accel * delta
    return x, y, wrap_angle(heading), speed


def inverse(heading: np.ndarray, speed: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Actions that take each frame of a logged trajectory to the next one.

    :param heading: (..., num_frames) heading. Units: rad
    :param speed: (..., num_frames) speed. Units: m/s
    :param dt: frame period. Units: s
    :return: ``(accel, turn_rate)`` each (..., num_frames - 1); entry k acts between frames k and k + 1
    """
    accel = np.diff(speed, axis=-1) / dt
    turn_rate = wrap_angle(np.diff(heading, axis=-1)) / dt
    return accel, turn_rate


def clip_action(accel: np.ndarray, turn_rate: np.ndarray, config: DynamicsConfig) -> tuple[np.ndarray, np.ndarray]:
    """Clip physical actions to the model's bounds (NaN stays NaN, as with ``np.clip``)."""
    (alo, ahi), (wlo, whi) = config.accel_bounds, config.turn_rate_bounds
    # np.minimum(np.maximum(.)) is np.clip's result, in a third of its fixed cost per call (every step calls this)
    return np.minimum(np.maximum(accel, alo), ahi), np.minimum(np.maximum(turn_rate, wlo), whi)


def normalize_action(accel: np.ndarray, turn_rate: np.ndarray, config: DynamicsConfig) -> np.ndarray:
    """Map physical actions to [-1, 1] by the bounds (no clipping; values outside the bounds fall outside [-1, 1]).

    :return: (..., 2) normalised (accel, turn_rate)
    """
    (alo, ahi), (wlo, whi) = config.accel_bounds, config.turn_rate_bounds
    a = (2 * np.asarray(accel) - (ahi + alo)) / (ahi - alo)
    w = (2 * np.asarray(turn_rate) - (whi + wlo)) / (whi - wlo)
    return np.stack([a, w], axis=-1)


def denormalize_action(action: np.ndarray, config: DynamicsConfig) -> tuple[np.ndarray, np.ndarray]:
    """Map actions in [-1, 1] (clipped to it first, as the environment does) to physical units.

    :param action: (..., 2) normalised (accel, turn_rate)
    :return: ``(accel, turn_rate)`` in m/s² and rad/s
    """
    action = np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)  # np.clip, cheaper per call
    (alo, ahi), (wlo, whi) = config.accel_bounds, config.turn_rate_bounds
    accel = alo + (action[..., 0] + 1) * (ahi - alo) / 2
    turn = wlo + (action[..., 1] + 1) * (whi - wlo) / 2
    return accel, turn
