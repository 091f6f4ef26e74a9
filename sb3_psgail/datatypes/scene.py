"""The Scene: one recording as plain arrays, the contract between loaders and everything downstream.

A Scene holds every vehicle of a recording, however briefly it was seen: a car present for three frames is still an
obstacle the others' lidar must see. Arrays are indexed ``[vehicle, frame]``.

Frames where a vehicle is absent (``present`` is False) hold NaN in ``x``, ``y``, ``heading`` and ``speed``; code must
read them through ``present`` and never rely on their value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_psgail.datatypes.errors import DataError, FrameError
from sb3_psgail.datatypes.roadway import Roadway

#: NGSIM and the CommonRoad US-101 scenes are sampled at 10 Hz. Units: s
DEFAULT_DT = 0.1


@dataclass(frozen=True)
class Scene:
    """One recording: the roadway and every logged vehicle's trajectory.

    :param scene_id: name of the recording (file stem, plus a suffix when one file holds several scenes)
    :param dt: time between frames. Units: s
    :param roadway: the lane geometry
    :param vehicle_ids: (num_vehicles,) int64 ids as in the source (NGSIM Vehicle_ID, CommonRoad obstacle id)
    :param length: (num_vehicles,) float64 vehicle length. Units: m
    :param width: (num_vehicles,) float64 vehicle width. Units: m
    :param x: (num_vehicles, num_frames) float64 centre x, NaN where absent. Units: m
    :param y: (num_vehicles, num_frames) float64 centre y, NaN where absent. Units: m
    :param heading: (num_vehicles, num_frames) float64 heading, counter-clockwise from +x, NaN where absent. Units: rad
    :param speed: (num_vehicles, num_frames) float64 speed along the heading, NaN where absent. Units: m/s
    :param present: (num_vehicles, num_frames) bool, True where the vehicle is in the recording
    :param first_frame: source frame number of column 0 (NGSIM Frame_ID, CommonRoad time step)
    :param source: path of the file the scene came from
    :param meta: free-form provenance (loader options, what was dropped and why)
    """

    scene_id: str
    dt: float
    roadway: Roadway
    vehicle_ids: np.ndarray
    length: np.ndarray
    width: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    present: np.ndarray
    first_frame: int = 0
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def num_vehicles(self) -> int:
        return int(self.present.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.present.shape[1])

    @property
    def xy(self) -> np.ndarray:
        """(num_vehicles, num_frames, 2) positions. Units: m"""
        return np.stack([self.x, self.y], axis=-1)

    def validate(self) -> Scene:
        """Check shapes, dtypes and finiteness once, at the loader boundary.

        :return: self, so that loaders can ``return Scene(...).validate()``
        :raises DataError: naming the scene, the vehicle and what was expected
        """
        where = self.source or self.scene_id
        n = len(self.vehicle_ids)
        if self.present.ndim != 2 or self.present.shape[0] != n:
            raise DataError(f"present must have shape ({n}, num_frames), got {self.present.shape}", where)
        if self.present.dtype != np.bool_:
            raise DataError(f"present must be bool, got {self.present.dtype}", where)
        shape = self.present.shape
        for name in ("x", "y", "heading", "speed"):
            a = getattr(self, name)
            if a.shape != shape:
                raise DataError(f"{name} must have shape {shape}, got {a.shape}", where)
            bad = self.present & ~np.isfinite(a)
            if bad.any():
                v, f = np.argwhere(bad)[0]
                raise DataError(
                    f"{name} is not finite for vehicle {self.vehicle_ids[v]} at frame {self.first_frame + f} "
                    "where it is present",
                    where,
                )
        for name in ("length", "width"):
            a = getattr(self, name)
            if a.shape != (n,):
                raise DataError(f"{name} must have shape ({n},), got {a.shape}", where)
            if not (np.isfinite(a).all() and (a > 0).all()):
                v = int(np.flatnonzero(~(np.isfinite(a) & (a > 0)))[0])
                raise DataError(f"{name} of vehicle {self.vehicle_ids[v]} must be finite and > 0 m, got {a[v]}", where)
        if len(np.unique(self.vehicle_ids)) != n:
            raise DataError("vehicle_ids must be unique", where)
        if not self.dt > 0:
            raise DataError(f"dt must be > 0 s, got {self.dt}", where)
        counts = self.present.sum(axis=1)
        if (counts == 0).any():
            v = int(np.flatnonzero(counts == 0)[0])
            raise FrameError(f"vehicle {self.vehicle_ids[v]} is never present", where)
        # presence must be one contiguous run per vehicle: a vehicle that leaves and re-enters is two vehicles
        starts = (np.diff(self.present.astype(np.int8), axis=1, prepend=0) == 1).sum(axis=1)
        if (starts > 1).any():
            v = int(np.flatnonzero(starts > 1)[0])
            raise FrameError(f"vehicle {self.vehicle_ids[v]} has gaps in its frames (expected one contiguous run)", where)
        return self

    def present_span(self) -> tuple[np.ndarray, np.ndarray]:
        """First and last frame (column indices, inclusive) of every vehicle.

        :return: ``(first, last)``, each (num_vehicles,) int64
        """
        first = self.present.argmax(axis=1)
        last = self.num_frames - 1 - self.present[:, ::-1].argmax(axis=1)
        return first.astype(np.int64), last.astype(np.int64)
