"""Vectorised rasterisation of polygons and thick segments onto a scene raster.

Every function samples the *centre* of each cell of a :class:`SceneGrid` (the frame of
:class:`~flatlands.scenes.scene.BEVScene`: metres, x right, y up, row 0 at the top,
``origin_m`` the world ``(x, y)`` of the raster's bottom-left corner), so a cell is
covered exactly when its centre is. Both rasterisers are scanline algorithms: for every
(primitive, raster row) pair they work out where the row's line of cell centres enters
and leaves the shape, and a running sum along the row turns those events into cells.
The work is O(primitives x rows spanned + cells), with no Python loop over primitives.

- :func:`fill_polygons`: interiors of polygons (rings of vertices), even-odd or nonzero
  winding rule, so holes (even-odd) and unions of rings (nonzero, same orientation) are
  one call.
- :func:`thick_segments`: cells within a distance of line segments, with round caps (a
  capsule, for walls that must close at corners) or flat caps (a rectangle, for cutting
  door gaps of an exact width).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

FillRule = Literal["evenodd", "nonzero"]
CapStyle = Literal["round", "flat"]


@dataclass(frozen=True)
class SceneGrid:
    """The raster frame of a scene: ``rows x cols`` square cells of ``resolution_m``.

    Attributes:
        rows, cols: raster shape.
        origin_m: world ``(x, y)`` of the raster's bottom-left corner, metres.
        resolution_m: side of one cell, metres.
    """

    rows: int
    cols: int
    origin_m: tuple[float, float]
    resolution_m: float

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.rows, self.cols

    @classmethod
    def covering(cls, lower_m: Sequence[float], upper_m: Sequence[float],
                 resolution_m: float, pad_m: float = 0.0) -> SceneGrid:
        """The smallest grid whose cells cover the box ``[lower, upper]`` grown by ``pad_m``.

        The origin is snapped to a multiple of ``resolution_m`` so that grids of one
        resolution share cell boundaries.
        """
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"resolution {resolution_m} m is not positive")
        x0 = math.floor((lower_m[0] - pad_m) / resolution_m) * resolution_m
        y0 = math.floor((lower_m[1] - pad_m) / resolution_m) * resolution_m
        cols = max(1, math.ceil((upper_m[0] + pad_m - x0) / resolution_m))
        rows = max(1, math.ceil((upper_m[1] + pad_m - y0) / resolution_m))
        return cls(rows=rows, cols=cols, origin_m=(x0, y0), resolution_m=resolution_m)

    def column_centres(self) -> np.ndarray:
        """World x of the cell centres of each column, float64 ``(cols,)``."""
        return self.origin_m[0] + (np.arange(self.cols) + 0.5) * self.resolution_m

    def row_centres(self) -> np.ndarray:
        """World y of the cell centres of each row (row 0 = top), float64 ``(rows,)``."""
        return self.origin_m[1] + (self.rows - np.arange(self.rows) - 0.5) * self.resolution_m


def polygon_signed_area(vertices: np.ndarray) -> float:
    """Shoelace area of one ring ``(N, 2)``: positive when counter-clockwise (y up)."""
    v = np.asarray(vertices, dtype=np.float64)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ring_edges(rings: Sequence[np.ndarray]) -> np.ndarray:
    """Closed edges of every ring (last vertex joined to the first), float64 ``(E, 2, 2)``.

    A repeated closing vertex is harmless (it adds one zero-length edge).
    """
    edges = []
    for ring in rings:
        v = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
        if len(v) < 2:
            continue
        edges.append(np.stack([v, np.roll(v, -1, axis=0)], axis=1))
    if not edges:
        return np.zeros((0, 2, 2), dtype=np.float64)
    return np.concatenate(edges, axis=0)


def _row_spans(ylo: np.ndarray, yhi: np.ndarray, grid: SceneGrid
               ) -> tuple[np.ndarray, np.ndarray]:
    """For primitives covering ``[ylo, yhi]`` in y, every (primitive, bottom-up row index)
    pair whose row centre may lie in that range (one row of slack each side).

    Returns:
        ``(primitive, j)`` int64 arrays of equal length; ``j`` counts rows from the
        bottom (``j = rows - 1 - row``).
    """
    oy, r = grid.origin_m[1], grid.resolution_m
    j0 = np.clip(np.floor((ylo - oy) / r - 0.5).astype(np.int64), 0, grid.rows)
    j1 = np.clip(np.ceil((yhi - oy) / r - 0.5).astype(np.int64) + 1, 0, grid.rows)
    counts = np.maximum(j1 - j0, 0)
    primitive = np.repeat(np.arange(len(ylo)), counts)
    starts = np.repeat(j0 - np.cumsum(counts) + counts, counts)
    j = starts + np.arange(counts.sum())
    return primitive, j


def _first_column_at_or_after(x: np.ndarray, grid: SceneGrid) -> np.ndarray:
    """Index of the first column whose centre is ``>= x``, clipped to ``[0, cols]``."""
    k = np.ceil((x - grid.origin_m[0]) / grid.resolution_m - 0.5)
    return np.clip(np.nan_to_num(k, nan=0.0, posinf=grid.cols, neginf=0.0),
                   0, grid.cols).astype(np.int64)


def fill_polygons(rings: Sequence[np.ndarray], grid: SceneGrid,
                  rule: FillRule = "evenodd") -> np.ndarray:
    """Cells whose centre lies inside the polygon made of ``rings``.

    A cell centre ``(x, y)`` is inside when a ray from it towards +x crosses the rings'
    edges an odd number of times (``evenodd``: a ring inside another is a hole), or when
    the signed number of crossings, upward edges +1 and downward -1, is not zero
    (``nonzero``: rings of one orientation make a union). An edge crosses the row
    ``y`` when exactly one of its ends has ``y_end <= y`` (the half-open rule, so a
    vertex on the row is counted once).

    Args:
        rings: sequence of ``(N_i, 2)`` world ``(x, y)`` vertex arrays in metres, each
            implicitly closed.
        grid: the raster frame.
        rule: ``"evenodd"`` or ``"nonzero"``.

    Returns:
        bool ``(rows, cols)``.
    """
    if rule not in ("evenodd", "nonzero"):
        raise ValueError(f"unknown fill rule {rule!r}")
    edges = ring_edges(rings)
    rows, cols = grid.shape
    if len(edges) == 0:
        return np.zeros((rows, cols), dtype=bool)
    x0, y0 = edges[:, 0, 0], edges[:, 0, 1]
    x1, y1 = edges[:, 1, 0], edges[:, 1, 1]
    edge, j = _row_spans(np.minimum(y0, y1), np.maximum(y0, y1), grid)
    yc = grid.origin_m[1] + (j + 0.5) * grid.resolution_m
    ex0, ey0, ex1, ey1 = x0[edge], y0[edge], x1[edge], y1[edge]
    crosses = (ey0 <= yc) != (ey1 <= yc)
    edge_j, yc = j[crosses], yc[crosses]
    ex0, ey0, ex1, ey1 = ex0[crosses], ey0[crosses], ex1[crosses], ey1[crosses]
    x_cross = ex0 + (yc - ey0) * (ex1 - ex0) / (ey1 - ey0)
    # Cells with centre x < x_cross see this crossing on their +x ray.
    k = _first_column_at_or_after(x_cross, grid)
    weight = np.where(ey1 > ey0, 1, -1) if rule == "nonzero" else np.ones_like(k)
    row = rows - 1 - edge_j
    events = np.zeros((rows, cols + 1), dtype=np.int64)
    np.add.at(events, (row, np.zeros_like(k)), weight)
    np.add.at(events, (row, k), -weight)
    count = np.cumsum(events[:, :cols], axis=1)
    return (count % 2 == 1) if rule == "evenodd" else (count != 0)


def _interval_intersect(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    return np.maximum(lo, a), np.minimum(hi, b)


def _slab_on_row(coef_x: np.ndarray, offset: np.ndarray, low: np.ndarray, high: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The x interval where ``low <= coef_x * x + offset <= high`` (whole line or empty
    when ``coef_x == 0``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (low - offset) / coef_x
        b = (high - offset) / coef_x
    flat = coef_x == 0
    inside_flat = (offset >= low) & (offset <= high)
    lo = np.where(flat, np.where(inside_flat, -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(flat, np.where(inside_flat, np.inf, -np.inf), np.maximum(a, b))
    return lo, hi


def thick_segments(segments: np.ndarray, half_width_m: float | np.ndarray, grid: SceneGrid,
                   caps: CapStyle = "round") -> np.ndarray:
    """Cells whose centre is within ``half_width_m`` of any of the segments.

    With ``caps="round"`` the covered set of a segment AB is the capsule
    ``{p : dist(p, AB) <= w}``; with ``caps="flat"`` it is the rectangle of points whose
    projection falls on AB (``0 <= t <= 1``) at perpendicular distance ``<= w``. Both are
    convex, so each row of cell centres meets them in one x interval, computed in closed
    form per (segment, row).

    Args:
        segments: float ``(N, 2, 2)`` world endpoints ``[[ax, ay], [bx, by]]`` in metres.
        half_width_m: distance ``w`` (metres), a scalar or one per segment ``(N,)``.
        grid: the raster frame.
        caps: ``"round"`` or ``"flat"``; a zero-length segment is a disc with round caps
            and covers nothing with flat caps.

    Returns:
        bool ``(rows, cols)``.
    """
    if caps not in ("round", "flat"):
        raise ValueError(f"unknown cap style {caps!r}")
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    rows, cols = grid.shape
    width = np.broadcast_to(np.asarray(half_width_m, dtype=np.float64), (len(seg),))
    keep = width >= 0
    seg, width = seg[keep], width[keep]
    if len(seg) == 0:
        return np.zeros((rows, cols), dtype=bool)
    ax, ay, bx, by = seg[:, 0, 0], seg[:, 0, 1], seg[:, 1, 0], seg[:, 1, 1]
    index, j = _row_spans(np.minimum(ay, by) - width, np.maximum(ay, by) + width, grid)
    yc = grid.origin_m[1] + (j + 0.5) * grid.resolution_m
    ax, ay, bx, by, w = ax[index], ay[index], bx[index], by[index], width[index]
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    length = np.sqrt(length2)
    lo = np.full(len(j), np.inf)
    hi = np.full(len(j), -np.inf)
    body = length2 > 0
    if body.any():
        # Projection t = ((x - ax) dx + (y - ay) dy) / L^2 in [0, 1], written as x * dx + c.
        t_lo, t_hi = _slab_on_row(dx, (yc - ay) * dy - ax * dx, np.zeros_like(dx), length2)
        # Signed perpendicular distance ((x - ax)(-dy) + (y - ay) dx) / L in [-w, w].
        n_lo, n_hi = _slab_on_row(-dy, (yc - ay) * dx + ax * dy, -w * length, w * length)
        b_lo, b_hi = _interval_intersect(t_lo, t_hi, n_lo, n_hi)
        body &= b_lo <= b_hi  # an empty piece must not widen the caps' interval below
        lo = np.where(body, b_lo, lo)
        hi = np.where(body, b_hi, hi)
    if caps == "round":
        for px, py in ((ax, ay), (bx, by)):
            h2 = w * w - (yc - py) ** 2
            reach = np.sqrt(np.maximum(h2, 0.0))
            disc = h2 >= 0
            # The capsule is convex: the union of its pieces on one row is one interval.
            lo = np.where(disc, np.minimum(lo, px - reach), lo)
            hi = np.where(disc, np.maximum(hi, px + reach), hi)
    c0 = _first_column_at_or_after(lo, grid)
    c1 = _first_column_at_or_after(hi, grid)  # first column past the interval, maybe one over
    x_c1 = grid.origin_m[0] + (c1 + 0.5) * grid.resolution_m
    c1 = np.where((c1 < cols) & (x_c1 <= hi), c1 + 1, c1)  # a centre exactly at hi is in
    valid = c1 > c0
    row = rows - 1 - j[valid]
    events = np.zeros((rows, cols + 1), dtype=np.int32)
    np.add.at(events, (row, c0[valid]), 1)
    np.add.at(events, (row, c1[valid]), -1)
    return np.cumsum(events[:, :cols], axis=1) > 0
