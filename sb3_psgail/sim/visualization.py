"""Top-down drawing, shared by ``DrivingVecEnv.render()`` and the rollout videos (numpy only, no plotting library).

One renderer: :func:`draw_frame` crops a road raster (:func:`road_raster`, lane quadrilaterals and their edges as
markings, drawn once) and draws the vehicles as oriented boxes, then a legend. :func:`render_state` draws a simulator
state with it; :func:`sb3_psgail.evaluation.render.render_rollout` draws every step of a rollout with it.

Colours: road dark grey with light lane markings; vehicles replaying the log grey; controlled vehicles blue, yellow
while offroad, red in a collision (a replayed vehicle they hit is red too); the logged position of each controlled
vehicle as an orange outline ("ghost"). Every frame carries a legend of these colours.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from sb3_psgail.datatypes.roadway import Roadway
    from sb3_psgail.sim.simulator import Simulator, SimState

#: Colours (RGB) of the drawing.
BACKGROUND = (30, 30, 30)
ROAD = (70, 70, 70)
MARKING = (200, 200, 200)
LOGGED = (160, 160, 160)
CONTROLLED = (40, 120, 230)
COLLIDING = (230, 40, 40)
OFFROAD = (240, 220, 40)
#: Outline colour of the logged position of a controlled vehicle.
GHOST = (250, 160, 40)
TEXT = (240, 240, 240)
#: The legend of every frame: (label, colour, drawn as an outline)
LEGEND: tuple[tuple[str, tuple[int, int, int], bool], ...] = (
    ("controlled", CONTROLLED, False),
    ("replayed", LOGGED, False),
    ("logged ghost", GHOST, True),
    ("collision", COLLIDING, False),
    ("offroad", OFFROAD, False),
)

# 3 x 5 pixel glyphs of the characters of time stamps and legends
_GLYPHS: dict[str, tuple[str, ...]] = {
    "0": ("111", "101", "101", "101", "111"),
    "1": ("010", "110", "010", "010", "111"),
    "2": ("111", "001", "111", "100", "111"),
    "3": ("111", "001", "111", "001", "111"),
    "4": ("101", "101", "111", "001", "001"),
    "5": ("111", "100", "111", "001", "111"),
    "6": ("111", "100", "111", "101", "111"),
    "7": ("111", "001", "001", "001", "001"),
    "8": ("111", "101", "111", "101", "111"),
    "9": ("111", "101", "111", "001", "111"),
    ".": ("000", "000", "000", "000", "010"),
    "-": ("000", "000", "111", "000", "000"),
    "=": ("000", "111", "000", "111", "000"),
    " ": ("000", "000", "000", "000", "000"),
    "a": ("000", "011", "101", "101", "011"),
    "b": ("100", "110", "101", "101", "110"),
    "c": ("000", "011", "100", "100", "011"),
    "d": ("001", "011", "101", "101", "011"),
    "e": ("000", "010", "111", "100", "011"),
    "f": ("011", "010", "111", "010", "010"),
    "g": ("000", "011", "101", "011", "110"),
    "h": ("100", "110", "101", "101", "101"),
    "i": ("010", "000", "010", "010", "010"),
    "k": ("100", "101", "110", "110", "101"),
    "l": ("110", "010", "010", "010", "111"),
    "m": ("000", "111", "111", "101", "101"),
    "n": ("000", "110", "101", "101", "101"),
    "o": ("000", "010", "101", "101", "010"),
    "p": ("000", "110", "101", "110", "100"),
    "r": ("000", "101", "110", "100", "100"),
    "s": ("000", "111", "110", "011", "111"),
    "t": ("010", "111", "010", "010", "011"),
    "u": ("000", "101", "101", "101", "011"),
    "v": ("000", "101", "101", "101", "010"),
    "w": ("000", "101", "101", "111", "111"),
    "x": ("000", "101", "010", "010", "101"),
    "y": ("000", "101", "011", "001", "110"),
}


def draw_text(img: np.ndarray, text: str, row: int, col: int, scale: int = 3, colour: tuple[int, int, int] = TEXT) -> None:
    """Write ``text`` (digits, lower-case letters, ``.-=`` and spaces) into an RGB image in place, on a dark box.

    :param img: (H, W, 3) uint8 image
    :param text: the text
    :param row: top pixel row
    :param col: left pixel column
    :param scale: pixels per glyph pixel
    :param colour: RGB of the text
    """
    bad = sorted(set(text) - set(_GLYPHS))
    if bad:
        raise ValueError(f"draw_text cannot draw {bad}; it knows {''.join(sorted(_GLYPHS))!r}")
    h, w = 5 * scale, (4 * len(text) - 1) * scale
    r0, c0 = max(row - scale, 0), max(col - scale, 0)
    img[r0 : row + h + scale, c0 : col + w + scale] = (0, 0, 0)
    for i, ch in enumerate(text):
        bits = np.array([[c == "1" for c in line] for line in _GLYPHS[ch]])
        mask = np.kron(bits, np.ones((scale, scale), dtype=bool))
        top, left = row, col + 4 * i * scale
        region = img[top : top + mask.shape[0], left : left + mask.shape[1]]
        region[mask[: region.shape[0], : region.shape[1]]] = colour


def draw_legend(img: np.ndarray, scale: int = 2) -> None:
    """Draw :data:`LEGEND` along the bottom of an RGB image in place, wrapping to more rows when it is narrow.

    :param img: (H, W, 3) uint8 image
    :param scale: pixels per glyph pixel
    """
    height, width = img.shape[:2]
    swatch, gap, row_h = 4 * scale, 3 * scale, 7 * scale
    entries = [(label, colour, outline, swatch + scale + (4 * len(label) - 1) * scale) for label, colour, outline in LEGEND]
    rows: list[list[tuple[str, tuple[int, int, int], bool, int]]] = [[]]
    used = 0
    for entry in entries:  # greedy wrap: as many entries per row as fit
        if rows[-1] and used + entry[3] > width - 2 * gap:
            rows.append([])
            used = 0
        rows[-1].append(entry)
        used += entry[3] + gap
    top = height - len(rows) * row_h - scale
    for r, row in enumerate(rows):
        y, x = top + r * row_h, gap
        for label, colour, outline, w in row:
            box = img[max(y, 0) : y + 5 * scale, x : x + swatch]
            box[:] = (0, 0, 0) if outline else colour
            if outline:
                box[:scale], box[-scale:], box[:, :scale], box[:, -scale:] = colour, colour, colour, colour
            draw_text(img, label, y, x + swatch + scale, scale=scale)
            x += w + gap


def _fill_box(
    img: np.ndarray,
    u: float,
    v: float,
    heading: float,
    length: float,
    width: float,
    scale: float,
    colour: tuple,
    outline: bool,
) -> None:
    """Draw one oriented box given in view coordinates (u right, v up, metres from the image centre)."""
    height, width_px = img.shape[:2]
    cu, cv = width_px / 2 + u * scale, height / 2 - v * scale  # pixel column and row of the centre
    reach = np.hypot(length, width) / 2 * scale + 1
    c0, c1 = int(max(np.floor(cu - reach), 0)), int(min(np.ceil(cu + reach), width_px))
    r0, r1 = int(max(np.floor(cv - reach), 0)), int(min(np.ceil(cv + reach), height))
    if c0 >= c1 or r0 >= r1:
        return
    cols = (np.arange(c0, c1) + 0.5 - width_px / 2) / scale - u
    rows = (height / 2 - np.arange(r0, r1) - 0.5) / scale - v
    du, dv = np.meshgrid(cols, rows)
    c, s = np.cos(heading), np.sin(heading)
    lon, lat = np.abs(du * c + dv * s), np.abs(-du * s + dv * c)
    inside = (lon <= length / 2) & (lat <= width / 2)
    if outline:
        edge = 1.5 / scale  # about one and a half pixels of outline
        inside &= (lon >= length / 2 - edge) | (lat >= width / 2 - edge)
    img[r0:r1, c0:c1][inside] = colour


def fill_boxes(
    img: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    scale: float,
    colours: Sequence[tuple[int, int, int]],
    outline: bool,
) -> None:
    """Draw boxes (view coordinates, headings relative to the view) one by one; each touches only its own pixels."""
    for j in range(len(u)):  # drawing: a few dozen small boxes per frame
        _fill_box(
            img, float(u[j]), float(v[j]), float(heading[j]), float(length[j]), float(width[j]), scale, colours[j], outline
        )


def _to_view(x: np.ndarray, y: np.ndarray, ca: float, sa: float, cu: float, cv: float) -> tuple[np.ndarray, np.ndarray]:
    """World points to view coordinates: rotated by the view angle (cosine ``ca``, sine ``sa``), centred on (cu, cv)."""
    return x * ca + y * sa - cu, -x * sa + y * ca - cv


class RoadRaster:
    """The road drawn once over the whole area the view sweeps, in the rotated frame."""

    def __init__(self, image: np.ndarray, u_min: float, v_max: float, scale: float) -> None:
        self.image = image
        self.u_min = u_min
        self.v_max = v_max
        self.scale = scale


def road_raster(
    roadway: Roadway, ang: float, scale: float, cu: np.ndarray, cv: np.ndarray, width: int, height: int
) -> RoadRaster:
    """The road under every view centre ``(cu[t], cv[t])`` (rotated frame), drawn once.

    Lanes are painted as quadrilaterals (one per centreline segment, with round joins), then their edges as markings.

    :param roadway: the lanes
    :param ang: view angle (the direction that points right). Units: rad
    :param scale: px per m
    :param cu: (num_frames,) view centres along the rotated x axis. Units: m
    :param cv: (num_frames,) view centres along the rotated y axis. Units: m
    :param width: frame width. Units: px
    :param height: frame height. Units: px
    :return: the raster, to be cropped per frame by :func:`draw_frame`
    """
    half_u, half_v = width / 2 / scale, height / 2 / scale
    u_min, u_max = float(cu.min() - half_u - 2 / scale), float(cu.max() + half_u + 2 / scale)
    v_min, v_max = float(cv.min() - half_v - 2 / scale), float(cv.max() + half_v + 2 / scale)
    n_cols = int(np.ceil((u_max - u_min) * scale)) + 2
    n_rows = int(np.ceil((v_max - v_min) * scale)) + 2
    img = np.empty((n_rows, n_cols, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    ca, sa = np.cos(ang), np.sin(ang)
    marks: list[tuple[np.ndarray, np.ndarray]] = []
    for lane in roadway.lanes:  # drawing: once per lane, then once per segment within the raster
        x, y = lane.centerline[:, 0], lane.centerline[:, 1]
        # pixel coordinates (column, row) of the centreline and the half width in pixels
        col = (x * ca + y * sa - u_min) * scale
        row = (v_max - (-x * sa + y * ca)) * scale
        pts = np.stack([col, row], axis=1)
        half = lane.width / 2 * scale
        d = np.diff(pts, axis=0)
        seg_len = np.hypot(d[:, 0], d[:, 1])
        ok = seg_len > 1e-9
        normal = np.zeros_like(d)
        normal[ok] = np.stack([-d[ok, 1], d[ok, 0]], axis=1) / seg_len[ok, None]
        left0, left1 = pts[:-1] + normal * half[:-1, None], pts[1:] + normal * half[1:, None]
        right0, right1 = pts[:-1] - normal * half[:-1, None], pts[1:] - normal * half[1:, None]
        for seg in np.flatnonzero(ok).tolist():
            _fill_polygon(img, np.stack([left0[seg], left1[seg], right1[seg], right0[seg]]), ROAD)
        for vertex in range(len(pts)):
            _fill_disc(img, pts[vertex], half[vertex], ROAD)
        marks.append((left0[ok], left1[ok]))
        marks.append((right0[ok], right1[ok]))
    thickness = max(1.2, 0.15 * scale)  # Units: px; at least about one pixel so lines stay unbroken
    for a, b in marks:
        for seg in range(len(a)):
            _draw_segment(img, a[seg], b[seg], thickness, MARKING)
    return RoadRaster(img, u_min, v_max, scale)


def _bbox(img: np.ndarray, pts: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Pixel centres (columns, rows as a meshgrid) of the bounding box of ``pts`` (n, 2), or None if off the image."""
    c0 = max(int(np.floor(pts[:, 0].min() - pad)), 0)
    c1 = min(int(np.ceil(pts[:, 0].max() + pad)) + 1, img.shape[1])
    r0 = max(int(np.floor(pts[:, 1].min() - pad)), 0)
    r1 = min(int(np.ceil(pts[:, 1].max() + pad)) + 1, img.shape[0])
    if c0 >= c1 or r0 >= r1:
        return None
    return np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)


def _fill_polygon(img: np.ndarray, pts: np.ndarray, colour: tuple[int, int, int]) -> None:
    """Fill a convex polygon (n, 2) of pixel coordinates, either orientation."""
    grid = _bbox(img, pts, 0.0)
    if grid is None:
        return
    cc, rr = grid
    edges = np.roll(pts, -1, axis=0) - pts
    cross = edges[:, 0, None, None] * (rr - pts[:, 1, None, None]) - edges[:, 1, None, None] * (cc - pts[:, 0, None, None])
    inside = (cross >= 0).all(axis=0) | (cross <= 0).all(axis=0)
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def _fill_disc(img: np.ndarray, centre: np.ndarray, radius: float, colour: tuple[int, int, int]) -> None:
    grid = _bbox(img, centre[None, :], radius)
    if grid is None:
        return
    cc, rr = grid
    inside = (cc - centre[0]) ** 2 + (rr - centre[1]) ** 2 <= radius**2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def _draw_segment(img: np.ndarray, a: np.ndarray, b: np.ndarray, thickness: float, colour: tuple[int, int, int]) -> None:
    """Pixels within ``thickness / 2`` of the segment a-b (pixel coordinates)."""
    grid = _bbox(img, np.stack([a, b]), thickness)
    if grid is None:
        return
    cc, rr = grid
    d = b - a
    u = np.clip(((cc - a[0]) * d[0] + (rr - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    dist = np.hypot(cc - a[0] - u * d[0], rr - a[1] - u * d[1])
    inside = dist <= thickness / 2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


class Boxes(NamedTuple):
    """Oriented vehicle boxes in world coordinates; all fields (n,)."""

    x: np.ndarray
    """Units: m"""
    y: np.ndarray
    """Units: m"""
    heading: np.ndarray
    """Units: rad"""
    length: np.ndarray
    """Units: m"""
    width: np.ndarray
    """Units: m"""


def draw_frame(
    road: RoadRaster,
    view: tuple[float, float, float],
    size: tuple[int, int],
    replayed: Boxes,
    replayed_colours: Sequence[tuple[int, int, int]],
    controlled: Boxes,
    controlled_colours: Sequence[tuple[int, int, int]],
    ghosts: Boxes | None = None,
    time_s: float | None = None,
    legend: bool = True,
) -> np.ndarray:
    """One frame: the road cropped around the view centre, replayed vehicles, ghosts, controlled vehicles, legend.

    :param road: the raster from :func:`road_raster` (built with the same angle and scale)
    :param view: ``(angle, cu, cv)``: view angle (rad) and view centre in the rotated frame (m)
    :param size: ``(width, height)`` in px
    :param replayed: vehicles that replay the log
    :param replayed_colours: one colour per replayed vehicle
    :param controlled: the controlled vehicles
    :param controlled_colours: one colour per controlled vehicle
    :param ghosts: logged boxes of the controlled vehicles, drawn as outlines (None: none)
    :param time_s: time since the start, written in the top-left corner (None: not written). Units: s
    :param legend: draw :data:`LEGEND` along the bottom
    :return: (height, width, 3) uint8 image
    """
    ang, cu, cv = view
    width, height = size
    scale = road.scale
    r_off = round((road.v_max - cv) * scale - height / 2)
    c_off = round((cu - road.u_min) * scale - width / 2)
    img = road.image[r_off : r_off + height, c_off : c_off + width].copy()
    centre = (np.cos(ang), np.sin(ang), cu, cv)
    for boxes, colours, outline in (
        (replayed, replayed_colours, False),
        (ghosts, None, True),
        (controlled, controlled_colours, False),
    ):
        if boxes is None or len(boxes.x) == 0:
            continue
        u, v = _to_view(boxes.x, boxes.y, *centre)
        fill_boxes(
            img, u, v, boxes.heading - ang, boxes.length, boxes.width, scale,
            [GHOST] * len(u) if colours is None else colours, outline=outline,
        )  # fmt: skip
    if time_s is not None:
        draw_text(img, f"t = {time_s:.1f} s", 8, 8)
    if legend:
        draw_legend(img)
    return img


def render_state(
    sim: Simulator,
    state: SimState,
    instance: int = 0,
    width: int = 800,
    height: int = 300,
    view_length: float | None = None,
    legend: bool = True,
) -> np.ndarray:
    """Draw one instance of a simulator state with :func:`draw_frame`, as the rollout videos draw each step.

    The view is centred on the controlled vehicles (or all vehicles) of the instance and rotated so that their mean
    heading points right.

    :param sim: the simulator (for the recordings and their roadways)
    :param state: the state to draw
    :param instance: which instance
    :param width: image width. Units: px
    :param height: image height. Units: px
    :param view_length: metres shown across the width (default: fit the vehicles, within 120-250 m)
    :param legend: draw the colour legend
    :return: (height, width, 3) uint8 image
    """
    if not 0 <= instance < state.num_instances:
        raise ValueError(f"instance must be in 0..{state.num_instances - 1}, got {instance}")
    rows = np.flatnonzero((state.inst == instance) & state.present)
    ctrl = state.is_controlled[rows]
    focus = rows[ctrl] if ctrl.any() else rows
    cx, cy = float(np.mean(state.x[focus])), float(np.mean(state.y[focus]))
    ang = float(np.arctan2(np.mean(np.sin(state.heading[focus])), np.mean(np.cos(state.heading[focus]))))
    if view_length is None:
        span = np.hypot(state.x[rows] - cx, state.y[rows] - cy).max() * 2 + 20 if len(rows) else 120.0
        view_length = float(np.clip(span, 120.0, 250.0))
    scale = width / view_length  # px per m
    ca, sa = np.cos(ang), np.sin(ang)
    cu, cv = cx * ca + cy * sa, -cx * sa + cy * ca  # view centre in the rotated frame
    spec = state.specs[instance]
    scene = sim.scenes[spec.scene]
    road = road_raster(scene.roadway, ang, scale, np.array([cu]), np.array([cv]), width, height)
    # flags of the controlled vehicles (state.controlled order), spread over all vehicles
    result = sim.observe(state)
    colliding = np.zeros(state.num_vehicles, dtype=bool)
    offroad = np.zeros(state.num_vehicles, dtype=bool)
    colliding[state.controlled] = result.is_colliding
    offroad[state.controlled] = result.is_offroad
    mine, others = rows[ctrl], rows[~ctrl]

    def boxes(idx: np.ndarray) -> Boxes:
        return Boxes(state.x[idx], state.y[idx], state.heading[idx], state.length[idx], state.width[idx])

    # the log at the same frame, for the controlled vehicles that the recording still shows there
    frame = spec.start + int(state.t[instance])
    vids = state.vid[mine]
    if frame < scene.num_frames:
        seen = scene.present[vids, frame]
        v = vids[seen]
        ghosts = Boxes(scene.x[v, frame], scene.y[v, frame], scene.heading[v, frame], scene.length[v], scene.width[v])
    else:
        ghosts = None
    return draw_frame(
        road, (ang, cu, cv), (width, height),
        boxes(others), [LOGGED] * len(others),
        boxes(mine), [vehicle_colour(bool(colliding[j]), bool(offroad[j])) for j in mine],
        ghosts=ghosts, time_s=float(state.t[instance]) * sim.dt, legend=legend,
    )  # fmt: skip


def vehicle_colour(colliding: bool, offroad: bool) -> tuple[int, int, int]:
    """The colour of a controlled vehicle: a collision first, then offroad."""
    return COLLIDING if colliding else OFFROAD if offroad else CONTROLLED
