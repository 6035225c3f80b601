"""Plan types and geometry helpers of the procedural generator.

A plan is a set of axis-aligned rectangles in plan metres (the world frame: x right,
y up; the building's bounding box is ``[0, width_m] x [0, height_m]``) whose boundaries
are wall centre lines. Rectangles are grouped into merged rooms (open plan); doors and
openings are gaps in the walls between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flatlands.scenes.procedural_params import Range

SNAP_M: float = 0.1
"""Plan coordinates (room rectangles) are multiples of this, metres."""

EPS_M: float = 1e-6
"""Plan coordinates closer than this (metres) lie on the same line."""

ROUNDING_EPS: float = 1e-9
"""Tolerance against floating-point rounding of exact values (cell counts, metres)."""


def snap(value_m: float) -> float:
    """``value_m`` rounded to a multiple of :data:`SNAP_M`."""
    return round(value_m / SNAP_M) * SNAP_M


def uniform(rng: np.random.Generator, bounds: Range) -> float:
    """A uniform draw in ``bounds`` (one ``rng.random()``); an empty range gives low."""
    low, high = bounds
    return float(low + max(0.0, high - low) * rng.random())


def coin(rng: np.random.Generator) -> bool:
    """A fair coin (one ``rng.random()``), for choices between two mirror images."""
    return bool(rng.random() < 0.5)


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


class SharedWall(NamedTuple):
    """The wall two rectangles share.

    Attributes:
        axis: ``x`` for a wall along x (at ``y = line``), ``y`` for a wall along y.
        line: the wall's centre line coordinate, metres.
        lo, hi: its extent along the wall, metres.
    """

    axis: str
    line: float
    lo: float
    hi: float

    @property
    def length(self) -> float:
        return self.hi - self.lo


def shared_wall(a: Rect, b: Rect, eps: float = EPS_M) -> SharedWall | None:
    """The boundary two rectangles share (longer than ``eps``), or None."""
    for line_a, line_b in ((a.x1, b.x0), (a.x0, b.x1)):
        if abs(line_a - line_b) < eps:
            lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
            if hi - lo > eps:
                return SharedWall("y", line_a, lo, hi)
    for line_a, line_b in ((a.y1, b.y0), (a.y0, b.y1)):
        if abs(line_a - line_b) < eps:
            lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
            if hi - lo > eps:
                return SharedWall("x", line_a, lo, hi)
    return None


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


class Merge(NamedTuple):
    """Two plan rectangles merged into one room (open plan).

    Attributes:
        room_a, room_b: rectangle indices (``room_a`` is the annex of an annex merge).
        style: ``full`` (no wall left) or ``arch`` (an archway in the shared wall).
    """

    room_a: int
    room_b: int
    style: str


class CornerCut(NamedTuple):
    """A building corner cut by a diagonal or rounded exterior wall.

    Attributes:
        corner: ``SW``, ``SE``, ``NW`` or ``NE`` of the bounding box.
        style: ``diagonal`` or ``round``.
        size_m: legs of the diagonal or radius of the rounding, metres (rounded to 1 mm).
    """

    corner: str
    style: str
    size_m: float


class Notch(NamedTuple):
    """A wall block (shaft) or a diagonal wall in a room corner.

    Attributes:
        style: ``block`` or ``diagonal``.
        x0, y0, x1, y1: its bounding box, world metres (rounded to 1 mm).
    """

    style: str
    x0: float
    y0: float
    x1: float
    y1: float


class Outline(NamedTuple):
    """A building's rectangles before room types, doors and merges.

    Attributes:
        footprint: ``rect``, ``L``, ``T`` or ``U``.
        width_m, height_m: the bounding box ``[0, width_m] x [0, height_m]``, metres.
        rooms: the plan rectangles.
    """

    footprint: str
    width_m: float
    height_m: float
    rooms: list[PlanRoom]


@dataclass
class Plan:
    """A whole plan, ready to rasterise.

    Attributes:
        kind: ``apartment``, ``office`` or ``house``.
        footprint: ``rect``, ``L``, ``T`` or ``U``.
        width_m, height_m: the bounding box ``[0, width_m] x [0, height_m]``, metres.
        rooms: the plan rectangles (``group`` set).
        n_groups: number of merged rooms.
        doors: doorways between merged rooms.
        openings: open-plan openings inside merged rooms.
        unreached: merged rooms no door reaches (normally none).
        interior_wall_m: interior wall thickness, metres.
        exterior_wall_m: total exterior wall thickness, metres.
    """

    kind: str
    footprint: str
    width_m: float
    height_m: float
    rooms: list[PlanRoom]
    n_groups: int
    doors: list[WallGap]
    openings: list[WallGap]
    unreached: list[int]
    interior_wall_m: float
    exterior_wall_m: float


class UnionFind:
    """Disjoint sets over ``0..n-1``; the root of a set is its smallest member."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> None:
        root_a, root_b = self.find(a), self.find(b)
        if root_a != root_b:
            self.parent[max(root_a, root_b)] = min(root_a, root_b)
