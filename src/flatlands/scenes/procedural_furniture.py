"""Furniture for the procedural scenes: catalogue of footprints and heights, placement.

Items are axis-aligned boxes (round tables, plants and pillars are discs) rasterised into
the obstacle height map with one height per cell, except sofas and armchairs, which
have a back strip (0.8-0.9 m) along the wall and a seat (0.42-0.48 m) in front, and
chairs, which are either a solid seat (0.43-0.48 m) or four 0.04 m legs (the way a laser
scan at knee height sees them; chosen once per scene). A table hides the floor under it:
in a plan view its top covers its whole footprint.

Placement works room by room on the scene raster (rows from the *bottom*, as the plan's
y axis; the generator flips to the BEVScene layout at the end) by rejection sampling:
an item is accepted only when its footprint lies on this room's free floor, outside the
door clearance zones and outside the footprints of earlier items; items other than
chairs also keep out of the clearance left in front of earlier items (so that beds,
tables and counters can be walked to). Wall items must have non-floor cells right
behind their back. After a room is furnished its free floor must still be one
4-connected piece (so every door stays reachable); otherwise items are taken back, last
first. Pockets of at most :data:`MAX_POCKET_M2` enclosed by furniture are filled with
the height of the furniture around them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from flatlands.scenes.procedural_params import FurnishingParams
from flatlands.scenes.procedural_plan import Plan, uniform
from flatlands.scenes.procedural_raster import CellBox, Grid, interior_cell_box

FULL_HEIGHT_M: float = 1.25
"""Walls, wardrobes, shelves, fridges and pillars reach the 1.25 m robot ceiling."""

FURNITURE_HEIGHTS_M: dict[str, tuple[float, float]] = {
    "bed": (0.45, 0.55),
    "nightstand": (0.50, 0.60),
    "wardrobe": (FULL_HEIGHT_M, FULL_HEIGHT_M),
    "shelf": (FULL_HEIGHT_M, FULL_HEIGHT_M),
    "fridge": (FULL_HEIGHT_M, FULL_HEIGHT_M),
    "pillar": (FULL_HEIGHT_M, FULL_HEIGHT_M),
    "table": (0.72, 0.78),
    "desk": (0.72, 0.76),
    "meeting_table": (0.72, 0.76),
    "coffee_table": (0.40, 0.45),
    "chair": (0.43, 0.48),
    "sofa": (0.80, 0.90),
    "armchair": (0.80, 0.90),
    "tv_stand": (0.50, 0.60),
    "sideboard": (0.80, 0.90),
    "cabinet": (0.70, 1.10),
    "counter": (0.88, 0.92),
    "island": (0.88, 0.92),
    "bathtub": (0.55, 0.60),
    "toilet": (0.38, 0.42),
    "vanity": (0.82, 0.88),
    "washer": (0.84, 0.86),
    "plant": (0.60, 1.00),
    "partition": (1.05, FULL_HEIGHT_M),
}
"""Height range per furniture kind (metres above the floor; sofas: the back)."""

SEAT_HEIGHT_M: tuple[float, float] = (0.42, 0.48)
"""Seat height of sofas and armchairs (their cells in front of the back strip)."""

MAX_POCKET_M2: float = 0.10
"""Floor enclosed by furniture up to this area is filled; larger cut-offs undo items."""

CHAIR_LEG_M: float = 0.04
"""Side of a chair leg in the ``legs`` chair style."""


@dataclass(frozen=True)
class FurnitureItem:
    """One placed item.

    Attributes:
        kind: a key of :data:`FURNITURE_HEIGHTS_M`.
        x0, y0, x1, y1: footprint (bounding box), world metres.
        height_m: height of the item (sofas, armchairs: of the back), metres.
        seat_height_m: seat height of sofas and armchairs, 0 for other kinds.
        style: ``box``, ``disc``, ``legs`` (a chair drawn as four legs) or ``sofa``.
        back: side of the back strip of a sofa or armchair (``S``, ``N``, ``W``, ``E``
            in the plan, ``S`` = smaller y), empty for other kinds.
        room: index of the room (merged group) holding the item.
    """

    kind: str
    x0: float
    y0: float
    x1: float
    y1: float
    height_m: float
    seat_height_m: float
    style: str
    back: str
    room: int


@dataclass
class PlanRaster:
    """Mutable raster of a plan, rows counted from the bottom (row ``j`` covers world
    ``y`` in ``[origin_y + j res, origin_y + (j + 1) res)``).

    Attributes:
        floor: bool ``(rows, cols)``.
        height: float32 ``(rows, cols)`` metres.
        room: int16 ``(rows, cols)``: 1 + room index on the room's free floor, 0 on walls,
            doorways, furniture and outside.
        keepout: bool, door clearance zones (no furniture).
        reserved: bool, footprints of placed items.
        clearance: bool, clearance left in front of placed items.
        resolution_m: cell side.
        origin_m: world ``(x, y)`` of the bottom-left corner.
    """

    floor: np.ndarray
    height: np.ndarray
    room: np.ndarray
    keepout: np.ndarray
    reserved: np.ndarray
    clearance: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float]

    def cells(self, metres: float) -> int:
        """Number of cells (at least 1) closest to a length in metres."""
        return max(1, round(metres / self.resolution_m))

    def world_box(self, box: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
        """World ``(x0, y0, x1, y1)`` of a cell box ``(j0, i0, j1, i1)`` (half-open)."""
        j0, i0, j1, i1 = box
        res, (ox, oy) = self.resolution_m, self.origin_m
        return (ox + i0 * res, oy + j0 * res, ox + i1 * res, oy + j1 * res)


Box = CellBox
"""Cell box ``(j0, i0, j1, i1)``: rows ``j0:j1`` (from the bottom), columns ``i0:i1``."""

SIDES: tuple[str, ...] = ("S", "N", "W", "E")


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


class RoomFurnisher:
    """Places furniture in one room (a merged group of plan rectangles).

    Args:
        raster: the scene raster (modified in place).
        room: room index (its cells carry ``room + 1`` in ``raster.room``).
        boxes: the room's rectangles as cell boxes of their free interior (inside the
            walls), bottom-up rows.
        rng: generator for this room.
        chair_style: ``solid`` or ``legs``.
        room_boxes: all rectangles of the room when ``boxes`` is only the part to furnish
            (the connectivity check covers the whole room); default ``boxes``.
    """

    def __init__(self, raster: PlanRaster, room: int, boxes: Sequence[Box],
                 rng: np.random.Generator, chair_style: str,
                 room_boxes: Sequence[Box] | None = None) -> None:
        self.raster = raster
        self.room = room
        self.label = room + 1
        self.boxes = list(boxes)
        self.rng = rng
        self.chair_style = chair_style
        self.items: list[FurnitureItem] = []
        self._drawn: list[tuple[FurnitureItem, Box, Box | None]] = []
        rows, cols = raster.floor.shape
        whole = list(room_boxes) if room_boxes is not None else self.boxes
        j0 = max(0, min(b[0] for b in whole) - 2)
        i0 = max(0, min(b[1] for b in whole) - 2)
        j1 = min(rows, max(b[2] for b in whole) + 2)
        i1 = min(cols, max(b[3] for b in whole) + 2)
        self.bbox = (slice(j0, j1), slice(i0, i1))
        # The room's layers before its first item (taken then), to take items back.
        self._snapshot: dict[str, np.ndarray] = {}
        self._cumulative: dict[str, np.ndarray] = {}

    # ----------------------------------------------------------------- tests
    def _inside(self, box: Box) -> bool:
        rows, cols = self.raster.floor.shape
        j0, i0, j1, i1 = box
        return 0 <= j0 < j1 <= rows and 0 <= i0 < i1 <= cols

    def _free(self, box: Box, chair: bool = False) -> bool:
        if not self._inside(box):
            return False
        r = self.raster
        sl = (slice(box[0], box[2]), slice(box[1], box[3]))
        if not (r.room[sl] == self.label).all() or r.keepout[sl].any() or r.reserved[sl].any():
            return False
        return chair or not r.clearance[sl].any()

    def _backed(self, box: Box, side: str) -> bool:
        """Whether the two cells behind ``side`` of ``box`` are non-floor all along."""
        j0, i0, j1, i1 = box
        behind = {"S": (j0 - 2, i0, j0, i1), "N": (j1, i0, j1 + 2, i1),
                  "W": (j0, i0 - 2, j1, i0), "E": (j0, i1, j1, i1 + 2)}[side]
        if not self._inside(behind):
            return True
        sl = (slice(behind[0], behind[2]), slice(behind[1], behind[3]))
        return not self.raster.floor[sl].any()

    # --------------------------------------------------------------- drawing
    def _draw(self, item: FurnitureItem, box: Box, clearance: Box | None) -> None:
        r = self.raster
        j0, i0, j1, i1 = box
        sl = (slice(j0, j1), slice(i0, i1))
        solid = np.ones((j1 - j0, i1 - i0), dtype=bool)
        heights = np.full(solid.shape, item.height_m, dtype=np.float32)
        if item.style == "disc":
            jj, ii = np.mgrid[0:j1 - j0, 0:i1 - i0]
            cj, ci = (j1 - j0 - 1) / 2, (i1 - i0 - 1) / 2
            radius = min(j1 - j0, i1 - i0) / 2
            solid = (jj - cj) ** 2 + (ii - ci) ** 2 <= radius**2
        elif item.style == "legs":
            leg = min(r.cells(CHAIR_LEG_M), (j1 - j0) // 2, (i1 - i0) // 2)
            solid = np.zeros_like(solid)
            solid[:leg, :leg] = solid[:leg, -leg:] = solid[-leg:, :leg] = True
            solid[-leg:, -leg:] = True
        elif item.style == "sofa":
            heights[:] = item.seat_height_m
            back = min(r.cells(0.2), max(1, min(j1 - j0, i1 - i0) // 3))
            strip = {"S": (slice(0, back), slice(None)), "N": (slice(-back, None), slice(None)),
                     "W": (slice(None), slice(0, back)), "E": (slice(None), slice(-back, None))}
            heights[strip[item.back]] = item.height_m
        r.height[sl] = np.where(solid, np.maximum(r.height[sl], heights), r.height[sl])
        r.floor[sl] &= ~solid
        r.room[sl] = np.where(solid, 0, r.room[sl]).astype(r.room.dtype)
        r.reserved[sl] = True
        if clearance is not None and self._inside(clearance):
            r.clearance[clearance[0]:clearance[2], clearance[1]:clearance[3]] = True

    def _add(self, kind: str, box: Box, height_m: float, style: str = "box", back: str = "",
             seat_height_m: float = 0.0, clearance: Box | None = None) -> FurnitureItem:
        if not self._snapshot:
            self._snapshot = {name: getattr(self.raster, name)[self.bbox].copy()
                              for name in ("floor", "height", "room", "reserved", "clearance")}
        x0, y0, x1, y1 = self.raster.world_box(box)
        item = FurnitureItem(kind=kind, x0=x0, y0=y0, x1=x1, y1=y1, height_m=float(height_m),
                             seat_height_m=float(seat_height_m), style=style, back=back,
                             room=self.room)
        self._draw(item, box, clearance)
        self.items.append(item)
        self._drawn.append((item, box, clearance))
        return item

    def _height(self, kind: str) -> float:
        return round(_uniform(self.rng, FURNITURE_HEIGHTS_M[kind]), 3)

    # ------------------------------------------------------------- placement
    def _wall_box(self, room_box: Box, side: str, along: int, depth: int,
                  where: str = "any") -> Box | None:
        """Box of ``along x depth`` cells flush with ``side`` of ``room_box``."""
        j0, i0, j1, i1 = room_box
        span_lo, span_hi = (i0, i1) if side in "SN" else (j0, j1)
        if span_hi - span_lo < along or (j1 - j0 if side in "SN" else i1 - i0) < depth:
            return None
        if where == "start":
            u = span_lo
        elif where == "end":
            u = span_hi - along
        else:
            u = int(self.rng.integers(span_lo, span_hi - along + 1))
        if side == "S":
            return (j0, u, j0 + depth, u + along)
        if side == "N":
            return (j1 - depth, u, j1, u + along)
        if side == "W":
            return (u, i0, u + along, i0 + depth)
        return (u, i1 - depth, u + along, i1)

    @staticmethod
    def _front(box: Box, side: str, depth: int) -> Box:
        """The strip of ``depth`` cells in front of a wall item on ``side``."""
        j0, i0, j1, i1 = box
        return {"S": (j1, i0, j1 + depth, i1), "N": (j0 - depth, i0, j0, i1),
                "W": (j0, i1, j1, i1 + depth), "E": (j0, i0 - depth, j1, i0)}[side]

    def _pick_box(self, weights: str = "perimeter") -> Box:
        """One of the room's boxes, drawn in proportion to its perimeter or area."""
        if len(self.boxes) == 1:
            return self.boxes[0]
        cumulative = self._cumulative.get(weights)
        if cumulative is None:
            sizes = np.array([(b[2] - b[0]) + (b[3] - b[1]) if weights == "perimeter"
                              else (b[2] - b[0]) * (b[3] - b[1]) for b in self.boxes], float)
            cumulative = self._cumulative[weights] = np.cumsum(sizes) / sizes.sum()
        k = int(np.searchsorted(cumulative, self.rng.random(), side="right"))
        return self.boxes[min(k, len(self.boxes) - 1)]

    def against_wall(self, kind: str, along_m: float, depth_m: float, *,
                     front_m: float = 0.6, where: str = "any", side: str | None = None,
                     room_box: Box | None = None, style: str = "box",
                     tries: int = 24) -> tuple[FurnitureItem, Box, str] | None:
        """Place an item with its back flush against a wall; returns (item, box, side)."""
        r = self.raster
        along, depth = r.cells(along_m), r.cells(depth_m)
        for _ in range(tries):
            rb = room_box or self._pick_box()
            s = side or SIDES[int(self.rng.integers(4))]
            w = where if where != "corner" else ("start", "end")[int(self.rng.integers(2))]
            box = self._wall_box(rb, s, along, depth, w)
            if box is None or not self._free(box) or not self._backed(box, s):
                continue
            front = self._front(box, s, r.cells(front_m)) if front_m > 0 else None
            if style == "sofa":
                item = self._add(kind, box, self._height(kind), style="sofa", back=s,
                                 seat_height_m=round(_uniform(self.rng, SEAT_HEIGHT_M), 3),
                                 clearance=front)
            else:
                item = self._add(kind, box, self._height(kind), style=style, clearance=front)
            return item, box, s
        return None

    def free_standing(self, kind: str, size_m: tuple[float, float], *, margin_m: float = 0.6,
                      style: str = "box", tries: int = 24,
                      room_box: Box | None = None) -> tuple[FurnitureItem, Box] | None:
        """Place an item away from walls, with ``margin_m`` of free floor around it."""
        r = self.raster
        a, b = r.cells(size_m[0]), r.cells(size_m[1])
        m = r.cells(margin_m)
        for _ in range(tries):
            j0, i0, j1, i1 = room_box or self._pick_box("area")
            rows, cols = (a, b) if self.rng.random() < 0.5 else (b, a)
            if j1 - j0 < rows + 2 * m or i1 - i0 < cols + 2 * m:
                continue
            j = int(self.rng.integers(j0 + m, j1 - m - rows + 1))
            i = int(self.rng.integers(i0 + m, i1 - m - cols + 1))
            box = (j, i, j + rows, i + cols)
            halo = (j - m, i - m, j + rows + m, i + cols + m)
            if not self._free(halo):
                continue
            return self._add(kind, box, self._height(kind), style=style, clearance=halo), box
        return None

    def chairs_around(self, table: Box, sides: str = "SNWE", spacing_m: float = 0.65) -> int:
        """Chairs along the given sides of a table box (``S`` = below it in the plan)."""
        r = self.raster
        size = r.cells(_uniform(self.rng, (0.42, 0.5)))
        gap = r.cells(_uniform(self.rng, (0.0, 0.12))) if self.rng.random() < 0.8 else 0
        spacing = r.cells(spacing_m)
        j0, i0, j1, i1 = table
        placed = 0
        for side in sides:
            length = (i1 - i0) if side in "SN" else (j1 - j0)
            n = max(1, length // spacing)
            step = length / n
            for k in range(n):
                u = int((k + 0.5) * step - size / 2)
                if side == "S":
                    box = (j0 - gap - size, i0 + u, j0 - gap, i0 + u + size)
                elif side == "N":
                    box = (j1 + gap, i0 + u, j1 + gap + size, i0 + u + size)
                elif side == "W":
                    box = (j0 + u, i0 - gap - size, j0 + u + size, i0 - gap)
                else:
                    box = (j0 + u, i1 + gap, j0 + u + size, i1 + gap + size)
                if self.rng.random() < 0.85 and self._free(box, chair=True):
                    self._add("chair", box, self._height("chair"),
                              style="legs" if self.chair_style == "legs" else "box")
                    placed += 1
        return placed

    def beside(self, kind: str, anchor: Box, side: str, size_m: tuple[float, float],
               end: str) -> FurnitureItem | None:
        """A small wall item next to ``anchor`` (placed on wall ``side``), at its ``end``
        (``start`` = smaller coordinate along the wall)."""
        r = self.raster
        along, depth = r.cells(size_m[0]), r.cells(size_m[1])
        j0, i0, j1, i1 = anchor
        gap = r.cells(0.05)
        if side in "SN":
            i = i0 - gap - along if end == "start" else i1 + gap
            j = j0 if side == "S" else j1 - depth
            box = (j, i, j + depth, i + along)
        else:
            j = j0 - gap - along if end == "start" else j1 + gap
            i = i0 if side == "W" else i1 - depth
            box = (j, i, j + along, i + depth)
        if self._free(box) and self._backed(box, side):
            return self._add(kind, box, self._height(kind))
        return None

    def in_front(self, kind: str, anchor: Box, side: str, size_m: tuple[float, float],
                 gap_m: float, chair: bool = False) -> FurnitureItem | None:
        """An item centred in front of a wall item (``size_m`` = along, depth)."""
        r = self.raster
        along, depth, gap = r.cells(size_m[0]), r.cells(size_m[1]), r.cells(gap_m)
        j0, i0, j1, i1 = anchor
        if side in "SN":
            i = (i0 + i1) // 2 - along // 2
            j = j1 + gap if side == "S" else j0 - gap - depth
            box = (j, i, j + depth, i + along)
        else:
            j = (j0 + j1) // 2 - along // 2
            i = i1 + gap if side == "W" else i0 - gap - depth
            box = (j, i, j + along, i + depth)
        if not self._free(box, chair=chair):
            return None
        if kind == "chair":
            return self._add("chair", box, self._height("chair"),
                             style="legs" if self.chair_style == "legs" else "box")
        return self._add(kind, box, self._height(kind))

    # ------------------------------------------------------------ finishing
    def finish(self) -> list[FurnitureItem]:
        """Check that the free floor of the furnished part is one piece; fill small
        pockets, take items back (last first) while a larger piece is cut off.

        The check covers the furnished boxes and their walls; floor of this room on the
        edge of that window continues into the rest of the room, so every piece touching
        the edge counts as connected. Returns the items kept.
        """
        r = self.raster
        cell_area = r.resolution_m**2
        rows, cols = r.floor.shape
        grow = r.cells(0.2)
        window = (slice(max(0, min(b[0] for b in self.boxes) - grow),
                        min(rows, max(b[2] for b in self.boxes) + grow)),
                  slice(max(0, min(b[1] for b in self.boxes) - grow),
                        min(cols, max(b[3] for b in self.boxes) + grow)))
        while self._drawn:
            pieces, n = ndimage.label(r.room[window] == self.label)
            if n <= 1:
                return self.items
            sizes = np.bincount(pieces.ravel(), minlength=n + 1)
            sizes[0] = 0
            edge = np.unique(np.concatenate([pieces[0], pieces[-1], pieces[:, 0],
                                             pieces[:, -1]]))
            edge = edge[edge > 0]
            connected = set(edge.tolist()) or {int(sizes.argmax())}
            cut_off = [k for k in range(1, n + 1) if k not in connected]
            if not cut_off:
                return self.items
            if all(sizes[k] * cell_area <= MAX_POCKET_M2 for k in cut_off):
                extents = ndimage.find_objects(pieces)
                for k in cut_off:
                    found = extents[k - 1]
                    # The pocket and a one-cell ring around it, in window coordinates.
                    ring = tuple(slice(max(0, f.start - 1), f.stop + 1) for f in found)
                    sub = tuple(slice(w.start + g.start, w.start + g.stop)
                                for w, g in zip(window, ring, strict=True))
                    pocket = pieces[ring] == k
                    around = ndimage.maximum_filter(r.height[sub], size=3)
                    r.height[sub][pocket] = np.maximum(around[pocket],
                                                       FURNITURE_HEIGHTS_M["chair"][0])
                    r.floor[sub][pocket] = False
                    r.room[sub][pocket] = 0
                return self.items
            self._undo_last()
        return self.items

    def _undo_last(self) -> None:
        self._drawn.pop()
        self.items.pop()
        for name, saved in self._snapshot.items():
            getattr(self.raster, name)[self.bbox] = saved
        for item, box, clearance in self._drawn:
            self._draw(item, box, clearance)


# ------------------------------------------------------------------ recipes
def furnish_room(furnisher: RoomFurnisher, room_type: str, level: float) -> list[FurnitureItem]:
    """Furnish one room by its type; ``level`` in [0, 1] scales how much is placed."""
    rng = furnisher.rng

    def maybe(p: float) -> bool:
        return bool(rng.random() < p * level)

    recipe = _RECIPES.get(room_type)
    if recipe is not None:
        recipe(furnisher, rng, maybe, level)
    return furnisher.finish()


def _living(f: RoomFurnisher, rng, maybe, level) -> None:
    if maybe(1.0):
        sofa = f.against_wall("sofa", _uniform(rng, (1.6, 2.4)), _uniform(rng, (0.85, 0.95)),
                              style="sofa", front_m=1.0)
        if sofa is not None:
            _, box, side = sofa
            f.in_front("coffee_table", box, side,
                       (_uniform(rng, (0.9, 1.2)), _uniform(rng, (0.5, 0.6))),
                       _uniform(rng, (0.35, 0.45)))
    if maybe(0.7):
        f.against_wall("tv_stand", _uniform(rng, (1.2, 1.8)), _uniform(rng, (0.4, 0.5)))
    if maybe(0.5):
        f.against_wall("armchair", _uniform(rng, (0.75, 0.9)), _uniform(rng, (0.75, 0.9)),
                       style="sofa", where="corner")
    for _ in range(int(rng.integers(0, 3))):
        if maybe(0.7):
            f.against_wall("shelf", _uniform(rng, (0.6, 2.0)), _uniform(rng, (0.3, 0.4)),
                           front_m=0.5)
    if maybe(0.5):
        _dining(f, rng, maybe, level)
    if maybe(0.4):
        size = _uniform(rng, (0.3, 0.5))
        f.against_wall("plant", size, size, where="corner", style="disc", front_m=0.0)


def _dining(f: RoomFurnisher, rng, maybe, level) -> None:
    if rng.random() < 0.3:
        diameter = _uniform(rng, (0.8, 1.2))
        placed = f.free_standing("table", (diameter, diameter), margin_m=0.6, style="disc")
    else:
        placed = f.free_standing("table", (_uniform(rng, (1.2, 1.8)),
                                           _uniform(rng, (0.8, 1.0))), margin_m=0.6)
    if placed is not None:
        f.chairs_around(placed[1])
    if maybe(0.4):
        f.against_wall("sideboard", _uniform(rng, (1.2, 1.8)), _uniform(rng, (0.4, 0.5)))


def _kitchen(f: RoomFurnisher, rng, maybe, level) -> None:
    length_m = _uniform(rng, (1.8, 3.6))
    counter = None
    for _ in range(6):
        counter = f.against_wall("counter", length_m, _uniform(rng, (0.6, 0.65)),
                                 where="corner", front_m=1.0)
        if counter is not None:
            break
        length_m *= 0.8
    if counter is not None and maybe(0.6):
        f.against_wall("counter", _uniform(rng, (1.2, 2.4)), _uniform(rng, (0.6, 0.65)),
                       where="corner", front_m=1.0)
    if maybe(0.8):
        f.against_wall("fridge", _uniform(rng, (0.6, 0.7)), _uniform(rng, (0.6, 0.7)),
                       where="corner", front_m=0.8)
    if maybe(0.3):
        f.free_standing("island", (_uniform(rng, (1.2, 2.0)), _uniform(rng, (0.9, 1.0))),
                        margin_m=0.9)
    elif maybe(0.5):
        placed = f.free_standing("table", (_uniform(rng, (0.8, 1.2)),
                                           _uniform(rng, (0.7, 0.8))), margin_m=0.5)
        if placed is not None:
            f.chairs_around(placed[1])


def _bedroom(f: RoomFurnisher, rng, maybe, level) -> None:
    width = _uniform(rng, (1.4, 1.8)) if rng.random() < 0.6 else _uniform(rng, (0.9, 1.0))
    if maybe(1.0):
        bed = f.against_wall("bed", width, _uniform(rng, (1.85, 2.0)), front_m=0.6)
        if bed is not None:
            _, box, side = bed
            for end in ("start", "end"):
                if maybe(0.7):
                    size = _uniform(rng, (0.4, 0.5))
                    f.beside("nightstand", box, side, (size, size), end)
    if maybe(0.85):
        f.against_wall("wardrobe", _uniform(rng, (0.8, 2.4)), _uniform(rng, (0.55, 0.65)),
                       front_m=0.7)
    if maybe(0.35):
        _desk(f, rng)
    if maybe(0.3):
        f.against_wall("shelf", _uniform(rng, (0.6, 1.2)), _uniform(rng, (0.3, 0.4)))


def _desk(f: RoomFurnisher, rng, front_m: float = 0.9) -> None:
    desk = f.against_wall("desk", _uniform(rng, (1.2, 1.8)), _uniform(rng, (0.6, 0.8)),
                          front_m=front_m)
    if desk is not None:
        _, box, side = desk
        size = _uniform(rng, (0.45, 0.55))
        f.in_front("chair", box, side, (size, size), _uniform(rng, (0.0, 0.15)), chair=True)


def _bathroom(f: RoomFurnisher, rng, maybe, level) -> None:
    if maybe(0.6):
        f.against_wall("bathtub", _uniform(rng, (1.6, 1.8)), _uniform(rng, (0.7, 0.8)),
                       where="corner", front_m=0.5)
    if maybe(1.0):
        f.against_wall("toilet", _uniform(rng, (0.38, 0.42)), _uniform(rng, (0.6, 0.7)),
                       front_m=0.5)
    if maybe(0.9):
        f.against_wall("vanity", _uniform(rng, (0.6, 1.2)), _uniform(rng, (0.45, 0.55)),
                       front_m=0.5)
    if maybe(0.3):
        f.against_wall("washer", 0.6, 0.6, where="corner", front_m=0.5)


def _storage(f: RoomFurnisher, rng, maybe, level) -> None:
    for _ in range(int(rng.integers(1, 4))):
        if maybe(0.9):
            f.against_wall("shelf", _uniform(rng, (0.8, 2.0)), _uniform(rng, (0.3, 0.5)),
                           front_m=0.6)


def _hallway(f: RoomFurnisher, rng, maybe, level) -> None:
    if maybe(0.4):
        f.against_wall("cabinet", _uniform(rng, (0.8, 1.4)), _uniform(rng, (0.3, 0.4)),
                       front_m=0.8)
    if maybe(0.3):
        f.against_wall("shelf", _uniform(rng, (0.6, 1.2)), _uniform(rng, (0.3, 0.35)),
                       front_m=0.8)


def _office(f: RoomFurnisher, rng, maybe, level) -> None:
    for _ in range(int(rng.integers(1, 3))):
        if maybe(1.0):
            _desk(f, rng)
    if maybe(0.7):
        f.against_wall("shelf", _uniform(rng, (0.8, 2.0)), _uniform(rng, (0.3, 0.4)))
    if maybe(0.5):
        f.against_wall("cabinet", _uniform(rng, (0.4, 0.8)), _uniform(rng, (0.45, 0.6)))
    if maybe(0.2):
        size = _uniform(rng, (0.3, 0.5))
        f.against_wall("plant", size, size, where="corner", style="disc", front_m=0.0)


def _meeting(f: RoomFurnisher, rng, maybe, level) -> None:
    if maybe(1.0):
        placed = f.free_standing("meeting_table", (_uniform(rng, (2.0, 4.0)),
                                                   _uniform(rng, (1.0, 1.4))), margin_m=0.9)
        if placed is None:
            placed = f.free_standing("table", (_uniform(rng, (1.4, 2.0)),
                                               _uniform(rng, (0.8, 1.0))), margin_m=0.7)
        if placed is not None:
            f.chairs_around(placed[1], spacing_m=_uniform(rng, (0.6, 0.75)))
    if maybe(0.4):
        f.against_wall("sideboard", _uniform(rng, (1.2, 2.0)), _uniform(rng, (0.45, 0.5)))
    if maybe(0.3):
        size = _uniform(rng, (0.3, 0.5))
        f.against_wall("plant", size, size, where="corner", style="disc", front_m=0.0)


def _cubicles(f: RoomFurnisher, rng) -> bool:
    """A block of cubicles: thin partitions (0.06 m, 1.05-1.25 m high) around 2.0-2.6 m
    cells in one or two back-to-back rows, each open to a 1 m aisle through a 0.8-1.0 m
    gap, with a desk against its back partition and a chair."""
    r = f.raster
    cell, thick = r.cells(_uniform(rng, (2.0, 2.6))), r.cells(0.06)
    gap, margin = r.cells(_uniform(rng, (0.8, 1.0))), r.cells(1.0)
    n, n_rows = int(rng.integers(2, 5)), int(rng.integers(1, 3))
    along, across = n * cell + thick, n_rows * cell + thick
    height = f._height("partition")
    desk_depth = r.cells(_uniform(rng, (0.6, 0.75)))
    desk_len = min(r.cells(_uniform(rng, (1.2, 1.6))), cell - 2 * thick)
    for _try in range(24):
        j0, i0, j1, i1 = f._pick_box("area")
        horizontal = bool(rng.random() < 0.5)
        rows, cols = (across, along) if horizontal else (along, across)
        if j1 - j0 < rows + 2 * margin or i1 - i0 < cols + 2 * margin:
            if n_rows == 2:
                continue
            # One row fits with its back partition against the wall and an aisle in front.
            if (j1 - j0 if horizontal else i1 - i0) < across + margin or \
                    (i1 - i0 if horizontal else j1 - j0) < along:
                continue
        if n_rows == 2 or rng.random() < 0.3:
            if j1 - j0 < rows + 2 * margin or i1 - i0 < cols + 2 * margin:
                continue
            j = int(rng.integers(j0 + margin, j1 - margin - rows + 1))
            i = int(rng.integers(i0 + margin, i1 - margin - cols + 1))
            halo = (j - margin, i - margin, j + rows + margin, i + cols + margin)
        elif horizontal:  # back against the south wall, aisle to the north
            j = j0
            i = int(rng.integers(i0, i1 - cols + 1))
            halo = (j, i - margin, j + rows + margin, i + cols + margin)
            halo = (j, max(i0, halo[1]), halo[2], min(i1, halo[3]))
        else:  # back against the west wall, aisle to the east
            i = i0
            j = int(rng.integers(j0, j1 - rows + 1))
            halo = (max(j0, j - margin), i, min(j1, j + rows + margin), i + cols + margin)
        if f._free(halo):
            break
    else:
        return False

    def box(u0: int, v0: int, u1: int, v1: int) -> Box:
        return (j + v0, i + u0, j + v1, i + u1) if horizontal else (j + u0, i + v0, j + u1,
                                                                    i + v1)

    # The back partition runs along v = back; each row opens on the side away from it.
    back = cell if n_rows == 2 else 0
    f._add("partition", box(0, back, along, back + thick), height, clearance=halo)
    for row in range(n_rows):
        low = row == 0 and n_rows == 2  # row 0 of a double block lies below the back
        v_front = 0 if low else across - thick
        v_lo, v_hi = (0, back) if low else (back + thick, across - thick)
        for k in range(n + 1):
            f._add("partition", box(k * cell, v_lo, k * cell + thick, v_hi + (0 if low else
                                                                               thick)), height)
        for k in range(n):
            u0, u1 = k * cell + thick, (k + 1) * cell
            open_at_start = bool(rng.random() < 0.5)
            a, b = (u0 + gap, u1) if open_at_start else (u0, u1 - gap)
            if b > a:
                f._add("partition", box(a, v_front, b, v_front + thick), height)
            # Desk against the back partition, centred in the cell, chair in front of it.
            du = u0 + (u1 - u0 - desk_len) // 2
            dv = back - desk_depth if low else back + thick
            desk = box(du, dv, du + desk_len, dv + desk_depth)
            f._add("desk", desk, f._height("desk"))
            side = ("N" if horizontal else "E") if low else ("S" if horizontal else "W")
            size = _uniform(rng, (0.45, 0.55))
            f.in_front("chair", desk, side, (size, size), _uniform(rng, (0.0, 0.15)),
                       chair=True)
    return True


def _open_office(f: RoomFurnisher, rng, maybe, level) -> None:
    r = f.raster
    if rng.random() < 0.5:
        for _ in range(int(rng.integers(1, 4))):
            if maybe(1.0):
                _cubicles(f, rng)
    desk_w, desk_d = _uniform(rng, (1.2, 1.6)), _uniform(rng, (0.7, 0.8))
    step, half_depth, margin = r.cells(desk_w), r.cells(desk_d), r.cells(1.0)
    height = f._height("desk")
    for _ in range(int(rng.integers(2, 7))):
        if not maybe(1.0):
            continue
        # A cluster: n back-to-back pairs of desks, free floor of 1 m all around.
        n = int(rng.integers(2, 5))
        along, across = n * step, 2 * half_depth
        for _try in range(24):
            j0, i0, j1, i1 = f._pick_box("area")
            horizontal = bool(rng.random() < 0.5)
            rows, cols = (across, along) if horizontal else (along, across)
            if j1 - j0 < rows + 2 * margin or i1 - i0 < cols + 2 * margin:
                continue
            j = int(rng.integers(j0 + margin, j1 - margin - rows + 1))
            i = int(rng.integers(i0 + margin, i1 - margin - cols + 1))
            halo = (j - margin, i - margin, j + rows + margin, i + cols + margin)
            if not f._free(halo):
                continue
            for k in range(n):
                for pair in range(2):
                    if horizontal:
                        desk = (j + pair * half_depth, i + k * step,
                                j + (pair + 1) * half_depth, i + (k + 1) * step)
                    else:
                        desk = (j + k * step, i + pair * half_depth,
                                j + (k + 1) * step, i + (pair + 1) * half_depth)
                    f._add("desk", desk, height, clearance=halo)
            f.chairs_around((j, i, j + rows, i + cols), sides="SN" if horizontal else "WE",
                            spacing_m=desk_w)
            break
    for _ in range(int(rng.integers(0, 4))):
        if maybe(0.8):
            f.against_wall("shelf", _uniform(rng, (0.8, 2.0)), _uniform(rng, (0.35, 0.45)))
    if maybe(0.4):
        size = _uniform(rng, (0.3, 0.5))
        f.against_wall("plant", size, size, where="corner", style="disc", front_m=0.0)


def _kitchenette(f: RoomFurnisher, rng, maybe, level) -> None:
    f.against_wall("counter", _uniform(rng, (1.2, 2.6)), _uniform(rng, (0.6, 0.65)),
                   where="corner", front_m=1.0)
    if maybe(0.7):
        f.against_wall("fridge", 0.6, 0.65, where="corner", front_m=0.8)
    if maybe(0.5):
        placed = f.free_standing("table", (_uniform(rng, (0.8, 1.2)),
                                           _uniform(rng, (0.7, 0.8))), margin_m=0.5)
        if placed is not None:
            f.chairs_around(placed[1])


def _lobby(f: RoomFurnisher, rng, maybe, level) -> None:
    for _ in range(int(rng.integers(1, 3))):
        if maybe(0.8):
            f.against_wall("sofa", _uniform(rng, (1.6, 2.4)), _uniform(rng, (0.8, 0.9)),
                           style="sofa", front_m=1.0)
    if maybe(0.6):
        f.against_wall("counter", _uniform(rng, (1.6, 3.0)), _uniform(rng, (0.6, 0.8)),
                       front_m=1.2)
    for _ in range(int(rng.integers(0, 3))):
        size = _uniform(rng, (0.3, 0.5))
        if maybe(0.6):
            f.against_wall("plant", size, size, where="corner", style="disc", front_m=0.0)


def _study(f: RoomFurnisher, rng, maybe, level) -> None:
    _desk(f, rng)
    for _ in range(int(rng.integers(1, 3))):
        if maybe(0.8):
            f.against_wall("shelf", _uniform(rng, (0.8, 2.0)), _uniform(rng, (0.3, 0.4)))
    if maybe(0.4):
        f.against_wall("armchair", 0.8, 0.8, style="sofa", where="corner")


_RECIPES = {
    "living": _living,
    "dining": _dining,
    "kitchen": _kitchen,
    "bedroom": _bedroom,
    "bathroom": _bathroom,
    "storage": _storage,
    "hallway": _hallway,
    "office": _office,
    "meeting": _meeting,
    "open_office": _open_office,
    "kitchenette": _kitchenette,
    "lobby": _lobby,
    "study": _study,
}
"""Room type -> recipe. Corridors of offices get no furniture (pillars aside)."""

ROOM_TYPES: tuple[str, ...] = (*_RECIPES, "corridor")
"""Every room type the generator assigns."""


def _put_pillar(raster: PlanRaster, room: int, centre: tuple[int, int], size: int, style: str,
                inner: Box | None) -> FurnitureItem | None:
    """Draw one full-height pillar centred on cell ``centre`` if it lands on this room's
    free floor (``inner`` None) or on wall and this room's floor only, clear of doors
    (``inner`` = the room box the pillar may protrude into)."""
    cj, ci = centre
    box = (cj - size // 2, ci - size // 2, cj - size // 2 + size, ci - size // 2 + size)
    rows, cols = raster.floor.shape
    if box[0] < 0 or box[1] < 0 or box[2] > rows or box[3] > cols:
        return None
    sl = (slice(box[0], box[2]), slice(box[1], box[3]))
    label = room + 1
    if raster.keepout[sl].any() or raster.reserved[sl].any():
        return None
    if inner is None:
        if not (raster.room[sl] == label).all():
            return None
    else:
        on_room = raster.room[sl] == label
        on_wall = ~raster.floor[sl] & (raster.height[sl] >= FULL_HEIGHT_M)
        if not (on_room | on_wall).all() or not on_room.any():
            return None
    solid = np.ones((size, size), dtype=bool)
    if style == "disc":
        jj, ii = np.mgrid[0:size, 0:size]
        c = (size - 1) / 2
        solid = (jj - c) ** 2 + (ii - c) ** 2 <= (size / 2) ** 2
    raster.height[sl] = np.where(solid, FULL_HEIGHT_M, raster.height[sl])
    raster.floor[sl] &= ~solid
    raster.room[sl] = np.where(solid, 0, raster.room[sl]).astype(raster.room.dtype)
    raster.reserved[sl] = True
    # The clearance around a pillar keeps desks and tables from hugging it.
    halo = raster.cells(0.3)
    raster.clearance[max(0, box[0] - halo):box[2] + halo, max(0, box[1] - halo):box[3] + halo] \
        = True
    x0, y0, x1, y1 = raster.world_box(box)
    return FurnitureItem("pillar", x0, y0, x1, y1, FULL_HEIGHT_M, 0.0, style, "", room)


def place_pillars(raster: PlanRaster, room: int, boxes: Sequence[Box],
                  rng: np.random.Generator, spacing_m: float, mode: str) -> list[FurnitureItem]:
    """Full-height structural pillars (0.3-0.6 m, square or round, one style per call).

    ``mode="grid"``: a regular grid at ``spacing_m`` inside the boxes of a room (boxes at
    least 1.6 spacings long on a side get a row of pillars). ``mode="corners"``: a column
    at each inner corner of the boxes with probability 0.5, half in the walls.
    Pillars that would touch a door zone, an item or another room are left out.
    """
    size = raster.cells(_uniform(rng, (0.3, 0.6) if mode == "grid" else (0.3, 0.45)))
    style = "disc" if rng.random() < 0.5 else "box"
    spacing = raster.cells(spacing_m)
    items = []
    for j0, i0, j1, i1 in boxes:
        if mode == "corners":
            for cj, ci in ((j0, i0), (j0, i1 - 1), (j1 - 1, i0), (j1 - 1, i1 - 1)):
                if rng.random() < 0.5:
                    item = _put_pillar(raster, room, (cj, ci), size, style, (j0, i0, j1, i1))
                    if item is not None:
                        items.append(item)
            continue
        n_j = max(1, round((j1 - j0) / spacing)) - 1
        n_i = max(1, round((i1 - i0) / spacing)) - 1
        if (j1 - j0) >= 1.6 * spacing and n_i == 0:
            n_i = 1
        if (i1 - i0) >= 1.6 * spacing and n_j == 0:
            n_j = 1
        if n_j == 0 or n_i == 0:
            continue
        for a in range(n_j):
            for b in range(n_i):
                cj = j0 + (j1 - j0) * (a + 1) // (n_j + 1)
                ci = i0 + (i1 - i0) * (b + 1) // (n_i + 1)
                item = _put_pillar(raster, room, (cj, ci), size, style, None)
                if item is not None:
                    items.append(item)
    return items


# ------------------------------------------------------------------ whole plans
def furnish_plan(raster: PlanRaster, plan: Plan, grid: Grid, rng: np.random.Generator,
                 level: float, chair_style: str, params: FurnishingParams
                 ) -> list[FurnitureItem]:
    """Furnish every reachable merged room of a plan (in place on ``raster``).

    Open offices and lobbies may get a pillar grid, office buildings structural columns
    in the room corners (all rooms or none), then each room type of a merged room is
    furnished in the free interior of its rectangles.

    Args:
        raster: the plan's raster (:class:`PlanRaster`, rows from the bottom).
        plan: the plan (rooms with ``group`` and ``room_type``).
        grid: the raster's geometry.
        rng: the scene's furniture stream.
        level: furnishing level in (0, 1] (scales the odds of each item).
        chair_style: ``solid`` or ``legs``.
        params: scene-level furnishing probabilities and sizes.
    """
    room_boxes: dict[int, list[Box]] = {}
    for room in plan.rooms:
        room_boxes.setdefault(room.group, []).append(
            interior_cell_box(grid, room.rect, plan.interior_wall_m))
    columns = plan.kind == "office" and rng.random() < params.office_columns_prob
    items: list[FurnitureItem] = []
    for group in range(plan.n_groups):
        if group in plan.unreached:
            continue
        members = [room for room in plan.rooms if room.group == group]
        types = sorted({room.room_type for room in members})
        boxes_by_type: dict[str, list[Box]] = {member.room_type: [] for member in members}
        for member in members:
            boxes_by_type[member.room_type].append(
                interior_cell_box(grid, member.rect, plan.interior_wall_m))
        large = boxes_by_type.get("open_office", []) + boxes_by_type.get("lobby", [])
        if large and rng.random() < params.pillar_grid_prob:
            spacing_m = uniform(rng, params.pillar_spacing_m)
            items += place_pillars(raster, group, large, rng, mode="grid", spacing_m=spacing_m)
        if columns and "corridor" not in types and "hallway" not in types:
            items += place_pillars(raster, group, room_boxes[group], rng, mode="corners",
                                   spacing_m=0.0)
        for room_type in types:
            part = [(j0, i0, j1, i1) for j0, i0, j1, i1 in boxes_by_type[room_type]
                    if j1 > j0 and i1 > i0]
            if not part:
                continue
            furnisher = RoomFurnisher(raster, group, part, rng, chair_style,
                                      room_boxes=room_boxes[group])
            items += furnish_room(furnisher, room_type, level)
    return items
