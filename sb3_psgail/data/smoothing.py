"""Trajectory smoothing shared by the loaders.

Raw NGSIM (and the CommonRoad scenes built from it) have noisy 10 Hz positions: their finite differences give
speeds and accelerations far too noisy to use as expert actions. The original NGSIM.jl smoothed
positions with a symmetric exponential moving average over 0.5 s before deriving speed and heading; we do the same,
vectorised over all vehicles of a recording at once.
"""

from __future__ import annotations

import numpy as np

#: Time constant of the symmetric exponential moving average (NGSIM.jl uses 0.5 s). Units: s
DEFAULT_SMOOTHING_TIME = 0.5
#: Below this speed the direction of motion is unreliable; heading falls back to the source's. Units: m/s
MIN_HEADING_SPEED = 1.0


def symmetric_ema(values: np.ndarray, present: np.ndarray, frames: float) -> np.ndarray:
    r"""Symmetric exponential smoothing along the frame axis, restricted to each vehicle's present frames.

    Each value is replaced by a locally weighted linear fit with the weights of a symmetric exponential moving
    average, :math:`w_{ij} = e^{-|i-j|/\tau} m_j` for :math:`|i-j| \le 3\tau` (:math:`m_j` the presence mask):

    .. math:: \hat z_i = a_i, \quad (a_i, b_i) = \arg\min \sum_j w_{ij} (z_j - a - b (j - i))^2

    Inside a run the weights are symmetric and this is exactly the symmetric EMA of NGSIM.jl; near the ends of a run,
    where the plain EMA can only average one side and drags a moving vehicle's position (and so its derived speed)
    towards the interior, the linear term removes that bias: a vehicle at constant speed is reproduced exactly.

    :param values: (num_vehicles, num_frames) values, anything where absent
    :param present: (num_vehicles, num_frames) bool presence mask
    :param frames: time constant :math:`\tau` in frames (0 returns the input unchanged)
    :return: (num_vehicles, num_frames) smoothed values, NaN where absent
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.full(values.shape, np.nan)
    if frames <= 0:
        out[present] = values[present]
        return out
    half = int(np.ceil(3 * frames))
    m = present.astype(np.float64)
    z = np.where(present, values, 0.0)
    # centre each row on its first present value so the weighted sums stay well conditioned for large coordinates
    ref = np.where(present.any(axis=1), z[np.arange(len(z)), present.argmax(axis=1)], 0.0)[:, None]
    z = np.where(present, z - ref, 0.0)
    s0, s1, s2, t0, t1 = (np.zeros_like(z) for _ in range(5))
    n = z.shape[1]
    for k in range(-half, half + 1):  # loop over kernel taps, vectorised over vehicles and frames
        if abs(k) >= n:  # a tap longer than the recording reads nothing
            continue
        w = np.exp(-abs(k) / frames)
        # frame i reads frame i + k
        dst = slice(max(0, -k), n - max(0, k))
        src = slice(max(0, k), n - max(0, -k))
        wm = w * m[:, src]
        s0[:, dst] += wm
        s1[:, dst] += wm * k
        s2[:, dst] += wm * k * k
        t0[:, dst] += wm * z[:, src]
        t1[:, dst] += wm * k * z[:, src]
    det = s0 * s2 - s1 * s1
    ok = present & (s0 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = (s2 * t0 - s1 * t1) / det
        mean = t0 / s0
    # a vehicle seen in a single frame has no slope to fit: its mean is its value
    fit = np.where(det > 1e-9 * np.maximum(s0 * s2, 1e-300), linear, mean)
    out[ok] = (fit + ref)[ok]
    return out


def finite_difference(values: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray:
    """Time derivative within each vehicle's present run: central differences inside, one-sided at the ends.

    :param values: (num_vehicles, num_frames) values
    :param present: (num_vehicles, num_frames) bool; each row's True frames are assumed contiguous
    :param dt: frame period. Units: s
    :return: (num_vehicles, num_frames) derivative, NaN where absent, 0 for a vehicle seen in a single frame
    """
    z = np.where(present, values, np.nan)
    fwd = np.full(z.shape, np.nan)
    fwd[:, :-1] = (z[:, 1:] - z[:, :-1]) / dt
    bwd = np.full(z.shape, np.nan)
    bwd[:, 1:] = (z[:, 1:] - z[:, :-1]) / dt
    central = (fwd + bwd) / 2
    out = np.where(np.isfinite(central), central, np.where(np.isfinite(fwd), fwd, bwd))
    out = np.where(present & ~np.isfinite(out), 0.0, out)
    return np.where(present, out, np.nan)


def smooth_trajectories(
    x: np.ndarray,
    y: np.ndarray,
    present: np.ndarray,
    dt: float,
    source_heading: np.ndarray | None = None,
    smoothing_time: float = DEFAULT_SMOOTHING_TIME,
    min_heading_speed: float = MIN_HEADING_SPEED,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Smooth positions, then derive heading and speed from the smoothed motion.

    Heading is the direction of the smoothed velocity. Where the vehicle moves slower than ``min_heading_speed`` that
    direction is noise, so the (smoothed) source heading is used when given; otherwise the heading of the nearest
    faster frame of the same vehicle is held.

    :param x: (num_vehicles, num_frames) raw x. Units: m
    :param y: (num_vehicles, num_frames) raw y. Units: m
    :param present: (num_vehicles, num_frames) bool presence, contiguous per vehicle
    :param dt: frame period. Units: s
    :param source_heading: optional (num_vehicles, num_frames) heading given by the source. Units: rad
    :param smoothing_time: EMA time constant; 0 disables smoothing. Units: s
    :param min_heading_speed: speed below which the motion direction is not trusted. Units: m/s
    :return: ``(x, y, heading, speed)`` smoothed, each (num_vehicles, num_frames), NaN where absent
    """
    tau = smoothing_time / dt
    xs = symmetric_ema(x, present, tau)
    ys = symmetric_ema(y, present, tau)
    vx = finite_difference(xs, present, dt)
    vy = finite_difference(ys, present, dt)
    speed = np.hypot(vx, vy)
    heading = np.arctan2(vy, vx)
    slow = present & (speed < min_heading_speed)
    if source_heading is not None:
        # smooth the source heading on the unit circle so wrap-around does not average to nonsense
        c = symmetric_ema(np.cos(source_heading), present, tau)
        s = symmetric_ema(np.sin(source_heading), present, tau)
        heading = np.where(slow, np.arctan2(s, c), heading)
    elif slow.any():
        heading = _hold_fast_heading(heading, present & ~slow)
    heading = np.where(present, heading, np.nan)
    return xs, ys, heading, np.where(present, speed, np.nan)


def _hold_fast_heading(heading: np.ndarray, trusted: np.ndarray) -> np.ndarray:
    """Replace untrusted headings by the last trusted one before them (or the first after, at a run's start)."""
    n = heading.shape[1]
    idx = np.where(trusted, np.arange(n)[None, :], -1)
    prev = np.maximum.accumulate(idx, axis=1)
    rev = np.where(trusted, np.arange(n)[None, :], n)[:, ::-1]
    nxt = np.minimum.accumulate(rev, axis=1)[:, ::-1]
    src = np.where(prev >= 0, prev, np.where(nxt < n, nxt, np.arange(n)[None, :]))
    rows = np.arange(heading.shape[0])[:, None]
    return heading[rows, src]
