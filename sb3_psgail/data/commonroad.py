"""Loader for CommonRoad 2020a XML scenarios (one file = one :class:`~sb3_psgail.datatypes.scene.Scene`).

A CommonRoad scenario holds a lane network of *lanelets* (a left and a right boundary polyline each, linked by
``successor``/``predecessor`` and ``adjacentLeft``/``adjacentRight``) and *dynamic obstacles*, each with a rectangle
shape, an ``initialState`` and a ``trajectory`` of ``state`` elements, one per time step. Only the standard library
XML parser and numpy are used.

Lanelets are chained along their successors into lanes (see :func:`build_roadway` for the rules); obstacles become
the vehicles of the scene. This module reads the XML and assembles the scene; the lanelets and the lane geometry live
in :mod:`sb3_psgail.data.commonroad_lanes` (every name still imports from here). Positions are smoothed with
:func:`~sb3_psgail.data.smoothing.smooth_trajectories` before heading and speed are derived, because the 10 Hz source
derivatives are too noisy to serve as expert actions.

Not read: the planning problem (its ego vehicle is not among the obstacles), static and environment obstacles
(counted in ``Scene.meta``), traffic signs and lights, intersections, line markings and lanelet types.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sb3_psgail.datatypes.errors import ColumnError, DataError, FrameError, GeometryError
from sb3_psgail.data.plausibility import OnImplausible, check_plausibility
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.data.smoothing import DEFAULT_SMOOTHING_TIME, smooth_trajectories
from sb3_psgail.data.commonroad_lanes import Lanelet, build_roadway

#: CommonRoad format versions this loader reads (2020a is the version of the XML schema it was written against).
SUPPORTED_VERSIONS = ("2020a",)
#: Obstacle shapes that are valid CommonRoad but cannot become a vehicle rectangle; such obstacles are skipped.
UNSUPPORTED_SHAPES = ("circle", "polygon")


@dataclass(frozen=True)
class CommonRoadRecording:
    """A CommonRoad file as read, before lanes are built and positions smoothed.

    :param source: path of the file
    :param scene_id: the ``benchmarkID`` attribute, or the file stem where absent
    :param version: the ``commonRoadVersion`` attribute
    :param dt: the ``timeStepSize`` attribute. Units: s
    :param lanelets: every lanelet, in file order
    :param obstacle_ids: (num_vehicles,) int64 ids of the dynamic obstacles kept
    :param obstacle_types: the ``type`` of each kept obstacle (car, truck, bus, motorcycle, ...)
    :param length: (num_vehicles,) float64 rectangle length. Units: m
    :param width: (num_vehicles,) float64 rectangle width. Units: m
    :param x: (num_vehicles, num_frames) float64 raw position x, NaN where absent. Units: m
    :param y: (num_vehicles, num_frames) float64 raw position y, NaN where absent. Units: m
    :param orientation: (num_vehicles, num_frames) float64 source orientation, NaN where absent. Units: rad
    :param velocity: (num_vehicles, num_frames) float64 source velocity, NaN where absent. Units: m/s
    :param present: (num_vehicles, num_frames) bool
    :param first_frame: time step of column 0 (the smallest time step of any kept obstacle)
    :param num_obstacles: number of ``dynamicObstacle`` elements in the file, kept or not
    :param skipped: obstacle id -> why it was not kept
    :param num_static_obstacles: number of ``staticObstacle`` and ``environmentObstacle`` elements (not read)
    """

    source: str
    scene_id: str
    version: str
    dt: float
    lanelets: tuple[Lanelet, ...]
    obstacle_ids: np.ndarray
    obstacle_types: tuple[str, ...]
    length: np.ndarray
    width: np.ndarray
    x: np.ndarray
    y: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    present: np.ndarray
    first_frame: int
    num_obstacles: int
    skipped: dict[int, str] = field(default_factory=dict)
    num_static_obstacles: int = 0


# ----------------------------------------------------------------------------------------------------------------
# small XML readers; ``where`` names the element for messages, ``path`` the file
def _text(el: ET.Element, tag: str, where: str, path: str) -> str:
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise ColumnError(f"{where}: missing <{tag}>", path)
    return child.text.strip()


def _float(el: ET.Element, tag: str, where: str, path: str) -> float:
    text = _text(el, tag, where, path)
    try:
        value = float(text)
    except ValueError:
        raise ColumnError(f"{where}: <{tag}> must be a number, got {text!r}", path) from None
    if not np.isfinite(value):
        raise ColumnError(f"{where}: <{tag}> must be finite, got {text!r}", path)
    return value


def _int_attr(el: ET.Element, name: str, where: str, path: str, error: type[DataError] = ColumnError) -> int:
    text = el.get(name)
    if text is None:
        raise error(f"{where}: missing attribute {name!r}", path)
    try:
        return int(text)
    except ValueError:
        raise error(f"{where}: attribute {name}={text!r} must be an integer", path) from None


def _exact(el: ET.Element, tag: str, where: str, path: str) -> float:
    """Value of ``<tag><exact>v</exact></tag>``; an interval is accepted only when its two ends are equal."""
    child = el.find(tag)
    if child is None:
        raise ColumnError(f"{where}: missing <{tag}>", path)
    if child.find("exact") is not None:
        return _float(child, "exact", f"{where} <{tag}>", path)
    if child.find("intervalStart") is not None or child.find("intervalEnd") is not None:
        lo = _float(child, "intervalStart", f"{where} <{tag}>", path)
        hi = _float(child, "intervalEnd", f"{where} <{tag}>", path)
        if lo != hi:
            raise ColumnError(f"{where}: <{tag}> is the interval [{lo}, {hi}], expected an exact value", path)
        return lo
    raise ColumnError(f"{where}: <{tag}> must hold <exact> (or an interval with equal ends)", path)


def _points(bound: ET.Element | None, where: str, path: str) -> np.ndarray:
    if bound is None:
        raise GeometryError(f"{where}: missing bound", path)
    pts = bound.findall("point")
    if len(pts) < 2:
        raise GeometryError(f"{where}: needs at least 2 points, got {len(pts)}", path)
    try:
        out = np.array([[float(p.findtext("x", "")), float(p.findtext("y", ""))] for p in pts])
    except ValueError:
        raise GeometryError(f"{where}: every <point> needs numeric <x> and <y>", path) from None
    if not np.isfinite(out).all():
        raise GeometryError(f"{where}: points must be finite", path)
    return out


def _resample(points: np.ndarray, num: int) -> np.ndarray:
    """Resample a polyline (n, 2) to ``num`` points equally spaced in normalised arc length."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], step > 0])  # np.interp needs strictly increasing arc lengths
    pts = points[keep]
    s = np.concatenate([[0.0], np.cumsum(step[step > 0])])
    q = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], axis=1)


# ----------------------------------------------------------------------------------------------------------------
def _read_lanelet(el: ET.Element, path: str) -> Lanelet:
    lid = _int_attr(el, "id", "lanelet", path, GeometryError)
    where = f"lanelet {lid}"
    left = _points(el.find("leftBound"), f"{where} leftBound", path)
    right = _points(el.find("rightBound"), f"{where} rightBound", path)
    if len(left) != len(right):
        # the two bounds normally pair point by point; where they do not, pair them by arc length instead
        for name, b in (("leftBound", left), ("rightBound", right)):
            if np.linalg.norm(np.diff(b, axis=0), axis=1).sum() <= 0:
                raise GeometryError(f"{where}: {name} has zero length", path)
        num = max(len(left), len(right))
        left, right = _resample(left, num), _resample(right, num)
    width = np.linalg.norm(left - right, axis=1)
    if (width <= 0).any():
        i = int(np.flatnonzero(width <= 0)[0])
        raise GeometryError(f"{where}: left and right bounds meet at point {i} (width must be > 0 m)", path)
    adjacent = {}
    for side in ("adjacentLeft", "adjacentRight"):
        adjacent[side] = -1
        a = el.find(side)
        if a is None:
            continue
        direction = a.get("drivingDir")
        if direction not in ("same", "opposite"):
            raise GeometryError(f'{where} <{side}>: drivingDir is {direction!r}, expected "same" or "opposite"', path)
        ref = _int_attr(a, "ref", f"{where} <{side}>", path, GeometryError)
        # an opposite-direction neighbour is not a lane to change into, so only "same" is kept
        if direction == "same":
            adjacent[side] = ref
    refs = {
        tag: tuple(_int_attr(r, "ref", f"{where} <{tag}>", path, GeometryError) for r in el.findall(tag))
        for tag in ("predecessor", "successor")
    }
    return Lanelet(
        lanelet_id=lid,
        left_bound=left,
        right_bound=right,
        predecessors=refs["predecessor"],
        successors=refs["successor"],
        adjacent_left=adjacent["adjacentLeft"],
        adjacent_right=adjacent["adjacentRight"],
    )


#: Paths of the values of one state, in the column order of the state arrays.
_STATE_PATHS = ("time/exact", "position/point/x", "position/point/y", "orientation/exact", "velocity/exact")


def _read_states(states: list[ET.Element], where: list[str], path: str) -> np.ndarray:
    """(n, 5) time step, x, y, orientation, velocity of the given ``initialState``/``state`` elements.

    Well-formed states are read on a fast path; the first state it cannot take is re-read by :func:`_read_state`,
    which says exactly what is wrong with it.
    """
    try:
        arr = np.array([[float(s.findtext(p)) for p in _STATE_PATHS] for s in states])  # type: ignore[arg-type]
    except (TypeError, ValueError):
        arr = np.array([_read_state(s, w, path) for s, w in zip(states, where, strict=True)])
    bad = ~np.isfinite(arr).all(axis=1) | (arr[:, 0] != np.round(arr[:, 0]))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        _read_state(states[i], where[i], path)  # raises, naming the element at fault
        raise ColumnError(f"{where[i]}: values must be finite and the time step an integer", path)
    return arr


def _read_state(el: ET.Element, where: str, path: str) -> tuple[float, float, float, float, float]:
    """(time step, x, y, orientation, velocity) of one ``initialState`` or trajectory ``state``, fully checked."""
    pos = el.find("position")
    if pos is None:
        raise ColumnError(f"{where}: missing <position>", path)
    point = pos.find("point")
    if point is None:
        kinds = ", ".join(c.tag for c in pos) or "nothing"
        raise ColumnError(f"{where}: <position> must hold a <point>, got {kinds}", path)
    t = _exact(el, "time", where, path)
    if t != int(t):
        raise FrameError(f"{where}: time step must be an integer, got {t}", path)
    return (
        t,
        _float(point, "x", f"{where} <position>", path),
        _float(point, "y", f"{where} <position>", path),
        _exact(el, "orientation", where, path),
        _exact(el, "velocity", where, path),
    )


@dataclass(frozen=True)
class _Obstacle:
    """A kept dynamic obstacle: its shape and its states as an (n, 5) array of time, x, y, orientation, velocity."""

    kind: str
    length: float
    width: float
    states: np.ndarray


def _check_rectangle_offsets(rect: ET.Element, where: str, path: str) -> None:
    """Reject a rectangle with a non-zero ``orientation`` or ``center``: it would put the vehicle away from its state."""
    values = []
    if rect.find("orientation") is not None:
        values.append(_float(rect, "orientation", f"{where} <rectangle>", path))
    center = rect.find("center")
    if center is not None:
        values += [_float(center, "x", f"{where} <rectangle><center>", path), _float(center, "y", f"{where} <center>", path)]
    if any(v != 0.0 for v in values):
        raise ColumnError(f"{where}: rectangle <orientation>/<center> offsets are not supported (expected none or 0)", path)


def _read_obstacle(el: ET.Element, path: str) -> tuple[int, _Obstacle | str]:
    """One dynamic obstacle: ``(id, obstacle)``, or ``(id, reason)`` when it is skipped."""
    oid = _int_attr(el, "id", "dynamicObstacle", path)
    where = f"dynamicObstacle {oid}"
    kind = _text(el, "type", where, path)
    shape = el.find("shape")
    if shape is None or len(shape) == 0:
        raise ColumnError(f"{where}: missing <shape><rectangle> (expected the vehicle's length and width)", path)
    tags = [c.tag for c in shape]
    if tags != ["rectangle"]:
        if all(t in (*UNSUPPORTED_SHAPES, "rectangle") for t in tags):
            return oid, f"shape is {'+'.join(tags)}, expected a single rectangle"
        raise ColumnError(f"{where}: <shape> holds {', '.join(tags)}, expected a <rectangle>", path)
    rect = shape[0]
    length = _float(rect, "length", f"{where} <rectangle>", path)
    width = _float(rect, "width", f"{where} <rectangle>", path)
    if not (length > 0 and width > 0):
        raise ColumnError(f"{where}: rectangle length and width must be > 0 m, got {length} x {width}", path)
    _check_rectangle_offsets(rect, where, path)
    init = el.find("initialState")
    if init is None:
        raise ColumnError(f"{where}: missing <initialState>", path)
    if el.find("trajectory") is None and el.find("occupancySet") is not None:
        return oid, "predicted as an occupancySet, not a trajectory of states"
    states = [init, *el.findall("trajectory/state")]
    arr = _read_states(
        states, [f"{where} initialState"] + [f"{where} trajectory state {i}" for i in range(len(states) - 1)], path
    )
    t = arr[:, 0]
    steps = np.diff(t)
    for bad, message in (
        (steps == 0, "time step {a} is duplicated"),
        (steps < 0, "time steps must increase, got {b} after {a}"),
        (steps > 1, "time steps {a1}..{b1} are missing (expected one state per step)"),
    ):
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            a, b = int(t[i]), int(t[i + 1])
            raise FrameError(f"{where}: " + message.format(a=a, b=b, a1=a + 1, b1=b - 1), path)
    return oid, _Obstacle(kind, length, width, arr)


def _parse_root(path: str) -> ET.Element:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise DataError(f"not a CommonRoad file: not valid XML ({e})", path) from None
    except OSError as e:
        raise DataError(f"cannot read file: {e}", path) from None
    if root.tag != "commonRoad":
        raise DataError(f"not a CommonRoad file: root element is <{root.tag}>, expected <commonRoad>", path)
    version = root.get("commonRoadVersion")
    if version not in SUPPORTED_VERSIONS:
        raise DataError(f"commonRoadVersion is {version!r}, expected one of {SUPPORTED_VERSIONS}", path)
    return root


def read_commonroad(path: str | os.PathLike) -> CommonRoadRecording:
    """Read a CommonRoad 2020a XML file into raw arrays, without building lanes or smoothing.

    :param path: the ``.xml`` file
    :return: the lanelets and the raw obstacle states
    :raises DataError: not XML, not CommonRoad 2020a, or no dynamic obstacle to load
    :raises ColumnError: a required element or attribute is missing or holds the wrong kind of value
    :raises FrameError: an obstacle's time steps are duplicated, decreasing or have gaps
    :raises GeometryError: a lanelet's bounds are missing or degenerate
    """
    spath = str(path)
    root = _parse_root(spath)
    dt_text = root.get("timeStepSize")
    if dt_text is None:
        raise ColumnError("missing attribute 'timeStepSize' on <commonRoad>", spath)
    try:
        dt = float(dt_text)
    except ValueError:
        raise ColumnError(f"timeStepSize={dt_text!r} must be a number", spath) from None
    if not (np.isfinite(dt) and dt > 0):
        raise ColumnError(f"timeStepSize must be > 0 s, got {dt_text!r}", spath)
    lanelets = tuple(_read_lanelet(el, spath) for el in root.findall("lanelet"))
    if not lanelets:
        raise GeometryError("no <lanelet> elements: a scene needs a lane network", spath)

    obstacles = [_read_obstacle(el, spath) for el in root.findall("dynamicObstacle")]
    skipped = {oid: o for oid, o in obstacles if isinstance(o, str)}
    kept = [(oid, o) for oid, o in obstacles if isinstance(o, _Obstacle)]
    if skipped:
        warnings.warn(f"{spath}: skipped {len(skipped)} dynamic obstacles: {skipped}", stacklevel=2)
    if not kept:
        raise DataError(f"no dynamic obstacle to load ({len(obstacles)} in the file, {len(skipped)} skipped)", spath)
    ids = np.array([oid for oid, _ in kept], dtype=np.int64)
    unique, count = np.unique(ids, return_counts=True)
    if (count > 1).any():
        raise DataError(f"dynamicObstacle id {int(unique[count > 1][0])} appears more than once", spath)

    # fill (num_vehicles, num_frames) arrays in one scatter
    states = [o.states for _, o in kept]
    counts = np.array([len(s) for s in states])
    flat = np.concatenate(states)  # (total states, 5): time, x, y, orientation, velocity
    steps = flat[:, 0].astype(np.int64)
    first = int(steps.min())
    num_frames = int(steps.max()) - first + 1
    rows = np.repeat(np.arange(len(kept)), counts)
    cols = steps - first
    shape = (len(kept), num_frames)
    present = np.zeros(shape, dtype=bool)
    present[rows, cols] = True
    arrays = []
    for k in range(1, 5):
        a = np.full(shape, np.nan)
        a[rows, cols] = flat[:, k]
        arrays.append(a)
    return CommonRoadRecording(
        source=spath,
        scene_id=root.get("benchmarkID") or Path(spath).stem,
        version=str(root.get("commonRoadVersion")),
        dt=dt,
        lanelets=lanelets,
        obstacle_ids=ids,
        obstacle_types=tuple(o.kind for _, o in kept),
        length=np.array([o.length for _, o in kept], dtype=np.float64),
        width=np.array([o.width for _, o in kept], dtype=np.float64),
        x=arrays[0],
        y=arrays[1],
        orientation=arrays[2],
        velocity=arrays[3],
        present=present,
        first_frame=first,
        num_obstacles=len(obstacles),
        skipped=skipped,
        num_static_obstacles=len(root.findall("staticObstacle")) + len(root.findall("environmentObstacle")),
    )


def load_commonroad(
    path: str | os.PathLike, smoothing_time: float = DEFAULT_SMOOTHING_TIME, *, implausible: OnImplausible = "error"
) -> Scene:
    """Load one CommonRoad 2020a XML scenario as a :class:`~sb3_psgail.datatypes.scene.Scene`.

    Every dynamic obstacle with a rectangle shape becomes a vehicle; frame ``k`` is time step ``first_frame + k``.
    Obstacles with a circle or polygon shape, or predicted only as an occupancy set, are skipped with a warning and
    listed in ``meta["skipped"]``. Positions are smoothed, and heading and speed derived from the smoothed motion
    (source orientation where the vehicle is nearly still). The roadway's projection structure is built lazily, on
    first projection.

    ``meta`` holds ``num_lanelets``, ``num_lanes``, ``num_obstacles`` (dynamic obstacles in the file),
    ``num_vehicles``, ``num_skipped``, ``skipped`` (id -> reason), ``num_static_obstacles`` (not read),
    ``neighbour_conflicts``, ``version``, ``smoothing_time`` and ``obstacle_types``.

    :param path: the ``.xml`` file
    :param smoothing_time: time constant of the position smoothing; 0 keeps raw positions. Units: s
    :param implausible: ``"error"`` raises on a vehicle moving beyond physical limits (a corrupt state), ``"drop"``
        drops and counts it (see :func:`~sb3_psgail.data.plausibility.check_plausibility`)
    :return: the validated scene
    :raises DataError: (or a subclass) naming the file, the obstacle or lanelet, and what was expected
    """
    _check_smoothing_time(smoothing_time)  # before parsing the file
    return scene_from_recording(read_commonroad(path), smoothing_time, implausible=implausible)


def _check_smoothing_time(smoothing_time: float) -> None:
    if not (math.isfinite(smoothing_time) and smoothing_time >= 0):
        raise ValueError(f"smoothing_time must be a finite number >= 0 s, got {smoothing_time}")


def scene_from_recording(
    rec: CommonRoadRecording, smoothing_time: float = DEFAULT_SMOOTHING_TIME, *, implausible: OnImplausible = "error"
) -> Scene:
    """Build the lanes, smooth the trajectories and assemble the scene of a file already read.

    :param rec: the output of :func:`read_commonroad`
    :param smoothing_time: time constant of the position smoothing; 0 keeps raw positions. Units: s
    :param implausible: ``"error"`` or ``"drop"`` vehicles moving beyond physical limits (see :func:`load_commonroad`)
    :return: the validated scene, as :func:`load_commonroad` returns it
    :raises GeometryError: the lanelets cannot form lanes
    """
    _check_smoothing_time(smoothing_time)
    roadway, notes = build_roadway(rec.lanelets, rec.source)
    x, y, heading, speed = smooth_trajectories(
        rec.x, rec.y, rec.present, rec.dt, source_heading=rec.orientation, smoothing_time=smoothing_time
    )
    meta = {
        "loader": "commonroad",
        "version": rec.version,
        "smoothing_time": smoothing_time,
        "implausible": implausible,
        "num_lanelets": len(rec.lanelets),
        "num_lanes": roadway.num_lanes,
        "num_obstacles": rec.num_obstacles,
        "num_vehicles": len(rec.obstacle_ids),
        "num_skipped": len(rec.skipped),
        "skipped": dict(rec.skipped),
        "num_static_obstacles": rec.num_static_obstacles,
        "neighbour_conflicts": notes,
        "obstacle_types": rec.obstacle_types,
    }
    scene = Scene(
        scene_id=rec.scene_id,
        dt=rec.dt,
        roadway=roadway,
        vehicle_ids=rec.obstacle_ids,
        length=rec.length,
        width=rec.width,
        x=x,
        y=y,
        heading=heading,
        speed=speed,
        present=rec.present,
        first_frame=rec.first_frame,
        source=rec.source,
        meta=meta,
    ).validate()
    return check_plausibility(scene, implausible, raw_xy=(rec.x, rec.y))
