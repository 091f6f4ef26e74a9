"""One plausibility check of logged motion, shared by every loader: speeds, steps and accelerations a road vehicle
cannot have mean a broken recording (a state moved 100 km away, a unit mix-up), not traffic.

The limits are far above anything on the real recordings (US-101 CommonRoad: at most 26 m/s and 6 m/s² after
smoothing; the noisy Peachtree sample: 17 m/s and 12 m/s²), so a real recording never trips them, and far below what
a broken state gives (a state 100 km away: 10⁵ m/s and more).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Literal

import numpy as np

from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.datatypes.scene import Scene

#: Fastest plausible speed, from the speed column or from the step between two frames (216 km/h). Units: m/s
MAX_SPEED = 60.0
#: Largest plausible change of speed per second (2.5 g: beyond any road vehicle's braking). Units: m/s²
MAX_ACCEL = 25.0

#: Time over which the acceleration is measured. Units: s
ACCEL_WINDOW = 1.0

OnImplausible = Literal["error", "drop"]


class ImplausibleMotionError(DataError):
    """A vehicle moves in a way no road vehicle can (speed, step or acceleration beyond the physical limits)."""


def _steps(x: np.ndarray, y: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray:
    """(num_vehicles, num_frames - 1) distance per second between consecutive present frames (0 elsewhere)."""
    both = present[:, 1:] & present[:, :-1]
    with np.errstate(invalid="ignore"):
        return np.where(both, np.hypot(np.diff(x, axis=1), np.diff(y, axis=1)) / dt, 0.0)


def _first_violations(scene: Scene, raw_xy: tuple[np.ndarray, np.ndarray] | None) -> list[tuple[int, int, str]]:
    """(vehicle index, frame column, what) of the first violation of every implausible vehicle, by vehicle.

    A violation of the raw positions wins over one of the smoothed motion: smoothing spreads a corrupt state over
    its window, the raw step names the frame that holds it.
    """
    p, dt = scene.present, scene.dt
    # acceleration over one second, not one frame: unsmoothed positions (smoothing_time=0) give per-frame speeds
    # whose noise alone makes tens of m/s² frame to frame, while a broken state or unit gives far more over a second
    lag = min(max(1, round(ACCEL_WINDOW / dt)), max(1, scene.num_frames - 1))
    with np.errstate(invalid="ignore"):
        speed = np.where(p, np.abs(scene.speed), 0.0)
        accel = np.where(p[:, lag:] & p[:, :-lag], np.abs(scene.speed[:, lag:] - scene.speed[:, :-lag]) / (lag * dt), 0.0)
    # Steps are checked on the raw positions only: NGSIM's positions are moved from the front to the centre along
    # the heading, so a heading that flips at walking pace moves the smoothed centre by a vehicle length in a frame.
    raw = _steps(*raw_xy, p, dt) if raw_xy is not None else np.zeros((scene.num_vehicles, max(scene.num_frames - 1, 0)))

    def moves(s: np.ndarray) -> Any:
        return lambda v, f: (
            f"moves {s[v, f] * dt:.4g} m in one step of {dt:g} s ({s[v, f]:.4g} m/s, more than {MAX_SPEED:g} m/s)"
        )

    checks = [
        [(raw > MAX_SPEED, moves(raw), 1)],
        [
            (speed > MAX_SPEED, lambda v, f: f"speed {scene.speed[v, f]:.4g} m/s (more than {MAX_SPEED:g} m/s)", 0),
            (
                accel > MAX_ACCEL,
                lambda v, f: (
                    f"speed changes by {accel[v, f] * lag * dt:.4g} m/s in {lag * dt:g} s "
                    f"({accel[v, f]:.4g} m/s², more than {MAX_ACCEL:g} m/s²)"
                ),
                lag,
            ),
        ],
    ]
    first: dict[int, tuple[int, str]] = {}
    for tier in checks:  # raw positions first, then the smoothed motion of the vehicles not named yet
        named = set(first)
        for bad, describe, offset in tier:
            for v in np.flatnonzero(bad.any(axis=1)):
                if int(v) in named:
                    continue
                f = int(np.argmax(bad[v]))
                if int(v) not in first or f + offset < first[int(v)][0]:
                    first[int(v)] = (f + offset, describe(int(v), f))
    return [(v, f, what) for v, (f, what) in sorted(first.items())]


def check_plausibility(
    scene: Scene, on_implausible: OnImplausible = "error", raw_xy: tuple[np.ndarray, np.ndarray] | None = None
) -> Scene:
    """Raise on, or drop, vehicles whose logged motion no road vehicle can have (see :data:`MAX_SPEED`,
    :data:`MAX_ACCEL`).

    :param scene: a validated scene
    :param on_implausible: ``"error"`` raises :class:`ImplausibleMotionError` naming the file, the vehicle and the
        frame; ``"drop"`` removes those vehicles and counts them in ``meta["implausible_dropped"]`` (their ids in
        ``meta["implausible_vehicle_ids"]``)
    :param raw_xy: the positions before smoothing, each (num_vehicles, num_frames) like ``scene.x``, so that the
        frame named is the one holding a corrupt state
    :return: the scene (a new one without the dropped vehicles)
    """
    if on_implausible not in ("error", "drop"):
        raise ValueError(f"on_implausible must be 'error' or 'drop', got {on_implausible!r}")
    found = _first_violations(scene, raw_xy)
    where = scene.source or scene.scene_id
    if not found:
        return scene
    if on_implausible == "error":
        v, f, what = found[0]
        raise ImplausibleMotionError(
            f"vehicle {int(scene.vehicle_ids[v])} at frame {scene.first_frame + f}: {what}"
            f"{f' ({len(found)} vehicles in all)' if len(found) > 1 else ''}; is a state corrupt, or the unit wrong? "
            "(pass implausible='drop' to drop and count such vehicles)",
            where,
        )
    bad = np.array([v for v, _, _ in found])
    keep = np.ones(scene.num_vehicles, dtype=bool)
    keep[bad] = False
    if not keep.any():
        raise ImplausibleMotionError(f"every one of the {scene.num_vehicles} vehicles moves implausibly", where)
    v, f, what = found[0]
    warnings.warn(
        f"{where}: dropped {len(bad)} vehicle(s) with implausible motion (first: vehicle {int(scene.vehicle_ids[v])} at "
        f"frame {scene.first_frame + f}: {what})",
        stacklevel=3,
    )
    meta = {
        **scene.meta,
        "implausible_dropped": len(bad),
        "implausible_vehicle_ids": [int(i) for i in scene.vehicle_ids[bad]],
    }
    arrays = {
        name: getattr(scene, name)[keep]
        for name in ("vehicle_ids", "length", "width", "x", "y", "heading", "speed", "present")
    }
    return dataclasses.replace(scene, meta=meta, **arrays).validate()


__all__ = ["MAX_ACCEL", "MAX_SPEED", "ImplausibleMotionError", "check_plausibility"]
