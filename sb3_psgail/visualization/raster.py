"""Raster primitives of the top-down pictures (numpy only): palette, canvas, world-to-pixel transform, shapes, text.

Everything here draws into an (H, W, 3) uint8 image in place and knows nothing of scenes or simulators;
:mod:`sb3_psgail.visualization.frame` composes a picture of the road and its vehicles from these pieces.

Coordinates: a *view angle* rotates the world so that it points right. World points ``(x, y)`` become rotated points
``(u, v)`` (:func:`rotate`); a :class:`PixelTransform` then maps them to pixel coordinates (column right, row down).
Box drawing takes *view coordinates*: metres from the image centre, u right and v up.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, TypeVar

import numpy as np

Colour = tuple[int, int, int]
_Coord = TypeVar("_Coord", np.ndarray, float)

#: Colours (RGB) of the drawing.
BACKGROUND: Colour = (30, 30, 30)
ROAD: Colour = (70, 70, 70)
MARKING: Colour = (200, 200, 200)
LOGGED: Colour = (160, 160, 160)
CONTROLLED: Colour = (40, 120, 230)
COLLIDING: Colour = (230, 40, 40)
OFFROAD: Colour = (240, 220, 40)
#: Outline colour of the logged position of a controlled vehicle.
GHOST: Colour = (250, 160, 40)
TEXT: Colour = (240, 240, 240)
#: The legend of every frame: (label, colour, drawn as an outline)
LEGEND: tuple[tuple[str, Colour, bool], ...] = (
    ("controlled", CONTROLLED, False),
    ("replayed", LOGGED, False),
    ("logged ghost", GHOST, True),
    ("collision", COLLIDING, False),
    ("offroad", OFFROAD, False),
)


def vehicle_colour(colliding: bool, offroad: bool) -> Colour:
    """The colour of a controlled vehicle: a collision first, then offroad."""
    return COLLIDING if colliding else OFFROAD if offroad else CONTROLLED


# ----------------------------------------------------------------------------------------------------------------------
# canvas and transform
def canvas(height: int, width: int, colour: Colour = BACKGROUND) -> np.ndarray:
    """A blank image.

    :param height: rows. Units: px
    :param width: columns. Units: px
    :param colour: RGB fill
    :return: (height, width, 3) uint8
    """
    if height < 1 or width < 1:
        raise ValueError(f"canvas height and width must be >= 1, got height={height}, width={width}")
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = colour
    return img


def rotate(x: _Coord, y: _Coord, cos_a: float, sin_a: float) -> tuple[_Coord, _Coord]:
    """World points in the frame rotated by the view angle (cosine ``cos_a``, sine ``sin_a``), so that it points right.

    :param x: world x, a float or any shape. Units: m
    :param y: world y, same shape. Units: m
    :return: ``(u, v)``, same shape. Units: m
    """
    return x * cos_a + y * sin_a, -x * sin_a + y * cos_a


class PixelTransform(NamedTuple):
    """World metres to the pixel coordinates of an image: rotate by the view angle, then pixel (0, 0) at ``(u0, v0)``."""

    cos_a: float
    """Cosine of the view angle."""
    sin_a: float
    """Sine of the view angle."""
    u0: float
    """Rotated u at the left edge of the image. Units: m"""
    v0: float
    """Rotated v at the top edge of the image. Units: m"""
    scale: float
    """Units: px per m"""

    def to_pixels(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points to (column, row) pixel coordinates (pixel ``c`` spans ``[c, c + 1)``).

        :param x: world x, any shape. Units: m
        :param y: world y, same shape. Units: m
        :return: ``(col, row)``, same shape. Units: px
        """
        u, v = rotate(x, y, self.cos_a, self.sin_a)
        return (u - self.u0) * self.scale, (self.v0 - v) * self.scale


# ----------------------------------------------------------------------------------------------------------------------
# shapes in pixel coordinates
def _bbox(img: np.ndarray, pts: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Pixel centres (columns, rows as a meshgrid) of the bounding box of ``pts`` (n, 2), or None if off the image."""
    c0 = max(int(np.floor(pts[:, 0].min() - pad)), 0)
    c1 = min(int(np.ceil(pts[:, 0].max() + pad)) + 1, img.shape[1])
    r0 = max(int(np.floor(pts[:, 1].min() - pad)), 0)
    r1 = min(int(np.ceil(pts[:, 1].max() + pad)) + 1, img.shape[0])
    if c0 >= c1 or r0 >= r1:
        return None
    return np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)


def fill_polygon(img: np.ndarray, pts: np.ndarray, colour: Colour) -> None:
    """Fill a convex polygon given in pixel coordinates, either orientation, in place.

    :param img: (H, W, 3) uint8 image
    :param pts: (n, 2) vertices as (column, row). Units: px
    :param colour: RGB fill
    """
    grid = _bbox(img, pts, 0.0)
    if grid is None:
        return
    cc, rr = grid
    edges = np.roll(pts, -1, axis=0) - pts
    cross = edges[:, 0, None, None] * (rr - pts[:, 1, None, None]) - edges[:, 1, None, None] * (cc - pts[:, 0, None, None])
    inside = (cross >= 0).all(axis=0) | (cross <= 0).all(axis=0)
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def fill_disc(img: np.ndarray, centre: np.ndarray, radius: float, colour: Colour) -> None:
    """Fill the pixels whose centres lie within ``radius`` of ``centre`` (pixel coordinates), in place.

    :param img: (H, W, 3) uint8 image
    :param centre: (2,) as (column, row). Units: px
    :param radius: Units: px
    :param colour: RGB fill
    """
    grid = _bbox(img, centre[None, :], radius)
    if grid is None:
        return
    cc, rr = grid
    inside = (cc - centre[0]) ** 2 + (rr - centre[1]) ** 2 <= radius**2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def draw_segment(img: np.ndarray, a: np.ndarray, b: np.ndarray, thickness: float, colour: Colour) -> None:
    """Colour the pixels within ``thickness / 2`` of the segment a-b (pixel coordinates), in place.

    :param img: (H, W, 3) uint8 image
    :param a: (2,) one end as (column, row). Units: px
    :param b: (2,) the other end. Units: px
    :param thickness: Units: px
    :param colour: RGB of the line
    """
    grid = _bbox(img, np.stack([a, b]), thickness)
    if grid is None:
        return
    cc, rr = grid
    d = b - a
    u = np.clip(((cc - a[0]) * d[0] + (rr - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    dist = np.hypot(cc - a[0] - u * d[0], rr - a[1] - u * d[1])
    inside = dist <= thickness / 2
    img[rr[inside].astype(np.int64), cc[inside].astype(np.int64)] = colour


def fill_ribbon(
    img: np.ndarray, pts: np.ndarray, half_width: np.ndarray, colour: Colour
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Fill a polyline widened to a ribbon (a lane), in place: one quadrilateral per segment, round joins.

    :param img: (H, W, 3) uint8 image
    :param pts: (n, 2) polyline as (column, row). Units: px
    :param half_width: (n,) half width at each vertex. Units: px
    :param colour: RGB fill
    :return: the two edges, each as ``(start, end)`` (m, 2) arrays of its segments (zero-length segments left out), for
        :func:`draw_segment`
    """
    d = np.diff(pts, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    ok = seg_len > 1e-9
    normal = np.zeros_like(d)
    normal[ok] = np.stack([-d[ok, 1], d[ok, 0]], axis=1) / seg_len[ok, None]
    left0, left1 = pts[:-1] + normal * half_width[:-1, None], pts[1:] + normal * half_width[1:, None]
    right0, right1 = pts[:-1] - normal * half_width[:-1, None], pts[1:] - normal * half_width[1:, None]
    for seg in np.flatnonzero(ok).tolist():  # drawing: once per segment of the polyline
        fill_polygon(img, np.stack([left0[seg], left1[seg], right1[seg], right0[seg]]), colour)
    for vertex in range(len(pts)):
        fill_disc(img, pts[vertex], half_width[vertex], colour)
    return (left0[ok], left1[ok]), (right0[ok], right1[ok])


# ----------------------------------------------------------------------------------------------------------------------
# boxes in view coordinates
def _fill_box(
    img: np.ndarray,
    u: float,
    v: float,
    heading: float,
    length: float,
    width: float,
    scale: float,
    colour: Colour,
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
    colours: Sequence[Colour],
    outline: bool,
) -> None:
    """Draw oriented boxes one by one, in place; each touches only its own pixels, so later boxes cover earlier ones.

    :param img: (H, W, 3) uint8 image
    :param u: (n,) centres, rightwards from the image centre. Units: m
    :param v: (n,) centres, upwards from the image centre. Units: m
    :param heading: (n,) relative to the view (0 points right). Units: rad
    :param length: (n,) Units: m
    :param width: (n,) Units: m
    :param scale: Units: px per m
    :param colours: one RGB per box
    :param outline: draw only an outline of about 1.5 px instead of filling
    """
    if len(colours) != len(u):
        raise ValueError(f"fill_boxes needs one colour per box: {len(u)} boxes, {len(colours)} colours")
    for j in range(len(u)):  # drawing: a few dozen small boxes per frame
        _fill_box(
            img, float(u[j]), float(v[j]), float(heading[j]), float(length[j]), float(width[j]), scale, colours[j], outline
        )


# ----------------------------------------------------------------------------------------------------------------------
# text and legend: 3 x 5 pixel glyphs of the characters of time stamps and legends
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
    "j": ("001", "000", "001", "101", "010"),
    "q": ("000", "011", "101", "011", "001"),
    "z": ("000", "111", "001", "010", "111"),
    "/": ("001", "001", "010", "100", "100"),
    "_": ("000", "000", "000", "000", "111"),
    ":": ("000", "010", "000", "010", "000"),
    "+": ("000", "010", "111", "010", "000"),
    "(": ("010", "100", "100", "100", "010"),
    ")": ("010", "001", "001", "001", "010"),
}


def printable(text: str) -> str:
    """``text`` in the characters :func:`draw_text` knows: lower case, anything else as ``-``."""
    return "".join(c if c in _GLYPHS else "-" for c in text.lower())


def draw_text(img: np.ndarray, text: str, row: int, col: int, scale: int = 3, colour: Colour = TEXT) -> None:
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


def draw_scale_bar(img: np.ndarray, scale: float, row: int, col: int, colour: Colour = TEXT) -> float:
    """Draw a horizontal scale bar of a round length (5, 10, 20, 50 or 100 m, the longest that fits in a fifth of the
    width) with its length written beside it, in place.

    :param img: (H, W, 3) uint8 image
    :param scale: px per m
    :param row: top pixel row
    :param col: left pixel column
    :param colour: RGB of the bar and its text
    :return: the length drawn. Units: m
    """
    width = img.shape[1]
    fits = [m for m in (5.0, 10.0, 20.0, 50.0, 100.0) if m * scale <= width / 5]
    metres = fits[-1] if fits else 5.0
    n = max(round(metres * scale), 1)
    label = f"{metres:g} m"
    img[max(row - 3, 0) : row + 12, max(col - 3, 0) : col + n + 6 + (4 * len(label) - 1) * 2 + 3] = (0, 0, 0)
    img[row + 3 : row + 6, col : col + n] = colour  # the bar
    img[row : row + 9, col : col + 2] = colour  # its end ticks
    img[row : row + 9, col + n - 2 : col + n] = colour
    draw_text(img, label, row + 1, col + n + 6, scale=2, colour=colour)
    return metres


def draw_legend(img: np.ndarray, scale: int = 2, legend: Sequence[tuple[str, Colour, bool]] = LEGEND) -> None:
    """Draw a legend along the bottom of an RGB image in place, wrapping to more rows when it is narrow.

    :param img: (H, W, 3) uint8 image
    :param scale: pixels per glyph pixel
    :param legend: (label, colour, drawn as an outline) entries; default :data:`LEGEND`
    """
    height, width = img.shape[:2]
    swatch, gap, row_h = 4 * scale, 3 * scale, 7 * scale
    entries = [(label, colour, outline, swatch + scale + (4 * len(label) - 1) * scale) for label, colour, outline in legend]
    rows: list[list[tuple[str, Colour, bool, int]]] = [[]]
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
