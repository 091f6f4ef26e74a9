"""Compiled (numba) kernels for the simulator's hot path, and the switch between them and the numpy reference.

The numpy code of :func:`sb3_psgail.sim.features.compute_features`, :meth:`RoadwayBatch.project` and
:func:`sb3_psgail.sim.dynamics.forward` is the reference implementation; when `numba <https://numba.pydata.org>`_ is
installed (``pip install "sb3-psgail[numba]"``, also in the ``dev`` extra) the same computations run as compiled loops
(``sb3_psgail/sim/_numba_kernels.py``): several times the simulator's agent-steps/s and expert extraction's frames/s
(``benchmarks/results/sim_kernels/sim_kernels.json``). Tests check that both give the same features (within 1e-9; the
lidar beam directions are rotations instead of fresh sin/cos, the rest is the same arithmetic) and identical collision
and offroad flags, on real and random scenes.

Choosing the backend:

- the environment variable ``SB3_PSGAIL_KERNELS``: ``auto`` (the default: numba when it imports, else numpy),
  ``numpy`` (always the reference path) or ``numba`` (an error if numba is missing); read at every call, and inherited
  by subprocess workers;
- :func:`use_backend`, a context manager (or :func:`set_backend`) that overrides the variable in this process, as the
  tests and benchmarks do to compare the two paths side by side.

The first call of each kernel in a fresh install compiles it (a few seconds; see ``benchmarks/speed/sim_kernels.py`` for the
measured cost) and caches the machine code next to the module, or in numba's user cache when the package folder is
read-only; later processes load it in well under a second. Importing this module does not import numba.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from sb3_psgail.sim.config import DynamicsConfig, ObservationConfig
    from sb3_psgail.sim.features import VehicleSnapshot
    from sb3_psgail.datatypes.roadway import Frenet, RoadwayBatch

Backend = Literal["auto", "numpy", "numba"]
#: Environment variable that selects the backend (``auto``, ``numpy`` or ``numba``).
ENV_VAR = "SB3_PSGAIL_KERNELS"
_BACKENDS = ("auto", "numpy", "numba")
_override: str | None = None
_module: ModuleType | None = None
_load_error: str | None = None


def _load() -> ModuleType | None:
    """The compiled kernels module, imported once; None (and the reason kept) when numba is unavailable."""
    global _module, _load_error
    if _module is None and _load_error is None:
        try:
            import numba  # noqa: F401  (the optional dependency itself: a missing one is the expected failure)

            from sb3_psgail.sim import _numba_kernels
        except ImportError as err:
            _load_error = f'numba is not installed ({err}); pip install "sb3-psgail[numba]"'
        except Exception as err:  # a broken numba install must not break the simulator: fall back, but say so
            _load_error = f"numba kernels failed to load ({type(err).__name__}: {err})"
            warnings.warn(f"{_load_error}; using the numpy path", RuntimeWarning, stacklevel=3)
        else:
            _module = _numba_kernels
    return _module


def requested_backend() -> str:
    """The backend asked for: the :func:`set_backend` override, else ``$SB3_PSGAIL_KERNELS``, else ``"auto"``."""
    name = _override if _override is not None else os.environ.get(ENV_VAR, "auto").strip().lower() or "auto"
    if name not in _BACKENDS:
        raise ValueError(f"{ENV_VAR} must be one of {', '.join(_BACKENDS)}, got {name!r}")
    return name


def active_backend() -> str:
    """The backend the simulator uses now: ``"numba"`` or ``"numpy"``.

    :raises RuntimeError: if ``"numba"`` was requested but numba cannot be loaded
    """
    name = requested_backend()
    if name == "numpy":
        return "numpy"
    if _load() is not None:
        return "numba"
    if name == "numba":
        raise RuntimeError(f"{ENV_VAR}=numba was requested but {_load_error}")
    return "numpy"


def set_backend(name: Backend | None) -> None:
    """Override ``$SB3_PSGAIL_KERNELS`` in this process (None removes the override).

    :param name: ``"auto"``, ``"numpy"``, ``"numba"`` or None
    """
    global _override
    if name is not None and name not in _BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(_BACKENDS)} or None, got {name!r}")
    _override = name


@contextmanager
def use_backend(name: Backend) -> Iterator[None]:
    """Run a block with the given backend (restores the previous override afterwards).

    :param name: ``"auto"``, ``"numpy"`` or ``"numba"``
    """
    previous = _override
    set_backend(name)
    try:
        active_backend()  # fail at the start of the block when numba is asked for and missing
        yield
    finally:
        set_backend(previous)  # type: ignore[arg-type]


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def compute_features(
    snap: VehicleSnapshot, frenet: Frenet, ego: np.ndarray, dt: float, config: ObservationConfig
) -> np.ndarray:
    """The compiled twin of :func:`sb3_psgail.sim.features.compute_features` (same arguments, same result).

    :return: (num_egos, 66) float64 features
    """
    mod = _load()
    assert mod is not None, "compute_features of the kernels needs numba: check active_backend() first"
    if config.lidar_beams != 20:  # the kernel writes the fixed 66 columns; beams beyond them would overrun the rows
        raise ValueError(f"the features kernel needs lidar_beams=20 (the 66-feature layout), got {config.lidar_beams}")
    ego = np.ascontiguousarray(ego, dtype=np.int64)
    out = np.empty((len(ego), 66))
    if len(ego) == 0:
        return out
    miss_d, miss_v, miss_a = config.fore_fore_missing
    mod.features(
        _f64(snap.x), _f64(snap.y), _f64(snap.heading), _f64(snap.speed), _f64(snap.length), _f64(snap.width),
        np.ascontiguousarray(snap.present, dtype=np.bool_), np.ascontiguousarray(snap.group, dtype=np.int64),
        _f64(snap.prev_speed), _f64(snap.prev_heading), _f64(snap.prev_phi),
        np.ascontiguousarray(snap.prev_valid, dtype=np.bool_),
        np.ascontiguousarray(frenet.lane, dtype=np.int64), _f64(frenet.s), _f64(frenet.t), _f64(frenet.lane_heading),
        _f64(frenet.curvature), _f64(frenet.width), _f64(frenet.to_left_edge), _f64(frenet.to_right_edge),
        ego, float(dt), float(dt) ** 2, int(config.lidar_beams), float(config.lidar_range), float(config.censor_time),
        float(config.leader_max_distance), float(config.out_of_lane_margin), bool(config.timegap_flag_missing),
        float(miss_d), float(miss_v), float(miss_a), out,
    )  # fmt: skip
    return out


def forward(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    accel: np.ndarray,
    turn_rate: np.ndarray,
    config: DynamicsConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`sb3_psgail.sim.dynamics.forward` of (n,) vehicles by the active backend (same arguments and result)."""
    if active_backend() == "numpy":
        from sb3_psgail.sim import dynamics

        return dynamics.forward(x, y, heading, speed, accel, turn_rate, config)
    mod = _load()
    assert mod is not None
    out = [np.empty(len(x)) for _ in range(4)]
    mod.forward(_f64(x), _f64(y), _f64(heading), _f64(speed), _f64(accel), _f64(turn_rate),
                config.dt / config.n_substeps, int(config.n_substeps), *out)  # fmt: skip
    return tuple(out)  # type: ignore[return-value]


def _packed(batch: RoadwayBatch) -> dict[str, Any]:
    """The batch's arrays as the projection kernel takes them (contiguous, built once per batch)."""
    pack = getattr(batch, "_kernel_pack", None)
    if pack is None:
        n_roads = len(batch.roadways)
        first = np.searchsorted(batch.seg_road, np.arange(n_roads), side="left")
        last = np.searchsorted(batch.seg_road, np.arange(n_roads), side="right")
        if not (np.all(np.diff(batch.seg_road) >= 0)):
            raise ValueError("RoadwayBatch segments must be packed by roadway for the projection kernel")
        pack = {
            "grid_origin": _f64(batch.grid_origin),
            "grid_shape": np.ascontiguousarray(batch.grid_shape, dtype=np.int64),
            "grid_offset": np.ascontiguousarray(batch.grid_offset, dtype=np.int64),
            "grid_table": np.ascontiguousarray(batch.grid_table, dtype=np.int64),
            "road_segs": np.ascontiguousarray(np.stack([first, last], axis=1), dtype=np.int64),
            "seg_p0": _f64(batch.seg_p0),
            "seg_d": _f64(batch.seg_d),
            "seg_len2": _f64(batch.seg_len2),
            "seg_len": _f64(batch.seg_len),
            "seg_s0": _f64(batch.seg_s0),
            "seg_h": _f64(batch.seg_h),
            "seg_k": _f64(batch.seg_k),
            "seg_w": _f64(batch.seg_w),
            "seg_edge": _f64(batch.seg_edge),
            "seg_lane": np.ascontiguousarray(batch.seg_lane, dtype=np.int64),
        }
        batch._kernel_pack = pack  # type: ignore[attr-defined]
    return pack


def project(batch: RoadwayBatch, road: np.ndarray, x: np.ndarray, y: np.ndarray) -> Frenet:
    """:meth:`RoadwayBatch.project` by the active backend.

    :param batch: the packed roadways
    :param road: (n,) roadway index of each point
    :param x: (n,) x coordinates. Units: m
    :param y: (n,) y coordinates. Units: m
    :return: the Frenet frame of every point, fields (n,)
    """
    if active_backend() == "numpy":
        return batch.project(road, x, y)
    from sb3_psgail.datatypes.roadway import GRID_CELL, GRID_MARGIN, Frenet

    mod = _load()
    assert mod is not None
    px, py = _f64(x).ravel(), _f64(y).ravel()
    n = len(px)
    road = np.asarray(road, dtype=np.int64)
    if road.shape != np.shape(x) or road.ndim != 1 or not road.flags.c_contiguous:  # one road per point: no copy
        road = np.ascontiguousarray(np.broadcast_to(road, np.shape(x))).ravel()
    lane = np.empty(n, dtype=np.int64)
    fields = [np.empty(n) for _ in range(7)]
    p = _packed(batch)
    mod.project(
        road, px, py, p["grid_origin"], p["grid_shape"], p["grid_offset"], p["grid_table"], p["road_segs"], p["seg_p0"],
        p["seg_d"], p["seg_len2"], p["seg_len"], p["seg_s0"], p["seg_h"], p["seg_k"], p["seg_w"], p["seg_edge"],
        p["seg_lane"], float(GRID_CELL), float(GRID_MARGIN), lane, *fields,
    )  # fmt: skip
    shape = np.shape(x)
    if len(shape) == 1:
        return Frenet(lane, *fields)
    return Frenet(*(a.reshape(shape) for a in (lane, *fields)))
