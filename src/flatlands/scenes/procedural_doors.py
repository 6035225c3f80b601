"""Doors and open-plan openings: the gaps in the walls of a plan.

Doors form a random spanning tree over the merged rooms' adjacency graph (Kruskal with
random weights, biased towards doors onto corridors and hallways and away from
bathroom-kitchen doors), plus a few extra doors between rooms already connected and
second doors on the wall of a door, so every room is reachable. Each door keeps
``interior_wall_m / 2 + end_margin_m`` from both ends of its wall. Openings are the
whole shared wall of two merged rectangles (less the wall thickness) or an archway in it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flatlands.scenes.procedural_params import DoorParams, KindParams, Range
from flatlands.scenes.procedural_plan import (
    EPS_M,
    Merge,
    PlanRoom,
    SharedWall,
    UnionFind,
    WallGap,
    coin,
    uniform,
)
from flatlands.scenes.procedural_rooms import Adjacency


class Doors(NamedTuple):
    """Doors of a plan.

    Attributes:
        doors: the doorways.
        unreached: merged rooms the doors do not connect to room 0 (normally none).
    """

    doors: list[WallGap]
    unreached: list[int]


class _Candidate(NamedTuple):
    """A pair of merged rooms and its spanning-tree weight (sorted as a tuple)."""

    weight: float
    group_a: int
    group_b: int


def door_width(rng: np.random.Generator, types: tuple[str, str], bounds: Range,
               params: DoorParams) -> float:
    """Width of a door between rooms of ``types``, clipped to ``bounds`` (metres)."""
    if params.small_room_types & set(types):
        width = uniform(rng, params.small_room_width_m)
    elif rng.random() < params.wide_prob:
        width = uniform(rng, params.wide_width_m)
    else:
        width = uniform(rng, params.normal_width_m)
    return float(np.clip(width, bounds[0], bounds[1]))


def place_door(rng: np.random.Generator, wall: SharedWall, width: float, end_margin: float,
               rooms: tuple[int, int], params: DoorParams) -> WallGap | None:
    """A door of ``width`` on ``wall``, ``end_margin`` from its ends (None if too short);
    often near one end of the wall."""
    free = wall.hi - wall.lo - 2 * end_margin
    if free < width:
        return None
    if rng.random() < params.near_corner_prob:
        slack = min(free - width, uniform(rng, params.corner_slack_m))
        start = wall.lo + end_margin + slack if coin(rng) else \
            wall.hi - end_margin - slack - width
    else:
        start = wall.lo + end_margin + uniform(rng, (0.0, free - width))
    return WallGap(axis=wall.axis, line=wall.line, lo=start, hi=start + width, rooms=rooms)


def _group_types(rooms: list[PlanRoom], n_groups: int) -> list[str]:
    """One room type per merged room: its corridor's if it has one, else its first."""
    types = [""] * n_groups
    for room in rooms:
        if room.role == "corridor" or not types[room.group]:
            types[room.group] = room.room_type
    return types


def _weight(rng: np.random.Generator, types: set[str], params: DoorParams) -> float:
    weight = rng.random()
    if types & params.circulation_types:
        weight *= params.circulation_weight
    if "living" in types:
        weight *= params.living_weight
    if any(pair <= types for pair in params.avoided_pairs):
        weight += params.avoided_penalty
    if types <= params.private_types and len(types) > 1:
        weight += params.private_penalty
    return weight


def place_doors(rooms: list[PlanRoom], n_groups: int, walls: Adjacency,
                rng: np.random.Generator, door_width_m: Range, interior_wall_m: float,
                kind_params: KindParams, params: DoorParams) -> Doors:
    """Doors forming a random spanning tree over merged rooms plus a few extra doors.

    Args:
        rooms: plan rectangles with ``group`` and ``room_type`` set.
        n_groups: number of merged rooms.
        walls: shared walls between rectangles (:func:`procedural_rooms.adjacency`).
        door_width_m: allowed door widths (``ProceduralConfig.door_width_m``), metres.
        interior_wall_m: interior wall thickness, metres.
    """
    end_margin = interior_wall_m / 2 + params.end_margin_m
    min_length = door_width_m[0] + 2 * end_margin
    types = _group_types(rooms, n_groups)
    edges: dict[tuple[int, int], list[SharedWall]] = {}
    for (i, j), pair_walls in walls.items():
        group_i, group_j = rooms[i].group, rooms[j].group
        if group_i == group_j:
            continue
        usable = [wall for wall in pair_walls if wall.length >= min_length]
        if usable:
            edges.setdefault((min(group_i, group_j), max(group_i, group_j)), []).extend(usable)
    candidates = [_Candidate(_weight(rng, {types[a], types[b]}, params), a, b)
                  for a, b in edges]
    candidates.sort()
    components = UnionFind(n_groups)
    doors: list[WallGap] = []
    for _, a, b in candidates:
        pair_types = {types[a], types[b]}
        in_tree = components.find(a) != components.find(b)
        extra = (not in_tree and rng.random() < kind_params.extra_door_prob
                 and not (pair_types & params.small_room_types))
        if not (in_tree or extra):
            continue
        by_length = sorted(edges[(a, b)], key=lambda wall: -wall.length)
        wall = by_length[0] if rng.random() < params.longest_wall_prob else \
            by_length[int(rng.integers(len(by_length)))]
        width = door_width(rng, (types[a], types[b]), door_width_m, params)
        door = place_door(rng, wall, width, end_margin, (a, b), params)
        if door is None:  # narrower door that fits the wall
            width = max(door_width_m[0], wall.length - 2 * end_margin - EPS_M)
            door = place_door(rng, wall, width, end_margin, (a, b), params)
        if door is None:
            continue
        doors.append(door)
        components.union(a, b)
        if not (pair_types & params.small_room_types) and \
                rng.random() < kind_params.second_door_prob:
            # A second door on the same wall, at least second_door_gap_m from the first.
            gap = params.second_door_gap_m
            parts = [SharedWall(wall.axis, wall.line, wall.lo, door.lo - gap + end_margin),
                     SharedWall(wall.axis, wall.line, door.hi + gap - end_margin, wall.hi)]
            part = max(parts, key=lambda piece: piece.length)
            width = door_width(rng, ("", ""), door_width_m, params)
            second = place_door(rng, part, width, end_margin, (a, b), params)
            if second is not None:
                doors.append(second)
    root = components.find(0)
    return Doors(doors, [g for g in range(n_groups) if components.find(g) != root])


def open_plan_openings(rooms: list[PlanRoom], walls: Adjacency, merges: list[Merge],
                       rng: np.random.Generator, interior_wall_m: float,
                       params: DoorParams) -> list[WallGap]:
    """Openings between merged rectangles: the whole shared wall (less half a wall
    thickness at each end) or, for ``arch`` merges, an archway in it."""
    end_margin = interior_wall_m / 2 + params.end_margin_m
    gaps = []
    for merge in merges:
        i, j = merge.room_a, merge.room_b
        groups = (rooms[i].group, rooms[j].group)
        for wall in walls.get((min(i, j), max(i, j)), []):
            free = wall.hi - wall.lo - 2 * end_margin
            if merge.style == "arch" and free >= params.arch_width_m[0]:
                width = min(free, uniform(rng, params.arch_width_m))
                start = wall.lo + end_margin + uniform(rng, (0.0, free - width))
                gaps.append(WallGap(wall.axis, wall.line, start, start + width, groups))
            elif wall.length > 2 * interior_wall_m:
                gaps.append(WallGap(wall.axis, wall.line, wall.lo + interior_wall_m / 2,
                                    wall.hi - interior_wall_m / 2, groups))
    return gaps
