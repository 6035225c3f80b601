"""Polygon and thick-segment rasterisation against closed-form areas and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from flatlands.scenes.polygons import (
    SceneGrid,
    fill_polygons,
    polygon_signed_area,
    ring_edges,
    thick_segments,
)

RES = 0.01


def _grid(size_m: float = 3.0, origin=(-0.5, -0.5), res: float = RES) -> SceneGrid:
    n = round(size_m / res)
    return SceneGrid(rows=n, cols=n, origin_m=origin, resolution_m=res)


def _area_tolerance(rings, res: float) -> float:
    """Bound on |raster area - true area|: only cells a boundary edge passes through can be
    misclassified, and a segment passes through at most |dx|/r + |dy|/r + 2 cells."""
    edges = ring_edges(rings)
    spans = np.abs(edges[:, 1] - edges[:, 0]).sum()
    return res * spans + 2 * len(edges) * res**2


def _cell_centres(grid: SceneGrid) -> tuple[np.ndarray, np.ndarray]:
    x = grid.column_centres()[None, :].repeat(grid.rows, 0)
    y = grid.row_centres()[:, None].repeat(grid.cols, 1)
    return x, y


def _winding_numbers(ring: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Brute-force winding number of a ring around every point: the sum of the signed
    angles its edges subtend, over 2 pi (an independent method from ray crossing)."""
    total = np.zeros(x.shape)
    for (x0, y0), (x1, y1) in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        a0 = np.arctan2(y0 - y, x0 - x)
        a1 = np.arctan2(y1 - y, x1 - x)
        total += (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
    return np.rint(total / (2 * np.pi)).astype(int)


def _square(x0, y0, side, ccw=True) -> np.ndarray:
    ring = np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])
    return ring if ccw else ring[::-1]


def test_unit_square_area_and_frame():
    grid = _grid()
    ring = _square(0.1234, 0.3456, 1.0)
    mask = fill_polygons([ring], grid)
    assert abs(mask.sum() * RES**2 - 1.0) <= _area_tolerance([ring], RES)
    # Row 0 is the top: the square's cells sit at rows whose centres lie in [0.3456, 1.3456].
    rows = np.flatnonzero(mask.any(axis=1))
    y_of_rows = grid.row_centres()[rows]
    assert y_of_rows.min() >= 0.3456 and y_of_rows.max() <= 1.3456
    assert np.all(np.diff(y_of_rows) < 0)  # y decreases with the row index


def test_single_cell_lands_in_the_documented_cell():
    grid = SceneGrid(rows=10, cols=10, origin_m=(0.0, 0.0), resolution_m=1.0)
    mask = fill_polygons([_square(2.2, 8.3, 0.5)], grid)  # around the centre (2.5, 8.5)
    expected = np.zeros((10, 10), dtype=bool)
    expected[1, 2] = True  # row = rows - 1 - floor(8.5), col = floor(2.5)
    assert np.array_equal(mask, expected)


def test_triangle_area():
    grid = _grid()
    ring = np.array([[0.05, 0.07], [2.31, 0.19], [0.77, 1.93]])
    mask = fill_polygons([ring], grid)
    area = abs(polygon_signed_area(ring))
    assert area == pytest.approx(0.5 * abs((2.31 - 0.05) * (1.93 - 0.07)
                                           - (0.77 - 0.05) * (0.19 - 0.07)))
    assert abs(mask.sum() * RES**2 - area) <= _area_tolerance([ring], RES)


def test_concave_l_shape_area():
    grid = _grid()
    # 2 x 2 square minus its 1.2 x 1.1 upper-right corner: 4 - 1.32 = 2.68.
    ring = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.9], [0.8, 0.9], [0.8, 2.0], [0.0, 2.0]])
    ring = ring + 0.0037
    mask = fill_polygons([ring], grid)
    assert abs(mask.sum() * RES**2 - 2.68) <= _area_tolerance([ring], RES)
    # The notch is empty: the cell at (1.5, 1.5) is outside.
    col = int((1.5 - grid.origin_m[0]) / RES)
    row = grid.rows - 1 - int((1.5 - grid.origin_m[1]) / RES)
    assert not mask[row, col]


def test_hole_evenodd_and_nonzero():
    grid = _grid()
    outer = _square(0.0123, 0.0456, 2.0)
    inner_same = _square(0.5, 0.5, 1.0, ccw=True)
    inner_opposite = inner_same[::-1]
    tol = _area_tolerance([outer, inner_same], RES)
    evenodd = fill_polygons([outer, inner_same], grid, rule="evenodd")
    assert abs(evenodd.sum() * RES**2 - 3.0) <= tol
    # Nonzero: a same-orientation inner ring is a union (no hole), the opposite one a hole.
    union = fill_polygons([outer, inner_same], grid, rule="nonzero")
    assert abs(union.sum() * RES**2 - 4.0) <= tol
    hole = fill_polygons([outer, inner_opposite], grid, rule="nonzero")
    assert np.array_equal(hole, evenodd)


@pytest.mark.parametrize("rule", ["evenodd", "nonzero"])
def test_fill_matches_brute_force_winding(rule):
    rng = np.random.default_rng(7)
    grid = SceneGrid(rows=60, cols=70, origin_m=(-1.03, -0.97), resolution_m=0.031)
    # A random star-shaped (concave) polygon, a hole inside it, and an overlapping ring.
    angles = np.sort(rng.uniform(0, 2 * np.pi, 14))
    radius = rng.uniform(0.35, 0.9, 14)
    star = np.stack([0.05 + radius * np.cos(angles), 0.02 + radius * np.sin(angles)], 1)
    hole = _square(-0.1, -0.1, 0.2)[::-1]
    other = np.array([[0.4, 0.4], [1.0, 0.5], [0.7, 0.85]])
    rings = [star, hole, other]
    x, y = _cell_centres(grid)
    windings = [_winding_numbers(r, x, y) for r in rings]
    if rule == "evenodd":
        expected = sum(np.abs(w) for w in windings) % 2 == 1
    else:
        expected = sum(windings) != 0
    assert np.array_equal(fill_polygons(rings, grid, rule=rule), expected)


def _distance_to_segment(x, y, a, b):
    d = b - a
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / (d @ d), 0.0, 1.0)
    return np.hypot(x - (a[0] + t * d[0]), y - (a[1] + t * d[1]))


def test_thick_segments_match_brute_force_distance():
    rng = np.random.default_rng(3)
    grid = SceneGrid(rows=80, cols=90, origin_m=(-0.2, -0.3), resolution_m=0.025)
    segments = rng.uniform(-0.1, 2.0, size=(12, 2, 2))
    segments[0] = [[0.2, 0.5], [1.6, 0.5]]  # horizontal
    segments[1] = [[1.0, 0.1], [1.0, 1.7]]  # vertical
    x, y = _cell_centres(grid)
    for w in (0.0173, 0.0917):
        expected = np.zeros(grid.shape, dtype=bool)
        for a, b in segments:
            expected |= _distance_to_segment(x, y, a, b) <= w
        assert np.array_equal(thick_segments(segments, w, grid, caps="round"), expected)


def test_flat_caps_match_brute_force_rectangle():
    rng = np.random.default_rng(11)
    grid = SceneGrid(rows=70, cols=70, origin_m=(0.0, 0.0), resolution_m=0.03)
    segments = rng.uniform(0.2, 1.9, size=(8, 2, 2))
    widths = rng.uniform(0.02, 0.15, size=8)
    x, y = _cell_centres(grid)
    expected = np.zeros(grid.shape, dtype=bool)
    for (a, b), w in zip(segments, widths, strict=True):
        d = b - a
        length = np.linalg.norm(d)
        t = ((x - a[0]) * d[0] + (y - a[1]) * d[1]) / length**2
        perpendicular = np.abs((x - a[0]) * d[1] - (y - a[1]) * d[0]) / length
        expected |= (t >= 0) & (t <= 1) & (perpendicular <= w)
    assert np.array_equal(thick_segments(segments, widths, grid, caps="flat"), expected)


def test_zero_length_segment_is_a_disc_with_round_caps_only():
    grid = SceneGrid(rows=50, cols=50, origin_m=(0.0, 0.0), resolution_m=0.02)
    point = np.array([[[0.503, 0.497], [0.503, 0.497]]])
    x, y = _cell_centres(grid)
    disc = np.hypot(x - 0.503, y - 0.497) <= 0.1
    assert np.array_equal(thick_segments(point, 0.1, grid, caps="round"), disc)
    assert not thick_segments(point, 0.1, grid, caps="flat").any()


def test_covering_grid_contains_the_box():
    grid = SceneGrid.covering((-1.234, 2.5), (3.21, 4.0), 0.05, pad_m=0.1)
    assert grid.origin_m[0] <= -1.334 and grid.origin_m[1] <= 2.4
    assert grid.origin_m[0] + grid.cols * 0.05 >= 3.31
    assert grid.origin_m[1] + grid.rows * 0.05 >= 4.1
    # Origins are snapped to whole cells.
    assert grid.origin_m[0] / 0.05 == pytest.approx(round(grid.origin_m[0] / 0.05))


def test_bad_rule_and_caps_are_rejected():
    grid = _grid()
    with pytest.raises(ValueError, match="fill rule"):
        fill_polygons([_square(0, 0, 1)], grid, rule="winding")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="cap style"):
        thick_segments(np.zeros((1, 2, 2)), 0.1, grid, caps="square")  # type: ignore[arg-type]
