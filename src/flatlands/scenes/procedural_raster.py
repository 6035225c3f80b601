"""Rasterising a plan: wall bands, validity, doorways and openings, cut building corners
and notched room corners.

Rasters here count rows from the *bottom* (row ``j`` covers world ``y`` in
``[origin_y + j res, origin_y + (j + 1) res)``, like the plan's y axis); the generator
flips them to the :class:`BEVScene` layout at the end. A cell belongs to a box when its
centre lies in the box (half-open).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flatlands.scenes.procedural_params import ShapeParams
from flatlands.scenes.procedural_plan import (
    EPS_M,
    ROUNDING_EPS,
    CornerCut,
    Notch,
    Plan,
    Rect,
    WallGap,
    coin,
    snap,
    uniform,
)

CellBox = tuple[int, int, int, int]
"""Cell box ``(j0, i0, j1, i1)``: rows ``j0:j1`` (from the bottom), columns ``i0:i1``."""

CellSlices = tuple[slice, slice]
"""``(rows, columns)`` slices of a raster."""


class Grid:
    """Bottom-up raster geometry: cell ``(j, i)`` has its centre at
    ``(origin_x + (i + 0.5) resolution_m, origin_y + (j + 0.5) resolution_m)``."""

    def __init__(self, origin_m: tuple[float, float], shape: tuple[int, int],
                 resolution_m: float) -> None:
        self.origin_x, self.origin_y = origin_m
        self.rows, self.cols = shape
        self.resolution_m = resolution_m

    def span(self, lo: float, hi: float, axis: str) -> tuple[int, int]:
        """Cells whose centres lie in ``[lo, hi)`` along ``x`` (columns) or ``y`` (rows)."""
        origin, n = (self.origin_x, self.cols) if axis == "x" else (self.origin_y, self.rows)
        k0 = int(np.ceil((lo - origin) / self.resolution_m - 0.5 - ROUNDING_EPS))
        k1 = int(np.ceil((hi - origin) / self.resolution_m - 0.5 - ROUNDING_EPS))
        return max(0, min(n, k0)), max(0, min(n, k1))

    def box(self, x0: float, y0: float, x1: float, y1: float) -> CellSlices:
        """Slices of the cells whose centres lie in ``[x0, x1) x [y0, y1)`` (metres)."""
        j0, j1 = self.span(y0, y1, "y")
        i0, i1 = self.span(x0, x1, "x")
        return slice(j0, j1), slice(i0, i1)

    def cell_box(self, x0: float, y0: float, x1: float, y1: float) -> CellBox:
        """The same cells as :meth:`box`, as a :data:`CellBox`."""
        j0, j1 = self.span(y0, y1, "y")
        i0, i1 = self.span(x0, x1, "x")
        return (j0, i0, j1, i1)

    def centres(self, cells: CellSlices) -> tuple[np.ndarray, np.ndarray]:
        """World x ``(1, w)`` and y ``(h, 1)`` of the cell centres of a box, metres."""
        rows = np.arange(cells[0].start, cells[0].stop)
        cols = np.arange(cells[1].start, cells[1].stop)
        return (self.origin_x + (cols + 0.5) * self.resolution_m)[None, :], \
            (self.origin_y + (rows + 0.5) * self.resolution_m)[:, None]


@dataclass
class PlanLayers:
    """Raster layers of a plan before furniture, each ``(rows, cols)``, bottom-up rows.

    Attributes:
        inside: bool, cells inside the plan rectangles (wall centre lines).
        valid: bool, cells inside the exterior wall's outer face.
        wall: bool, wall cells (interior bands, exterior wall, notches).
        room: int16, ``1 + group`` on each merged room's cells, 0 elsewhere.
        keepout: bool, furniture-free clearance zones of doors and openings.
    """

    inside: np.ndarray
    valid: np.ndarray
    wall: np.ndarray
    room: np.ndarray
    keepout: np.ndarray


class _Corner(NamedTuple):
    """A corner of the bounding box and the signs pointing into the building."""

    name: str
    x: float
    y: float
    inward_x: int
    inward_y: int


def rasterise_plan(plan: Plan, resolution_m: float, margin_m: float
                   ) -> tuple[Grid, PlanLayers]:
    """Grid and layers of a plan: each rectangle's boundary is a wall band of the interior
    thickness; the exterior wall reaches ``exterior_wall_m`` in total (half an interior
    band inside, the rest outside); ``margin_m`` of invalid cells (rounded up to whole
    cells) lie beyond it."""
    half = plan.interior_wall_m / 2
    pad = np.ceil((plan.exterior_wall_m + margin_m) / resolution_m) * resolution_m
    shape = (int(np.ceil((plan.height_m + 2 * pad) / resolution_m - ROUNDING_EPS)),
             int(np.ceil((plan.width_m + 2 * pad) / resolution_m - ROUNDING_EPS)))
    grid = Grid((-pad, -pad), shape, resolution_m)
    layers = PlanLayers(inside=np.zeros(shape, dtype=bool), valid=np.zeros(shape, dtype=bool),
                        wall=np.zeros(shape, dtype=bool), room=np.zeros(shape, dtype=np.int16),
                        keepout=np.zeros(shape, dtype=bool))
    outer = plan.exterior_wall_m - half
    for room in plan.rooms:
        r = room.rect
        cells = grid.box(r.x0, r.y0, r.x1, r.y1)
        layers.inside[cells] = True
        layers.room[cells] = room.group + 1
        layers.valid[grid.box(r.x0 - outer, r.y0 - outer, r.x1 + outer, r.y1 + outer)] = True
        for band in ((r.x0 - half, r.y0 - half, r.x1 + half, r.y0 + half),
                     (r.x0 - half, r.y1 - half, r.x1 + half, r.y1 + half),
                     (r.x0 - half, r.y0 - half, r.x0 + half, r.y1 + half),
                     (r.x1 - half, r.y0 - half, r.x1 + half, r.y1 + half)):
            layers.wall[grid.box(*band)] = True
    layers.wall |= layers.valid & ~layers.inside
    return grid, layers


def cut_gap(layers: PlanLayers, grid: Grid, gap: WallGap, label: int,
            interior_wall_m: float) -> None:
    """Clear the wall band across a doorway (``label`` 0) or an opening (``label`` =
    ``1 +`` its merged room)."""
    reach = interior_wall_m / 2 + grid.resolution_m
    if gap.axis == "x":
        cells = grid.box(gap.lo, gap.line - reach, gap.hi, gap.line + reach)
    else:
        cells = grid.box(gap.line - reach, gap.lo, gap.line + reach, gap.hi)
    was_wall = layers.wall[cells] & layers.inside[cells]
    layers.wall[cells] &= ~was_wall
    layers.room[cells] = np.where(was_wall, label, layers.room[cells])


def mark_clearance(layers: PlanLayers, grid: Grid, gap: WallGap, depth_m: float,
                   along_m: float, interior_wall_m: float) -> None:
    """Keep furniture ``depth_m`` away from both wall faces of a gap, along the gap and
    ``along_m`` beyond each of its ends."""
    across = interior_wall_m / 2 + depth_m
    if gap.axis == "x":
        layers.keepout[grid.box(gap.lo - along_m, gap.line - across, gap.hi + along_m,
                                gap.line + across)] = True
    else:
        layers.keepout[grid.box(gap.line - across, gap.lo - along_m, gap.line + across,
                                gap.hi + along_m)] = True


def interior_cell_box(grid: Grid, rect: Rect, interior_wall_m: float) -> CellBox:
    """Cells of a rectangle inside its wall faces."""
    half = interior_wall_m / 2
    return grid.cell_box(rect.x0 + half, rect.y0 + half, rect.x1 - half, rect.y1 - half)


def cut_building_corners(plan: Plan, grid: Grid, layers: PlanLayers, rng: np.random.Generator,
                         corner_cut_prob: float, params: ShapeParams) -> list[CornerCut]:
    """Cut convex building corners with a diagonal or a rounded exterior wall (the cells
    beyond it become invalid)."""
    cuts = []
    corners = (_Corner("SW", 0.0, 0.0, 1, 1), _Corner("SE", plan.width_m, 0.0, -1, 1),
               _Corner("NW", 0.0, plan.height_m, 1, -1),
               _Corner("NE", plan.width_m, plan.height_m, -1, -1))
    thickness = plan.interior_wall_m
    outer = plan.exterior_wall_m - thickness / 2
    for corner in corners:
        if rng.random() >= corner_cut_prob:
            continue
        owner = [room for room in plan.rooms
                 if abs((room.rect.x0 if corner.inward_x > 0 else room.rect.x1) - corner.x)
                 < EPS_M
                 and abs((room.rect.y0 if corner.inward_y > 0 else room.rect.y1) - corner.y)
                 < EPS_M]
        if not owner:
            continue
        rect = owner[0].rect
        largest = min(params.corner_cut_max_m,
                      params.corner_cut_max_fraction * min(rect.width, rect.height))
        size = snap(uniform(rng, (params.corner_cut_min_m, largest)))
        if size < params.corner_cut_min_m or size > largest + ROUNDING_EPS:
            continue
        style = "diagonal" if rng.random() < params.corner_diagonal_prob else "round"
        reach = size + thickness + params.corner_window_pad_m
        x_lo, x_hi = sorted((corner.x - corner.inward_x * (outer + grid.resolution_m),
                             corner.x + corner.inward_x * reach))
        y_lo, y_hi = sorted((corner.y - corner.inward_y * (outer + grid.resolution_m),
                             corner.y + corner.inward_y * reach))
        cells = grid.box(x_lo, y_lo, x_hi, y_hi)
        xs, ys = grid.centres(cells)
        # Inward distances from the corner, metres.
        in_x, in_y = corner.inward_x * (xs - corner.x), corner.inward_y * (ys - corner.y)
        if style == "diagonal":
            outward = (size - (in_x + in_y)) / np.sqrt(2.0)
        else:
            dx, dy = np.minimum(in_x - size, 0.0), np.minimum(in_y - size, 0.0)
            outward = np.where((in_x < size) & (in_y < size), np.hypot(dx, dy) - size,
                               -np.inf)
        beyond = outward > outer
        band = (outward >= -thickness / 2) & ~beyond
        layers.inside[cells] &= ~(beyond | band)
        layers.valid[cells] &= ~beyond
        layers.wall[cells] = (layers.wall[cells] | band) & ~beyond
        layers.room[cells] = np.where(beyond | band, 0, layers.room[cells])
        cuts.append(CornerCut(corner.name, style, round(size, 3)))
    return cuts


def notch_room_corners(plan: Plan, grid: Grid, layers: PlanLayers, rng: np.random.Generator,
                       notch_prob: float, params: ShapeParams) -> list[Notch]:
    """Wall blocks (shafts) and diagonal walls in room corners, clear of door zones and
    backed by wall on both sides."""
    notches = []
    half = plan.interior_wall_m / 2
    low, high = params.notch_size_m
    backing = params.notch_backing_cells
    for room in plan.rooms:
        rect = room.rect
        if room.room_type not in params.notch_types or rng.random() >= notch_prob:
            continue
        if min(rect.width, rect.height) < params.notch_min_room_m:
            continue
        notch_w = snap(uniform(rng, (low, min(high, params.notch_max_fraction * rect.width))))
        notch_h = snap(uniform(rng, (low, min(high, params.notch_max_fraction * rect.height))))
        if min(notch_w, notch_h) < low:
            continue
        east, north = coin(rng), coin(rng)
        # Inner corner of the room (wall faces) and the notch box.
        corner_x = rect.x1 - half if east else rect.x0 + half
        corner_y = rect.y1 - half if north else rect.y0 + half
        x0, x1 = (corner_x - notch_w, corner_x) if east else (corner_x, corner_x + notch_w)
        y0, y1 = (corner_y - notch_h, corner_y) if north else (corner_y, corner_y + notch_h)
        cells = grid.box(x0, y0, x1, y1)
        if cells[0].stop <= cells[0].start or cells[1].stop <= cells[1].start:
            continue
        if layers.keepout[cells].any() or not (layers.room[cells] == room.group + 1).all():
            continue
        # The corner must be a real one: wall right behind both sides of the notch.
        j0, j1, i0, i1 = cells[0].start, cells[0].stop, cells[1].start, cells[1].stop
        wall = layers.wall
        behind_x = wall[j0:j1, i1:i1 + backing] if east else \
            wall[j0:j1, max(0, i0 - backing):i0]
        behind_y = wall[j1:j1 + backing, i0:i1] if north else \
            wall[max(0, j0 - backing):j0, i0:i1]
        if not (behind_x.all() and behind_y.all()):
            continue
        if rng.random() < params.notch_diagonal_prob:
            xs, ys = grid.centres(cells)
            solid = np.abs(xs - corner_x) / notch_w + np.abs(ys - corner_y) / notch_h <= 1.0
            style = "diagonal"
        else:
            solid = np.ones((j1 - j0, i1 - i0), dtype=bool)
            style = "block"
        wall[cells] |= solid
        layers.room[cells] = np.where(solid, 0, layers.room[cells])
        notches.append(Notch(style, round(x0, 3), round(y0, 3), round(x1, 3), round(y1, 3)))
    return notches
