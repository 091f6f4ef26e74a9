"""Raster primitives against pictures known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_psgail.visualization.raster import (
    BACKGROUND,
    LEGEND,
    TEXT,
    PixelTransform,
    canvas,
    draw_legend,
    draw_segment,
    draw_text,
    fill_boxes,
    fill_disc,
    fill_polygon,
    fill_ribbon,
    rotate,
)

RED = (255, 0, 0)


def count(img: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int((img == np.array(colour, dtype=np.uint8)).all(axis=-1).sum())


def test_canvas() -> None:
    img = canvas(3, 5)
    assert img.shape == (3, 5, 3) and img.dtype == np.uint8 and count(img, BACKGROUND) == 15
    with pytest.raises(ValueError, match="width must be >= 1"):
        canvas(3, 0)


def test_world_to_pixel_transform() -> None:
    # a view angle of 90 degrees: world north points right
    u, v = rotate(np.array([0.0, 1.0]), np.array([1.0, 0.0]), 0.0, 1.0)
    np.testing.assert_allclose(u, [1.0, 0.0])
    np.testing.assert_allclose(v, [0.0, -1.0])
    to_px = PixelTransform(1.0, 0.0, u0=-10.0, v0=5.0, scale=2.0)
    col, row = to_px.to_pixels(np.array([-10.0, 0.0, 2.5]), np.array([5.0, 0.0, -1.0]))
    np.testing.assert_allclose(col, [0.0, 20.0, 25.0])  # (x - u0) * scale
    np.testing.assert_allclose(row, [0.0, 10.0, 12.0])  # (v0 - y) * scale: rows grow downwards


def test_polygon_disc_and_segment_fill_the_pixels_whose_centres_they_cover() -> None:
    img = canvas(20, 20)
    fill_polygon(img, np.array([[2.0, 2.0], [6.0, 2.0], [6.0, 5.0], [2.0, 5.0]]), RED)
    assert count(img, RED) == 4 * 3 and (img[2:5, 2:6] == RED).all()
    img = canvas(20, 20)
    fill_disc(img, np.array([10.0, 10.0]), 1.0, RED)  # the four pixel centres at distance sqrt(0.5)
    assert count(img, RED) == 4
    img = canvas(20, 20)
    draw_segment(img, np.array([2.0, 10.5]), np.array([12.0, 10.5]), 1.0, RED)  # along the centres of row 10
    assert count(img, RED) == 12 and (img[10, 1:13] == RED).all()  # round caps: centres 1.5 and 12.5 are 0.5 px away
    fill_polygon(img, np.array([[30.0, 30.0], [40.0, 30.0], [40.0, 40.0]]), (0, 0, 255))  # off the image: nothing
    assert count(img, (0, 0, 255)) == 0


def test_ribbon_is_a_lane_with_its_two_edges() -> None:
    img = canvas(20, 40)
    pts = np.array([[5.0, 10.0], [20.0, 10.0], [20.0, 10.0], [35.0, 10.0]])  # a repeated vertex: a zero-length segment
    (l0, l1), (r0, r1) = fill_ribbon(img, pts, np.full(4, 3.0), RED)
    assert len(l0) == len(r0) == 2  # the zero-length segment has no edge
    np.testing.assert_allclose(l0[:, 1], [13.0, 13.0])  # the normal (-dy, dx) of a rightward segment points down
    np.testing.assert_allclose(r1[:, 1], [7.0, 7.0])
    np.testing.assert_allclose(np.r_[l0[:, 0], l1[:, 0]], [5.0, 20.0, 20.0, 35.0])
    assert (img[7:13, 5:35] == RED).all() and count(img, RED) >= 30 * 6


def test_boxes_cover_their_area_and_outlines_only_their_edge() -> None:
    img = canvas(100, 100)
    # a 20 m x 10 m box at the centre, 2 px per m, turned by 90 degrees: 20 px wide and 40 px tall
    fill_boxes(img, np.zeros(1), np.zeros(1), np.full(1, np.pi / 2), np.full(1, 20.0), np.full(1, 10.0), 2.0, [RED], False)
    rows, cols = np.nonzero((img == RED).all(axis=-1))
    assert count(img, RED) == 20 * 40 and (rows.min(), rows.max(), cols.min(), cols.max()) == (30, 69, 40, 59)
    ring = canvas(100, 100)
    fill_boxes(ring, np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 20.0), np.full(1, 10.0), 2.0, [RED], True)
    assert count(ring, RED) == 40 * 20 - 36 * 16 and (ring[50, 50] == BACKGROUND).all()  # a 2 px ring (1.5 px edge)
    with pytest.raises(ValueError, match="one colour per box"):
        fill_boxes(img, np.zeros(2), np.zeros(2), np.zeros(2), np.ones(2), np.ones(2), 2.0, [RED], False)


def test_draw_text() -> None:
    img = np.zeros((30, 80, 3), dtype=np.uint8)
    draw_text(img, "t = 1.5 s", 5, 5, scale=2)
    assert count(img, TEXT) > 20
    with pytest.raises(ValueError, match="cannot draw"):
        draw_text(img, "HELLO", 0, 0)


@pytest.mark.parametrize("width", [800, 300])
def test_legend_wraps_when_narrow(width: int) -> None:
    img = canvas(120, width)
    draw_legend(img)
    drawn = np.flatnonzero((img != np.array(BACKGROUND, dtype=np.uint8)).any(axis=(1, 2)))
    lines = 1 if width == 800 else 2  # 14 px per line at scale 2
    assert drawn.min() >= 120 - lines * 14 - 2 - 2 and drawn.max() < 120
    for _, colour, _ in LEGEND:
        assert count(img, colour) > 0, colour
