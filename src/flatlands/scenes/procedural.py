"""Procedural indoor scenes: the embedded default source (apartments, offices, houses).

``generate_scene(index, seed)`` builds one :class:`BEVScene` from a seeded plan; scenes
are independent (the random stream is ``SeedSequence([seed, index])``) and identical for
the same ``(seed, index, config)``. The plan is made in metres and then rasterised:

1. **Footprint.** Apartments and houses: a rectangle, an L, a T or a U, cut into blocks
   of rectangles. Offices: a corridor spine along the long axis (1.6-2.6 m wide) with
   bands of rooms 3.5-6.5 m deep on one or both sides, optionally a cross corridor, a
   lobby at one end, and rooms left out at one end of a band (an L-shaped building).
2. **Rooms.** Each block is cut by recursive binary space partition into rooms of the
   kind's size (apartments and houses may first get a 1.1-1.5 m hallway, partly
   replaced by an annex merged into a neighbouring room: an L-shaped room).
3. **Room types** by area and adjacency: living, kitchen, bedrooms, bathrooms, storage,
   study, dining, hallway; offices, meeting rooms, open-plan offices, kitchenettes,
   storage, lobby, corridor.
4. **Open plan.** Some neighbours are merged without a wall, fully or through a
   1.4-3 m archway (kitchen-living, dining, office pairs, corridor pieces, the lobby).
5. **Doors** on shared walls (0.7-1.2 m wide, at least ``t/2 + 0.1`` m from each wall
   end): a random spanning tree over the room adjacency graph, weighted to favour doors
   onto corridors and hallways and to avoid bathroom-kitchen doors, plus a few extra
   doors, so every room is reachable.
6. **Non-rectangular shapes.** Building corners cut by a diagonal wall or rounded (the
   outside becomes invalid), wall blocks (shafts) notched into room corners, diagonal
   walls across room corners, and L/T-shaped rooms from merges and annexes.
7. **Raster** at ``resolution_m`` (0.02 m): every plan rectangle's boundary is a wall
   band ``t`` thick (interior walls 0.10-0.15 m, one thickness per scene rounded to an
   even number of cells), the exterior wall extends outwards to a total 0.15-0.25 m,
   walls are full-height (1.25 m) obstacles; outside the exterior wall is invalid.
   Doors and openings are cut out, with a clearance zone of 1 m on both sides of each
   door (0.6 m along openings) where no furniture goes.
8. **Furniture** room by room (:mod:`flatlands.scenes.procedural_furniture`), at a
   furnishing level drawn per scene (some scenes are left empty, like plain floor
   plans), then a final check that the floor is one 4-connected component.

World frame (that of :mod:`flatlands.scenes.scene`): the building's bounding box spans
``[0, W] x [0, H]`` metres; ``origin_m`` (the raster's bottom-left corner) lies the
exterior wall and ``margin_m`` further out, at ``(-p, -p)`` with ``p`` rounded up to whole
cells. ``seed`` and ``index`` are non-negative integers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from flatlands.scenes.procedural_furniture import (
    FULL_HEIGHT_M,
    MAX_POCKET_M2,
    FurnitureItem,
    PlanRaster,
    RoomFurnisher,
    furnish_room,
    place_pillars,
)
from flatlands.scenes.scene import BEVScene, SceneMetadata

SOURCE_NAME: str = "Procedural"
"""``SceneMetadata.source`` of every procedural scene."""

KINDS: tuple[str, ...] = ("apartment", "office", "house")
"""Scene kinds, in the order of :attr:`ProceduralConfig.kind_weights`."""

SNAP_M: float = 0.1
"""Plan coordinates (room rectangles) are multiples of this."""

MAX_ATTEMPTS: int = 12
"""Plans are redrawn (from the same stream) until one is connected and rasterises to one
floor component; after this many the last one is kept with unreachable rooms walled up."""


@dataclass(frozen=True)
class ProceduralConfig:
    """Generator settings (the defaults are the embedded data set).

    Attributes:
        resolution_m: raster cell side, metres.
        kind_weights: probability of apartment, office, house.
        interior_wall_m: range of the interior wall thickness (one per scene), metres.
        exterior_wall_m: range of the total exterior wall thickness, metres.
        door_width_m: range of doorway widths, metres.
        margin_m: invalid border around the exterior wall, metres.
        furnish: place furniture (the layout does not depend on it).
        empty_prob: probability that a scene is left unfurnished (a bare floor plan).
        furnish_level: range of the per-scene furnishing level (scales item odds).
    """

    resolution_m: float = 0.02
    kind_weights: tuple[float, float, float] = (0.4, 0.35, 0.25)
    interior_wall_m: tuple[float, float] = (0.10, 0.15)
    exterior_wall_m: tuple[float, float] = (0.15, 0.25)
    door_width_m: tuple[float, float] = (0.7, 1.2)
    margin_m: float = 0.4
    furnish: bool = True
    empty_prob: float = 0.2
    furnish_level: tuple[float, float] = (0.2, 1.0)

    def __post_init__(self) -> None:
        if not (self.resolution_m > 0 and np.isfinite(self.resolution_m)):
            raise ValueError(f"resolution_m must be positive, got {self.resolution_m}")
        if len(self.kind_weights) != len(KINDS) or min(self.kind_weights) < 0 or \
                sum(self.kind_weights) <= 0:
            raise ValueError(f"kind_weights must be {len(KINDS)} non-negative weights "
                             f"({', '.join(KINDS)}) with a positive sum")
        low, high = self.door_width_m
        if not 0 < low <= high:
            raise ValueError(f"door_width_m must be a range 0 < low <= high, got "
                             f"{self.door_width_m}")
        if not 0 < self.interior_wall_m[0] <= self.interior_wall_m[1] or \
                not 0 < self.exterior_wall_m[0] <= self.exterior_wall_m[1]:
            raise ValueError("wall thickness ranges must be 0 < low <= high")


@dataclass(frozen=True)
class KindParams:
    """Size and shape parameters of one scene kind (metres, square metres).

    Offices use ``area_m2``, ``hallway_width_m`` (the corridor), ``shape_probs["L"]``,
    ``corner_cut_prob``, ``notch_prob`` and the door probabilities; their rooms are laid
    out along the corridor (bands 3.5-6.5 m deep, rooms 2.6-16 m wide), so ``aspect``,
    ``room_area_m2`` and ``min_side_m`` apply to apartments and houses only.
    """

    area_m2: tuple[float, float]
    aspect: tuple[float, float]
    room_area_m2: tuple[float, float]
    min_side_m: float
    hallway_prob: float
    hallway_width_m: tuple[float, float]
    shape_probs: dict[str, float]
    corner_cut_prob: float
    open_kitchen_prob: float
    notch_prob: float
    extra_door_prob: float
    second_door_prob: float


KIND_PARAMS: dict[str, KindParams] = {
    "apartment": KindParams(area_m2=(45.0, 130.0), aspect=(1.0, 2.0),
                            room_area_m2=(13.0, 24.0), min_side_m=2.2, hallway_prob=0.55,
                            hallway_width_m=(1.1, 1.5),
                            shape_probs={"rect": 0.55, "L": 0.35, "T": 0.0, "U": 0.10},
                            corner_cut_prob=0.08, open_kitchen_prob=0.5, notch_prob=0.2,
                            extra_door_prob=0.2, second_door_prob=0.03),
    "house": KindParams(area_m2=(90.0, 220.0), aspect=(1.0, 1.8), room_area_m2=(14.0, 28.0),
                        min_side_m=2.3, hallway_prob=0.7, hallway_width_m=(1.1, 1.6),
                        shape_probs={"rect": 0.35, "L": 0.4, "T": 0.15, "U": 0.10},
                        corner_cut_prob=0.15, open_kitchen_prob=0.6, notch_prob=0.2,
                        extra_door_prob=0.2, second_door_prob=0.05),
    "office": KindParams(area_m2=(150.0, 650.0), aspect=(1.5, 3.5), room_area_m2=(10.0, 25.0),
                         min_side_m=2.4, hallway_prob=1.0, hallway_width_m=(1.6, 2.6),
                         shape_probs={"rect": 0.7, "L": 0.3, "T": 0.0, "U": 0.0},
                         corner_cut_prob=0.12, open_kitchen_prob=0.0, notch_prob=0.15,
                         extra_door_prob=0.3, second_door_prob=0.3),
}
"""Per-kind size and shape parameters."""


# ----------------------------------------------------------------------- plan types
@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle in plan metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.width * self.height


@dataclass
class PlanRoom:
    """One rectangle of the plan (a room, a corridor piece, or part of a merged room).

    Attributes:
        rect: the rectangle (wall centre lines on its boundary).
        role: ``room``, ``corridor`` or ``annex`` (a hallway end merged into a neighbour).
        room_type: furniture recipe (see :data:`procedural_furniture.ROOM_TYPES`).
        group: index of the merged room it belongs to.
    """

    rect: Rect
    role: str = "room"
    room_type: str = ""
    group: int = -1


@dataclass(frozen=True)
class WallGap:
    """A doorway or an open-plan opening in a wall.

    Attributes:
        axis: ``x`` for a wall along x (at ``y = line``), ``y`` for a wall along y.
        line: the wall's centre line coordinate, metres.
        lo, hi: the gap's extent along the wall, metres.
        rooms: the two merged-room indices it joins.
    """

    axis: str
    line: float
    lo: float
    hi: float
    rooms: tuple[int, int]

    @property
    def width(self) -> float:
        return self.hi - self.lo

    def segment(self) -> tuple[float, float, float, float]:
        """World ``(x0, y0, x1, y1)`` of the gap on the wall centre line."""
        if self.axis == "x":
            return (self.lo, self.line, self.hi, self.line)
        return (self.line, self.lo, self.line, self.hi)


@dataclass
class ProceduralLayout:
    """Everything the generator decided, in plan metres (for tests and inspection).

    Attributes:
        kind: ``apartment``, ``office`` or ``house``.
        footprint: ``rect``, ``L``, ``T`` or ``U``.
        rooms: plan rectangles.
        group_types: per merged room, the sorted set of its room types.
        doors: doorways (0.7-1.2 m).
        openings: open-plan openings between rectangles of one merged room.
        corner_cuts: ``(corner, style, size_m)`` of cut building corners.
        notches: ``(style, x0, y0, x1, y1)`` of wall blocks and diagonal corners.
        furniture: placed items.
        interior_wall_m, exterior_wall_m: wall thicknesses.
        furnish_level: 0 for an unfurnished scene.
        walled_up: merged rooms that could not be connected and were filled (normally 0).
        non_rectangular: merged rooms whose floor is not a rectangle (unions, notches,
            cut corners).
        attempts: plans drawn until one was connected (normally 1).
    """

    kind: str
    footprint: str
    rooms: list[PlanRoom]
    group_types: list[list[str]]
    doors: list[WallGap]
    openings: list[WallGap]
    corner_cuts: list[tuple[str, str, float]]
    notches: list[tuple[str, float, float, float, float]]
    furniture: list[FurnitureItem] = field(default_factory=list)
    interior_wall_m: float = 0.12
    exterior_wall_m: float = 0.2
    furnish_level: float = 0.0
    walled_up: int = 0
    non_rectangular: list[int] = field(default_factory=list)
    attempts: int = 1

    @property
    def n_groups(self) -> int:
        return len(self.group_types)


# -------------------------------------------------------------------- helpers
def _snap(value: float) -> float:
    return round(value / SNAP_M) * SNAP_M


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """A uniform draw in ``bounds``; an empty range (high <= low) gives low."""
    low, high = bounds
    return float(low + max(0.0, high - low) * rng.random())


def _shared(a: Rect, b: Rect, eps: float = 1e-6) -> tuple[str, float, float, float] | None:
    """Shared boundary of two rectangles: ``(axis, line, lo, hi)`` or None."""
    for line_a, line_b in ((a.x1, b.x0), (a.x0, b.x1)):
        if abs(line_a - line_b) < eps:
            lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
            if hi - lo > eps:
                return ("y", line_a, lo, hi)
    for line_a, line_b in ((a.y1, b.y0), (a.y0, b.y1)):
        if abs(line_a - line_b) < eps:
            lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
            if hi - lo > eps:
                return ("x", line_a, lo, hi)
    return None


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[max(ra, rb)] = min(ra, rb)
        return True


# ------------------------------------------------------------------ footprints
def _bsp(rect: Rect, rng: np.random.Generator, target: float, min_side: float,
         out: list[Rect]) -> None:
    """Recursive binary space partition of ``rect`` into rooms of about ``target`` m²."""
    w, h = rect.width, rect.height
    can_x, can_y = w >= 2 * min_side, h >= 2 * min_side
    elongated = max(w, h) > 2.6 * min(w, h)
    stop = rect.area <= target * _uniform(rng, (0.8, 1.7)) and not elongated
    if stop or not (can_x or can_y):
        out.append(rect)
        return
    split_x = can_x and (not can_y or (w >= h) == bool(rng.random() < 0.85))
    length = w if split_x else h
    cut = _snap(float(np.clip(length * _uniform(rng, (0.3, 0.7)), min_side, length - min_side)))
    if split_x:
        parts = (Rect(rect.x0, rect.y0, rect.x0 + cut, rect.y1),
                 Rect(rect.x0 + cut, rect.y0, rect.x1, rect.y1))
    else:
        parts = (Rect(rect.x0, rect.y0, rect.x1, rect.y0 + cut),
                 Rect(rect.x0, rect.y0 + cut, rect.x1, rect.y1))
    for part in parts:
        _bsp(part, rng, target, min_side, out)


def _blocks(shape: str, width: float, height: float, rng: np.random.Generator,
            min_side: float) -> list[Rect]:
    """Rectangles tiling a rect / L / T / U footprint inside ``[0, width] x [0, height]``."""
    if shape == "rect":
        return [Rect(0, 0, width, height)]
    depth = _snap(height * _uniform(rng, (0.35, 0.55)))
    depth = float(np.clip(depth, min_side, height - min_side))
    if shape == "L":
        cut = _snap(float(np.clip(width * _uniform(rng, (0.3, 0.5)), min_side, width - min_side)))
        keep_left = bool(rng.random() < 0.5)
        base = Rect(0, 0, width, height - depth)
        wing = Rect(0, height - depth, width - cut, height) if keep_left else \
            Rect(cut, height - depth, width, height)
        blocks = [base, wing]
    elif shape == "T":
        stem = _snap(float(np.clip(width * _uniform(rng, (0.3, 0.5)), min_side,
                                   width - 2 * min_side)))
        left = _snap(float(_uniform(rng, (min_side, width - stem - min_side)))) if \
            width - stem - 2 * min_side > 0 else _snap((width - stem) / 2)
        blocks = [Rect(0, depth, width, height), Rect(left, 0, left + stem, depth)]
    else:  # U: a base with two arms
        arm = _snap(float(np.clip(width * _uniform(rng, (0.25, 0.38)), min_side, width / 2 - 1.2)))
        blocks = [Rect(0, 0, width, height - depth), Rect(0, height - depth, arm, height),
                  Rect(width - arm, height - depth, width, height)]
    if rng.random() < 0.5:  # mirror vertically, so that wings point either way
        blocks = [Rect(b.x0, height - b.y1, b.x1, height - b.y0) for b in blocks]
    return blocks


def _hallway(block: Rect, rng: np.random.Generator, p: KindParams
             ) -> tuple[list[Rect], list[PlanRoom]] | None:
    """Cut a hallway strip along the long side of ``block``; returns the two side pieces
    (to partition further) and the hallway (with an optional annex end)."""
    wide = block.width >= block.height
    short = block.height if wide else block.width
    width = _snap(_uniform(rng, p.hallway_width_m))
    if short < 2 * p.min_side_m + width:
        return None
    start = _snap(float(_uniform(rng, (p.min_side_m, short - p.min_side_m - width))))
    if wide:
        a = Rect(block.x0, block.y0, block.x1, block.y0 + start)
        strip = Rect(block.x0, block.y0 + start, block.x1, block.y0 + start + width)
        b = Rect(block.x0, block.y0 + start + width, block.x1, block.y1)
    else:
        a = Rect(block.x0, block.y0, block.x0 + start, block.y1)
        strip = Rect(block.x0 + start, block.y0, block.x0 + start + width, block.y1)
        b = Rect(block.x0 + start + width, block.y0, block.x1, block.y1)
    length = strip.width if wide else strip.height
    pieces = [PlanRoom(strip, role="corridor")]
    if rng.random() < 0.6 and length > 4.0:
        # The hallway stops short of one end; the rest becomes part of a room (an L).
        keep = _snap(length * _uniform(rng, (0.45, 0.8)))
        at_start = bool(rng.random() < 0.5)
        if wide:
            lo, hi = (strip.x0, strip.x0 + keep) if at_start else (strip.x1 - keep, strip.x1)
            hall = Rect(lo, strip.y0, hi, strip.y1)
            annex = Rect(hi, strip.y0, strip.x1, strip.y1) if at_start else \
                Rect(strip.x0, strip.y0, lo, strip.y1)
        else:
            lo, hi = (strip.y0, strip.y0 + keep) if at_start else (strip.y1 - keep, strip.y1)
            hall = Rect(strip.x0, lo, strip.x1, hi)
            annex = Rect(strip.x0, hi, strip.x1, strip.y1) if at_start else \
                Rect(strip.x0, strip.y0, strip.x1, lo)
        pieces = [PlanRoom(hall, role="corridor"), PlanRoom(annex, role="annex")]
    return [a, b], pieces


def _residential_plan(rng: np.random.Generator, p: KindParams
                      ) -> tuple[str, float, float, list[PlanRoom]]:
    area = _uniform(rng, p.area_m2)
    aspect = _uniform(rng, p.aspect)
    width = _snap(np.sqrt(area * aspect))
    height = _snap(max(area / width, 2 * p.min_side_m + 0.6))
    names = list(p.shape_probs)
    shape = names[int(rng.choice(len(names), p=np.array(list(p.shape_probs.values()))))]
    if shape != "rect" and min(width, height) < 3 * p.min_side_m:
        shape = "rect"
    if shape == "U" and width < 2 * p.min_side_m + 2.4:
        shape = "L"
    blocks = _blocks(shape, width, height, rng, p.min_side_m)
    rooms: list[PlanRoom] = []
    target = _uniform(rng, p.room_area_m2)
    order = sorted(range(len(blocks)), key=lambda k: -blocks[k].area)
    for rank, k in enumerate(order):
        block = blocks[k]
        pieces: list[Rect] = [block]
        if rank == 0 and rng.random() < p.hallway_prob:
            cut = _hallway(block, rng, p)
            if cut is not None:
                pieces, hall = cut
                rooms.extend(hall)
        for piece in pieces:
            leaves: list[Rect] = []
            _bsp(piece, rng, target, p.min_side_m, leaves)
            rooms.extend(PlanRoom(leaf) for leaf in leaves)
    wanted = 1 + int(width * height > 90.0) + int(width * height > 160.0)
    _ensure_small_rooms(rooms, rng, wanted)
    return shape, width, height, rooms


SMALL_ROOM_M2: float = 7.5
"""Bathrooms and storage rooms are the rooms below this area."""


def _ensure_small_rooms(rooms: list[PlanRoom], rng: np.random.Generator, wanted: int) -> None:
    """Split strips 1.7-2.4 m deep off large rooms until ``wanted`` rooms are small (for
    bathrooms): homes need a bathroom even when the partition made only large rooms."""
    for _ in range(8):
        small = sum(r.role == "room" and r.rect.area < SMALL_ROOM_M2 for r in rooms)
        big = [k for k, r in enumerate(rooms) if r.role == "room" and r.rect.area > 14.0
               and max(r.rect.width, r.rect.height) >= 2.2 + 2.4]
        if small >= wanted or not big:
            return
        k = big[int(rng.integers(len(big)))]
        rect = rooms[k].rect
        depth = _snap(_uniform(rng, (1.7, 2.4)))
        along = _snap(_uniform(rng, (2.0, 3.0)))
        at_low = bool(rng.random() < 0.5)
        if rect.width >= rect.height:  # cut across the long (x) side
            x = rect.x0 + depth if at_low else rect.x1 - depth
            strip = Rect(rect.x0, rect.y0, x, rect.y1) if at_low else \
                Rect(x, rect.y0, rect.x1, rect.y1)
            rest = Rect(x, rect.y0, rect.x1, rect.y1) if at_low else \
                Rect(rect.x0, rect.y0, x, rect.y1)
            pieces = [strip] if strip.area < SMALL_ROOM_M2 or strip.height < along + 1.2 else \
                [Rect(strip.x0, strip.y0, strip.x1, strip.y0 + along),
                 Rect(strip.x0, strip.y0 + along, strip.x1, strip.y1)]
        else:
            y = rect.y0 + depth if at_low else rect.y1 - depth
            strip = Rect(rect.x0, rect.y0, rect.x1, y) if at_low else \
                Rect(rect.x0, y, rect.x1, rect.y1)
            rest = Rect(rect.x0, y, rect.x1, rect.y1) if at_low else \
                Rect(rect.x0, rect.y0, rect.x1, y)
            pieces = [strip] if strip.area < SMALL_ROOM_M2 or strip.width < along + 1.2 else \
                [Rect(strip.x0, strip.y0, strip.x0 + along, strip.y1),
                 Rect(strip.x0 + along, strip.y0, strip.x1, strip.y1)]
        rooms[k] = PlanRoom(rest)
        rooms.extend(PlanRoom(piece) for piece in pieces)


def _office_plan(rng: np.random.Generator, p: KindParams
                 ) -> tuple[str, float, float, list[PlanRoom]]:
    corridor = _snap(_uniform(rng, p.hallway_width_m))
    double = bool(rng.random() < 0.8)
    depths = [_snap(_uniform(rng, (3.5, 6.5))) for _ in range(2 if double else 1)]
    height = sum(depths) + corridor
    area = _uniform(rng, p.area_m2)
    width = _snap(float(np.clip(area / height, 12.0, 45.0)))
    rooms: list[PlanRoom] = []
    x_lo, x_hi = 0.0, width
    if rng.random() < 0.35:  # lobby across the whole depth at one end
        lobby = _snap(_uniform(rng, (4.0, 8.0)))
        if rng.random() < 0.5:
            rooms.append(PlanRoom(Rect(0, 0, lobby, height), room_type="lobby"))
            x_lo = lobby
        else:
            rooms.append(PlanRoom(Rect(width - lobby, 0, width, height), room_type="lobby"))
            x_hi = width - lobby
    spans = [(x_lo, x_hi)]
    if x_hi - x_lo > 22.0 and rng.random() < 0.6:
        cross = _snap(_uniform(rng, (1.6, 2.4)))
        at = _snap(x_lo + (x_hi - x_lo) * _uniform(rng, (0.3, 0.7)))
        rooms.append(PlanRoom(Rect(at, 0, at + cross, height), role="corridor"))
        spans = [(x_lo, at), (at + cross, x_hi)]
    # Band y-ranges: below the corridor, the corridor, above it (single-loaded: none above).
    bands = [(0.0, depths[0])]
    spine = (depths[0], depths[0] + corridor)
    if double:
        bands.append((spine[1], height))
    for lo, hi in spans:
        rooms.append(PlanRoom(Rect(lo, spine[0], hi, spine[1]), role="corridor"))
        for y0, y1 in bands:
            x = lo
            while x < hi - 1e-6:
                kind = rng.random()
                w = _uniform(rng, (2.6, 4.6)) if kind < 0.65 else (
                    _uniform(rng, (5.0, 9.0)) if kind < 0.9 else _uniform(rng, (9.0, 16.0)))
                w = _snap(w)
                if hi - (x + w) < 2.6:
                    w = hi - x
                room = Rect(x, y0, x + w, y1)
                if y1 - y0 > 5.5 and w <= 5.0 and rng.random() < 0.25:
                    front = _snap(_uniform(rng, (2.6, y1 - y0 - 2.4)))
                    if y0 == 0.0:  # the corridor is above this band
                        rooms += [PlanRoom(Rect(x, y1 - front, x + w, y1)),
                                  PlanRoom(Rect(x, y0, x + w, y1 - front))]
                    else:
                        rooms += [PlanRoom(Rect(x, y0, x + w, y0 + front)),
                                  PlanRoom(Rect(x, y0 + front, x + w, y1))]
                else:
                    rooms.append(PlanRoom(room))
                x += w
    shape = "rect"
    if rng.random() < p.shape_probs["L"]:
        # Leave out the rooms at one end of one band: an L-shaped building.
        band = bands[int(rng.integers(len(bands)))]
        end_right = bool(rng.random() < 0.5)
        cut = _uniform(rng, (4.0, 0.35 * width))
        edge = width - cut if end_right else cut
        drop = [k for k, r in enumerate(rooms) if r.role == "room" and r.room_type == ""
                and r.rect.y0 >= band[0] - 1e-6 and r.rect.y1 <= band[1] + 1e-6
                and (r.rect.x0 >= edge - 1e-6 if end_right else r.rect.x1 <= edge + 1e-6)]
        if drop and len(drop) < sum(r.role == "room" for r in rooms) - 2:
            rooms = [r for k, r in enumerate(rooms) if k not in set(drop)]
            shape = "L"
    return shape, width, height, rooms


# ------------------------------------------------------------------ room types
def _adjacency(rooms: list[PlanRoom], min_len: float
               ) -> dict[tuple[int, int], list[tuple[str, float, float, float]]]:
    """Shared walls of at least ``min_len`` between plan rectangles, per pair (i < j)."""
    pairs: dict[tuple[int, int], list[tuple[str, float, float, float]]] = {}
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            seg = _shared(rooms[i].rect, rooms[j].rect)
            if seg is not None and seg[3] - seg[2] >= min_len:
                pairs.setdefault((i, j), []).append(seg)
    return pairs


def _assign_types(kind: str, rooms: list[PlanRoom], adjacency, rng: np.random.Generator,
                  p: KindParams) -> list[tuple[int, int, str]]:
    """Give every rectangle a room type; return the open-plan merges ``(i, j, style)``."""
    merges: list[tuple[int, int, str]] = []
    neighbours: dict[int, set[int]] = {k: set() for k in range(len(rooms))}
    for i, j in adjacency:
        neighbours[i].add(j)
        neighbours[j].add(i)
    for room in rooms:
        if room.role == "corridor":
            room.room_type = "corridor" if kind == "office" else "hallway"
    # Annexes join the neighbouring room they share the longest wall with.
    for k, room in enumerate(rooms):
        if room.role != "annex":
            continue
        best, best_len = -1, 0.0
        for n in neighbours[k]:
            if rooms[n].role != "room":
                continue
            length = max(s[3] - s[2] for s in adjacency[(min(k, n), max(k, n))])
            if length > best_len:
                best, best_len = n, length
        if best < 0:  # no room beside it: the hallway runs on to the end
            room.role = "corridor"
            room.room_type = "corridor" if kind == "office" else "hallway"
            continue
        merges.append((k, best, "full"))
    plain = [k for k, r in enumerate(rooms) if r.role == "room" and r.room_type == ""]
    if kind == "office":
        for k in plain:
            area = rooms[k].rect.area
            u = rng.random()
            if area < 6.0:
                rooms[k].room_type = "kitchenette" if u < 0.3 else "storage"
            elif area < 20.0:
                rooms[k].room_type = "office"
            elif area < 45.0:
                rooms[k].room_type = "meeting" if u < 0.4 else "open_office"
            else:
                rooms[k].room_type = "open_office"
        for k, room in enumerate(rooms):
            if room.room_type == "lobby":
                corridors = [n for n in neighbours[k] if rooms[n].role == "corridor"]
                if corridors and rng.random() < 0.7:
                    merges.append((k, corridors[0], "full"))
        for (i, j) in adjacency:
            if rooms[i].role == rooms[j].role == "corridor":
                merges.append((i, j, "full"))
            elif (rooms[i].room_type == rooms[j].room_type == "office"
                  and rng.random() < 0.08):
                merges.append((i, j, "arch" if rng.random() < 0.5 else "full"))
            elif ({rooms[i].room_type, rooms[j].room_type} == {"corridor", "open_office"}
                  and rng.random() < 0.2):
                merges.append((i, j, "arch"))  # a wide opening onto the corridor
        return merges
    # Residential: living = the largest room; the kitchen next to it; bathrooms smallest.
    by_area = sorted(plain, key=lambda k: -rooms[k].rect.area)
    if not by_area:
        return merges
    living = by_area[0]
    rooms[living].room_type = "living"
    candidates = [n for n in neighbours[living] if n in plain and n != living
                  and 5.0 <= rooms[n].rect.area <= 18.0]
    rest = by_area[1:]
    if candidates:
        kitchen = min(candidates, key=lambda n: abs(rooms[n].rect.area - 10.0))
    elif rest:
        kitchen = min(rest, key=lambda n: abs(rooms[n].rect.area - 10.0))
    else:
        kitchen = -1
    if kitchen >= 0:
        rooms[kitchen].room_type = "kitchen"
        if kitchen in neighbours[living] and rng.random() < p.open_kitchen_prob:
            merges.append((living, kitchen, "full" if rng.random() < 0.6 else "arch"))
    remaining = [k for k in reversed(by_area) if rooms[k].room_type == ""]
    n_bath = 1 if kind == "apartment" else int(rng.integers(1, 3))
    if kind == "apartment" and len(remaining) >= 4 and rng.random() < 0.4:
        n_bath = 2
    for k in remaining:
        if n_bath > 0 and rooms[k].rect.area < 9.0:
            rooms[k].room_type = "bathroom"
            n_bath -= 1
        elif rooms[k].rect.area < SMALL_ROOM_M2:
            rooms[k].room_type = "storage" if rooms[k].rect.area < 4.0 or \
                rng.random() < 0.5 else "bathroom"
    bedrooms = [k for k in by_area if rooms[k].room_type == ""]
    study = False
    for rank, k in enumerate(bedrooms):
        rooms[k].room_type = "bedroom"
        if rank >= 2 and not study and rng.random() < 0.5:
            rooms[k].room_type = "study"
            study = True
        if (kind == "house" and rank == len(bedrooms) - 1 and len(bedrooms) > 2
                and living in neighbours[k] and rng.random() < 0.5):
            rooms[k].room_type = "dining"
            merges.append((living, k, "arch" if rng.random() < 0.5 else "full"))
    for k, best, _ in merges:
        if rooms[k].role == "annex":
            rooms[k].room_type = rooms[best].room_type
    return merges


# ----------------------------------------------------------------------- doors
def _door_width(rng: np.random.Generator, types: tuple[str, str], bounds: tuple[float, float]
                ) -> float:
    small = {"bathroom", "storage"} & set(types)
    if small:
        width = _uniform(rng, (0.7, 0.8))
    elif rng.random() < 0.12:
        width = _uniform(rng, (1.0, 1.2))
    else:
        width = _uniform(rng, (0.78, 0.95))
    return float(np.clip(width, bounds[0], bounds[1]))


def _place_door(rng: np.random.Generator, seg: tuple[str, float, float, float], width: float,
                end_margin: float, rooms: tuple[int, int]) -> WallGap | None:
    axis, line, lo, hi = seg
    room_for = hi - lo - 2 * end_margin
    if room_for < width:
        return None
    if rng.random() < 0.5:  # doors often sit close to a wall corner
        slack = min(room_for - width, _uniform(rng, (0.0, 0.4)))
        start = lo + end_margin + slack if rng.random() < 0.5 else hi - end_margin - slack - width
    else:
        start = lo + end_margin + _uniform(rng, (0.0, room_for - width))
    return WallGap(axis=axis, line=line, lo=start, hi=start + width, rooms=rooms)


def _connect(rooms: list[PlanRoom], groups: list[int], n_groups: int, adjacency,
             rng: np.random.Generator, config: ProceduralConfig, p: KindParams,
             t_int: float) -> tuple[list[WallGap], list[int]]:
    """Doors forming a random spanning tree over merged rooms plus a few extra doors.

    Returns the doors and the merged rooms left unreached (normally none)."""
    end_margin = t_int / 2 + 0.1
    min_len = config.door_width_m[0] + 2 * end_margin
    group_type = [""] * n_groups
    for room in rooms:
        if room.role == "corridor" or not group_type[room.group]:
            group_type[room.group] = room.room_type
    edges: dict[tuple[int, int], list[tuple[str, float, float, float]]] = {}
    for (i, j), segs in adjacency.items():
        gi, gj = groups[i], groups[j]
        if gi == gj:
            continue
        usable = [s for s in segs if s[3] - s[2] >= min_len]
        if usable:
            edges.setdefault((min(gi, gj), max(gi, gj)), []).extend(usable)
    weighted = []
    for (gi, gj) in edges:
        types = {group_type[gi], group_type[gj]}
        weight = rng.random()
        if types & {"corridor", "hallway", "lobby"}:
            weight *= 0.25
        if "living" in types:
            weight *= 0.6
        if {"bathroom", "kitchen"} <= types or {"bathroom", "living"} <= types:
            weight += 1.0
        if types <= {"bathroom", "storage", "bedroom"} and len(types) > 1:
            weight += 0.5
        weighted.append((weight, gi, gj))
    weighted.sort()
    uf = _UnionFind(n_groups)
    doors: list[WallGap] = []
    for _, gi, gj in weighted:
        tree = uf.find(gi) != uf.find(gj)
        extra = (not tree and rng.random() < p.extra_door_prob
                 and not ({group_type[gi], group_type[gj]} & {"bathroom", "storage"}))
        if not (tree or extra):
            continue
        segs = sorted(edges[(gi, gj)], key=lambda s: -(s[3] - s[2]))
        seg = segs[0] if rng.random() < 0.7 else segs[int(rng.integers(len(segs)))]
        width = _door_width(rng, (group_type[gi], group_type[gj]), config.door_width_m)
        door = _place_door(rng, seg, width, end_margin, (gi, gj))
        if door is None:  # narrower door that fits the segment
            width = max(config.door_width_m[0], seg[3] - seg[2] - 2 * end_margin - 1e-6)
            door = _place_door(rng, seg, width, end_margin, (gi, gj))
        if door is None:
            continue
        doors.append(door)
        uf.union(gi, gj)
        small = {group_type[gi], group_type[gj]} & {"bathroom", "storage"}
        if not small and rng.random() < p.second_door_prob:
            # A second door on the same wall, at least 1 m from the first.
            axis, line, lo, hi = seg
            parts = [(axis, line, lo, door.lo - 1.0 + end_margin),
                     (axis, line, door.hi + 1.0 - end_margin, hi)]
            part = max(parts, key=lambda q: q[3] - q[2])
            second = _place_door(rng, part, _door_width(rng, ("", ""), config.door_width_m),
                                 end_margin, (gi, gj))
            if second is not None:
                doors.append(second)
    root = uf.find(0)
    unreached = [g for g in range(n_groups) if uf.find(g) != root]
    return doors, unreached


def _openings(rooms: list[PlanRoom], adjacency, merges: list[tuple[int, int, str]],
              rng: np.random.Generator, t_int: float, groups: list[int]) -> list[WallGap]:
    """Open-plan openings of merged rectangles: the whole shared wall or an archway."""
    end_margin = t_int / 2 + 0.1
    gaps = []
    for i, j, style in merges:
        key = (min(i, j), max(i, j))
        for seg in adjacency.get(key, []):
            axis, line, lo, hi = seg
            g = (groups[i], groups[j])
            if style == "arch" and hi - lo - 2 * end_margin >= 1.4:
                width = min(hi - lo - 2 * end_margin, _uniform(rng, (1.4, 3.0)))
                start = lo + end_margin + _uniform(rng, (0.0, hi - lo - 2 * end_margin - width))
                gaps.append(WallGap(axis, line, start, start + width, g))
            elif hi - lo > 2 * t_int:
                gaps.append(WallGap(axis, line, lo + t_int / 2, hi - t_int / 2, g))
    return gaps


# ------------------------------------------------------------------- the plan
@dataclass
class _Plan:
    kind: str
    footprint: str
    width: float
    height: float
    rooms: list[PlanRoom]
    n_groups: int
    doors: list[WallGap]
    openings: list[WallGap]
    unreached: list[int]
    t_int: float
    t_ext: float


def _make_plan(rng: np.random.Generator, kind: str, config: ProceduralConfig,
               t_int: float, t_ext: float) -> _Plan:
    p = KIND_PARAMS[kind]
    if kind == "office":
        shape, width, height, rooms = _office_plan(rng, p)
    else:
        shape, width, height, rooms = _residential_plan(rng, p)
    adjacency = _adjacency(rooms, min_len=0.3)
    merges = _assign_types(kind, rooms, adjacency, rng, p)
    uf = _UnionFind(len(rooms))
    for i, j, _ in merges:
        uf.union(i, j)
    roots = sorted({uf.find(k) for k in range(len(rooms))})
    index = {r: g for g, r in enumerate(roots)}
    groups = [index[uf.find(k)] for k in range(len(rooms))]
    for room, g in zip(rooms, groups, strict=True):
        room.group = g
    openings = _openings(rooms, adjacency, merges, rng, t_int, groups)
    doors, unreached = _connect(rooms, groups, len(roots), adjacency, rng, config, p, t_int)
    return _Plan(kind=kind, footprint=shape, width=width, height=height, rooms=rooms,
                 n_groups=len(roots), doors=doors, openings=openings, unreached=unreached,
                 t_int=t_int, t_ext=t_ext)


# --------------------------------------------------------------------- raster
class _Grid:
    """Bottom-up raster geometry: cell ``(j, i)`` centre at
    ``(ox + (i + 0.5) res, oy + (j + 0.5) res)``."""

    def __init__(self, origin: tuple[float, float], shape: tuple[int, int], res: float):
        self.ox, self.oy = origin
        self.rows, self.cols = shape
        self.res = res

    def span(self, lo: float, hi: float, axis: str) -> tuple[int, int]:
        """Cells whose centres lie in ``[lo, hi)`` along ``x`` (columns) or ``y`` (rows)."""
        o, n = (self.ox, self.cols) if axis == "x" else (self.oy, self.rows)
        k0 = int(np.ceil((lo - o) / self.res - 0.5 - 1e-9))
        k1 = int(np.ceil((hi - o) / self.res - 0.5 - 1e-9))
        return max(0, min(n, k0)), max(0, min(n, k1))

    def box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        j0, j1 = self.span(y0, y1, "y")
        i0, i1 = self.span(x0, x1, "x")
        return slice(j0, j1), slice(i0, i1)

    def cell_box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[int, int, int, int]:
        j0, j1 = self.span(y0, y1, "y")
        i0, i1 = self.span(x0, x1, "x")
        return (j0, i0, j1, i1)

    def centres(self, sl: tuple[slice, slice]) -> tuple[np.ndarray, np.ndarray]:
        """World x ``(1, w)`` and y ``(h, 1)`` of the cell centres of a box."""
        js = np.arange(sl[0].start, sl[0].stop)
        is_ = np.arange(sl[1].start, sl[1].stop)
        return (self.ox + (is_ + 0.5) * self.res)[None, :], \
            (self.oy + (js + 0.5) * self.res)[:, None]


def _cut_corners(plan: _Plan, grid: _Grid, inside, wall, valid, room_id,
                 rng: np.random.Generator, p: KindParams) -> list[tuple[str, str, float]]:
    """Cut convex building corners with a diagonal or a rounded exterior wall."""
    cuts = []
    corners = {"SW": (0.0, 0.0, 1, 1), "SE": (plan.width, 0.0, -1, 1),
               "NW": (0.0, plan.height, 1, -1), "NE": (plan.width, plan.height, -1, -1)}
    t_int = plan.t_int
    outer = plan.t_ext - t_int / 2
    for name, (cx, cy, sx, sy) in corners.items():
        if rng.random() >= p.corner_cut_prob:
            continue
        owner = [r for r in plan.rooms
                 if abs((r.rect.x0 if sx > 0 else r.rect.x1) - cx) < 1e-6
                 and abs((r.rect.y0 if sy > 0 else r.rect.y1) - cy) < 1e-6]
        if not owner:
            continue
        rect = owner[0].rect
        largest = min(4.0, 0.6 * min(rect.width, rect.height))
        size = _snap(_uniform(rng, (1.0, largest)))
        if size < 1.0 or size > largest + 1e-9:
            continue
        style = "diagonal" if rng.random() < 0.65 else "round"
        reach = size + t_int + 0.05
        x_lo, x_hi = sorted((cx - sx * (outer + grid.res), cx + sx * reach))
        y_lo, y_hi = sorted((cy - sy * (outer + grid.res), cy + sy * reach))
        sl = grid.box(x_lo, y_lo, x_hi, y_hi)
        xs, ys = grid.centres(sl)
        u, v = sx * (xs - cx), sy * (ys - cy)  # inward distances from the corner
        if style == "diagonal":
            outward = (size - (u + v)) / np.sqrt(2.0)
        else:
            du, dv = np.minimum(u - size, 0.0), np.minimum(v - size, 0.0)
            outward = np.where((u < size) & (v < size), np.hypot(du, dv) - size, -np.inf)
        beyond = outward > outer
        band = (outward >= -t_int / 2) & ~beyond
        inside[sl] &= ~(beyond | band)
        valid[sl] &= ~beyond
        wall[sl] = (wall[sl] | band) & ~beyond
        room_id[sl] = np.where(beyond | band, 0, room_id[sl])
        cuts.append((name, style, round(size, 3)))
    return cuts


def _notch_rooms(plan: _Plan, grid: _Grid, wall, room_id, keepout, rng: np.random.Generator,
                 p: KindParams) -> list[tuple[str, float, float, float, float]]:
    """Wall blocks (shafts) and diagonal walls in room corners, clear of door zones."""
    notches = []
    half = plan.t_int / 2
    eligible = {"living", "bedroom", "office", "meeting", "open_office", "lobby", "kitchen",
                "study", "dining"}
    for room in plan.rooms:
        rect = room.rect
        if room.room_type not in eligible or rng.random() >= p.notch_prob:
            continue
        if min(rect.width, rect.height) < 2.8:
            continue
        a = _snap(_uniform(rng, (0.4, min(1.5, 0.35 * rect.width))))
        b = _snap(_uniform(rng, (0.4, min(1.5, 0.35 * rect.height))))
        if min(a, b) < 0.4:
            continue
        east, north = bool(rng.random() < 0.5), bool(rng.random() < 0.5)
        # Inner corner of the room (wall faces) and the notch box.
        cx = rect.x1 - half if east else rect.x0 + half
        cy = rect.y1 - half if north else rect.y0 + half
        x0, x1 = (cx - a, cx) if east else (cx, cx + a)
        y0, y1 = (cy - b, cy) if north else (cy, cy + b)
        sl = grid.box(x0, y0, x1, y1)
        if sl[0].stop <= sl[0].start or sl[1].stop <= sl[1].start:
            continue
        label = room.group + 1
        if keepout[sl].any() or not (room_id[sl] == label).all():
            continue
        # The corner must be a real one: wall right behind both sides of the notch.
        j0, j1, i0, i1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
        behind_x = wall[j0:j1, i1:i1 + 2] if east else wall[j0:j1, max(0, i0 - 2):i0]
        behind_y = wall[j1:j1 + 2, i0:i1] if north else wall[max(0, j0 - 2):j0, i0:i1]
        if not (behind_x.all() and behind_y.all()):
            continue
        if rng.random() < 0.4:
            xs, ys = grid.centres(sl)
            u, v = np.abs(xs - cx), np.abs(ys - cy)
            solid = u / a + v / b <= 1.0
            style = "diagonal"
        else:
            solid = np.ones((j1 - j0, i1 - i0), dtype=bool)
            style = "block"
        wall[sl] |= solid
        room_id[sl] = np.where(solid, 0, room_id[sl])
        notches.append((style, round(x0, 3), round(y0, 3), round(x1, 3), round(y1, 3)))
    return notches


def _rasterise(plan: _Plan, res: float, margin: float):
    t_int, t_ext = plan.t_int, plan.t_ext
    pad = np.ceil((t_ext + margin) / res) * res
    origin = (-pad, -pad)
    shape = (int(np.ceil((plan.height + 2 * pad) / res - 1e-9)),
             int(np.ceil((plan.width + 2 * pad) / res - 1e-9)))
    grid = _Grid(origin, shape, res)
    inside = np.zeros(shape, dtype=bool)
    valid = np.zeros(shape, dtype=bool)
    wall = np.zeros(shape, dtype=bool)
    room_id = np.zeros(shape, dtype=np.int16)
    keepout = np.zeros(shape, dtype=bool)
    half = t_int / 2
    outer = t_ext - half  # the exterior wall: half an interior band inside, the rest outside
    for room in plan.rooms:
        r = room.rect
        sl = grid.box(r.x0, r.y0, r.x1, r.y1)
        inside[sl] = True
        room_id[sl] = room.group + 1
        valid[grid.box(r.x0 - outer, r.y0 - outer, r.x1 + outer, r.y1 + outer)] = True
        for band in ((r.x0 - half, r.y0 - half, r.x1 + half, r.y0 + half),
                     (r.x0 - half, r.y1 - half, r.x1 + half, r.y1 + half),
                     (r.x0 - half, r.y0 - half, r.x0 + half, r.y1 + half),
                     (r.x1 - half, r.y0 - half, r.x1 + half, r.y1 + half)):
            wall[grid.box(*band)] = True
    wall |= valid & ~inside
    return grid, inside, valid, wall, room_id, keepout


def _cut_gap(gap: WallGap, grid: _Grid, inside, wall, room_id, label: int, t_int: float
             ) -> None:
    """Clear the wall band across a doorway (``label`` 0) or an opening (its room)."""
    reach = t_int / 2 + grid.res
    if gap.axis == "x":
        sl = grid.box(gap.lo, gap.line - reach, gap.hi, gap.line + reach)
    else:
        sl = grid.box(gap.line - reach, gap.lo, gap.line + reach, gap.hi)
    was_wall = wall[sl] & inside[sl]
    wall[sl] &= ~was_wall
    room_id[sl] = np.where(was_wall, label, room_id[sl])


def _mark_keepout(gap: WallGap, grid: _Grid, keepout, depth: float, extra: float,
                  t_int: float) -> None:
    across = t_int / 2 + depth
    if gap.axis == "x":
        keepout[grid.box(gap.lo - extra, gap.line - across, gap.hi + extra,
                         gap.line + across)] = True
    else:
        keepout[grid.box(gap.line - across, gap.lo - extra, gap.line + across,
                         gap.hi + extra)] = True


def _room_boxes(plan: _Plan, grid: _Grid) -> dict[int, list[tuple[int, int, int, int]]]:
    """Interior cell boxes (inside the wall faces) of the rectangles, per merged room."""
    half = plan.t_int / 2
    boxes: dict[int, list[tuple[int, int, int, int]]] = {}
    for room in plan.rooms:
        r = room.rect
        boxes.setdefault(room.group, []).append(
            grid.cell_box(r.x0 + half, r.y0 + half, r.x1 - half, r.y1 - half))
    return boxes


def _group_types(plan: _Plan) -> list[list[str]]:
    types: list[set[str]] = [set() for _ in range(plan.n_groups)]
    for room in plan.rooms:
        types[room.group].add(room.room_type)
    return [sorted(t) for t in types]


def _non_rectangular(plan: _Plan, cuts, notches) -> list[int]:
    """Merged rooms whose floor is not a rectangle (before furniture)."""
    result = set()
    by_group: dict[int, list[Rect]] = {}
    for room in plan.rooms:
        by_group.setdefault(room.group, []).append(room.rect)
    for g, rects in by_group.items():
        x0, y0 = min(r.x0 for r in rects), min(r.y0 for r in rects)
        x1, y1 = max(r.x1 for r in rects), max(r.y1 for r in rects)
        if sum(r.area for r in rects) < (x1 - x0) * (y1 - y0) - 1e-6:
            result.add(g)
    for _, x0, y0, x1, y1 in notches:
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        for room in plan.rooms:
            r = room.rect
            if r.x0 <= cx <= r.x1 and r.y0 <= cy <= r.y1:
                result.add(room.group)
                break
    corner_points = {"SW": (0.0, 0.0), "SE": (plan.width, 0.0), "NW": (0.0, plan.height),
                     "NE": (plan.width, plan.height)}
    for name, _, _ in cuts:
        cx, cy = corner_points[name]
        for room in plan.rooms:
            r = room.rect
            if r.x0 - 1e-6 <= cx <= r.x1 + 1e-6 and r.y0 - 1e-6 <= cy <= r.y1 + 1e-6:
                result.add(room.group)
    return sorted(result)


# ------------------------------------------------------------------- generator
def generate_scene_with_layout(index: int, seed: int,
                               config: ProceduralConfig = ProceduralConfig()
                               ) -> tuple[BEVScene, ProceduralLayout]:
    """Generate scene ``index`` of the procedural set with ``seed``, and its plan.

    Returns:
        The :class:`BEVScene` (``floor``, ``height``, ``valid`` at ``config.resolution_m``)
        and the :class:`ProceduralLayout` it was rasterised from (plan metres).
    """
    layout_seq, furniture_seq = np.random.SeedSequence([seed, index]).spawn(2)
    rng = np.random.default_rng(layout_seq)
    furniture_rng = np.random.default_rng(furniture_seq)
    res = float(config.resolution_m)
    kind = KINDS[int(rng.choice(len(KINDS), p=np.asarray(config.kind_weights) /
                                np.sum(config.kind_weights)))]
    two_cells = 2 * res
    t_int = max(two_cells, round(_uniform(rng, config.interior_wall_m) / two_cells) * two_cells)
    t_ext = max(t_int / 2 + res, round(_uniform(rng, config.exterior_wall_m) / res) * res)
    empty = bool(furniture_rng.random() < config.empty_prob) or not config.furnish
    level = 0.0 if empty else _uniform(furniture_rng, config.furnish_level)
    chair_style = "legs" if furniture_rng.random() < 0.3 else "solid"

    for attempt in range(MAX_ATTEMPTS):
        plan = _make_plan(rng, kind, config, t_int, t_ext)
        if plan.unreached and attempt < MAX_ATTEMPTS - 1:
            continue
        result = _build(plan, grid_res=res, config=config, rng=rng,
                        furniture_rng=furniture_rng, level=level, chair_style=chair_style,
                        last=attempt == MAX_ATTEMPTS - 1)
        if result is not None:
            break
    assert result is not None  # the last attempt always returns
    scene_layers, layout, grid = result
    layout.attempts = attempt + 1
    floor_bu, height_bu, valid_bu = scene_layers
    scene_id = f"proc_{seed}_{index:06d}"
    extra: dict[str, Any] = {
        "kind": kind,
        "footprint": layout.footprint,
        "rooms": layout.n_groups,
        "doors": len(layout.doors),
        "openings": len(layout.openings),
        "furniture": len(layout.furniture),
        "non_rectangular_rooms": len(layout.non_rectangular),
        "corner_cuts": len(layout.corner_cuts),
        "interior_wall_m": round(layout.interior_wall_m, 4),
        "exterior_wall_m": round(layout.exterior_wall_m, 4),
        "furnish_level": round(layout.furnish_level, 3),
        "door_segments": [[round(float(v), 4) for v in d.segment()] for d in layout.doors],
    }
    scene = BEVScene(
        floor=np.ascontiguousarray(floor_bu[::-1]),
        height=np.ascontiguousarray(height_bu[::-1]),
        valid=np.ascontiguousarray(valid_bu[::-1]),
        resolution_m=res,
        origin_m=(float(grid.ox), float(grid.oy)),
        metadata=SceneMetadata(source=SOURCE_NAME, scene_id=scene_id, extra=extra),
    )
    return scene, layout


def generate_scene(index: int, seed: int, config: ProceduralConfig = ProceduralConfig()
                   ) -> BEVScene:
    """Generate scene ``index`` of the procedural set with ``seed`` (see the module doc).

    Returns:
        A :class:`BEVScene` with source ``Procedural``, id ``proc_<seed>_<index:06d>`` and
        ``metadata.extra`` holding the kind, counts of rooms, doors, openings and furniture,
        the wall thicknesses and the door segments (``[x0, y0, x1, y1]`` on the wall centre
        line, world metres).
    """
    return generate_scene_with_layout(index, seed, config)[0]


def _build(plan: _Plan, grid_res: float, config: ProceduralConfig, rng: np.random.Generator,
           furniture_rng: np.random.Generator, level: float, chair_style: str, last: bool):
    p = KIND_PARAMS[plan.kind]
    grid, inside, valid, wall, room_id, keepout = _rasterise(plan, grid_res, config.margin_m)
    cuts = _cut_corners(plan, grid, inside, wall, valid, room_id, rng, p)
    for gap in plan.openings:
        _cut_gap(gap, grid, inside, wall, room_id, gap.rooms[0] + 1, plan.t_int)
        _mark_keepout(gap, grid, keepout, depth=0.6, extra=0.0, t_int=plan.t_int)
    for door in plan.doors:
        _cut_gap(door, grid, inside, wall, room_id, 0, plan.t_int)
        _mark_keepout(door, grid, keepout, depth=1.0, extra=0.1, t_int=plan.t_int)
    room_id[wall | ~inside] = 0
    notches = _notch_rooms(plan, grid, wall, room_id, keepout, rng, p)
    walled_up = 0
    if plan.unreached:  # last attempt only: fill the rooms no door reaches
        for g in plan.unreached:
            wall |= room_id == g + 1
        walled_up = len(plan.unreached)
    floor = inside & ~wall & valid
    room_id[~floor] = 0
    height = np.where(wall & valid, np.float32(FULL_HEIGHT_M), np.float32(0)).astype(np.float32)
    raster = PlanRaster(floor=floor, height=height, room=room_id, keepout=keepout,
                        reserved=np.zeros_like(floor), clearance=np.zeros_like(floor),
                        resolution_m=grid_res, origin_m=(grid.ox, grid.oy))
    furniture: list[FurnitureItem] = []
    if level > 0:
        boxes = _room_boxes(plan, grid)
        # Offices: structural columns in room corners, for the whole building or none.
        columns = plan.kind == "office" and furniture_rng.random() < 0.4
        for g in range(plan.n_groups):
            if g in plan.unreached:
                continue
            members = [room for room in plan.rooms if room.group == g]
            types = sorted({room.room_type for room in members})
            inner = {m.room_type: [] for m in members}
            for m in members:
                inner[m.room_type].append(grid.cell_box(
                    m.rect.x0 + plan.t_int / 2, m.rect.y0 + plan.t_int / 2,
                    m.rect.x1 - plan.t_int / 2, m.rect.y1 - plan.t_int / 2))
            big = inner.get("open_office", []) + inner.get("lobby", [])
            if big and furniture_rng.random() < 0.6:
                furniture += place_pillars(raster, g, big, furniture_rng, mode="grid",
                                           spacing_m=_uniform(furniture_rng, (4.0, 7.0)))
            if columns and "corridor" not in types and "hallway" not in types:
                furniture += place_pillars(raster, g, boxes[g], furniture_rng, mode="corners",
                                           spacing_m=0.0)
            for room_type in types:
                part = [b for b in inner[room_type] if b[2] > b[0] and b[3] > b[1]]
                if not part:
                    continue
                furnisher = RoomFurnisher(raster, g, part, furniture_rng, chair_style,
                                          room_boxes=boxes[g])
                furniture += furnish_room(furnisher, room_type, level)
    # Final guarantee: one 4-connected floor component (pockets are filled).
    pieces, n = ndimage.label(raster.floor)
    if n > 1:
        sizes = np.bincount(pieces.ravel())
        sizes[0] = 0
        main = int(sizes.argmax())
        others = (pieces > 0) & (pieces != main)
        if sizes[np.unique(pieces[others])].max() * grid_res**2 > MAX_POCKET_M2 and not last:
            return None
        raster.floor[others] = False
        raster.height[others] = FULL_HEIGHT_M
    layout = ProceduralLayout(
        kind=plan.kind, footprint=plan.footprint, rooms=plan.rooms,
        group_types=_group_types(plan), doors=plan.doors, openings=plan.openings,
        corner_cuts=cuts, notches=notches, furniture=furniture, interior_wall_m=plan.t_int,
        exterior_wall_m=plan.t_ext, furnish_level=level, walled_up=walled_up,
        non_rectangular=_non_rectangular(plan, cuts, notches))
    return (raster.floor, raster.height, valid), layout, grid
