"""Room types and open plan: what each plan rectangle is, and which are merged.

Room types go by area and adjacency. Homes: the living room is the largest room, the
kitchen a neighbour of it near 10 m², bathrooms and storage the smallest rooms, then
bedrooms (one may be a study; in houses the last may be a dining room). Offices: by area,
kitchenettes and storage, offices, meeting rooms, open offices. Merges (open plan) join
rectangles into one room: hallway annexes, open kitchens, dining rooms, office pairs,
corridor pieces and lobbies, open offices opening onto the corridor.
"""

from __future__ import annotations

import numpy as np

from flatlands.scenes.procedural_params import SMALL_ROOM_M2, KindParams, RoomTypeParams
from flatlands.scenes.procedural_plan import (
    EPS_M,
    CornerCut,
    Merge,
    Notch,
    Plan,
    PlanRoom,
    Rect,
    SharedWall,
    UnionFind,
    shared_wall,
)

Adjacency = dict[tuple[int, int], list[SharedWall]]
"""Shared walls per pair ``(i, j)``, ``i < j``, of plan rectangle indices."""


def adjacency(rooms: list[PlanRoom], min_length_m: float) -> Adjacency:
    """Shared walls of at least ``min_length_m`` between plan rectangles."""
    pairs: Adjacency = {}
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            wall = shared_wall(rooms[i].rect, rooms[j].rect)
            if wall is not None and wall.length >= min_length_m:
                pairs.setdefault((i, j), []).append(wall)
    return pairs


def _neighbours(n_rooms: int, walls: Adjacency) -> dict[int, set[int]]:
    neighbours: dict[int, set[int]] = {k: set() for k in range(n_rooms)}
    for i, j in walls:
        neighbours[i].add(j)
        neighbours[j].add(i)
    return neighbours


def _office_types(rooms: list[PlanRoom], plain: list[int], walls: Adjacency,
                  neighbours: dict[int, set[int]], rng: np.random.Generator,
                  params: RoomTypeParams, merges: list[Merge]) -> None:
    for k in plain:
        area = rooms[k].rect.area
        u = rng.random()
        if area < params.kitchenette_max_m2:
            rooms[k].room_type = "kitchenette" if u < params.kitchenette_prob else "storage"
        elif area < params.office_max_m2:
            rooms[k].room_type = "office"
        elif area < params.meeting_max_m2:
            rooms[k].room_type = "meeting" if u < params.meeting_prob else "open_office"
        else:
            rooms[k].room_type = "open_office"
    for k, room in enumerate(rooms):
        if room.room_type == "lobby":
            corridors = [n for n in neighbours[k] if rooms[n].role == "corridor"]
            if corridors and rng.random() < params.lobby_merge_prob:
                merges.append(Merge(k, corridors[0], "full"))
    for i, j in walls:
        room_i, room_j = rooms[i], rooms[j]
        if room_i.role == room_j.role == "corridor":
            merges.append(Merge(i, j, "full"))
        elif (room_i.room_type == room_j.room_type == "office"
              and rng.random() < params.office_pair_merge_prob):
            style = "arch" if rng.random() < params.office_pair_arch_prob else "full"
            merges.append(Merge(i, j, style))
        elif ({room_i.room_type, room_j.room_type} == {"corridor", "open_office"}
              and rng.random() < params.open_office_arch_prob):
            merges.append(Merge(i, j, "arch"))  # a wide opening onto the corridor


def _home_types(kind: str, rooms: list[PlanRoom], plain: list[int],
                neighbours: dict[int, set[int]], rng: np.random.Generator,
                kind_params: KindParams, params: RoomTypeParams, merges: list[Merge]) -> None:
    by_area = sorted(plain, key=lambda k: -rooms[k].rect.area)
    if not by_area:
        return
    living = by_area[0]
    rooms[living].room_type = "living"
    low, high = params.kitchen_area_m2
    candidates = [n for n in neighbours[living] if n in plain and n != living
                  and low <= rooms[n].rect.area <= high]
    rest = by_area[1:]

    def off_target(n: int) -> float:
        return abs(rooms[n].rect.area - params.kitchen_target_m2)

    if candidates:
        kitchen = min(candidates, key=off_target)
    elif rest:
        kitchen = min(rest, key=off_target)
    else:
        kitchen = -1
    if kitchen >= 0:
        rooms[kitchen].room_type = "kitchen"
        if kitchen in neighbours[living] and rng.random() < kind_params.open_kitchen_prob:
            style = "full" if rng.random() < params.open_kitchen_full_prob else "arch"
            merges.append(Merge(living, kitchen, style))
    remaining = [k for k in reversed(by_area) if rooms[k].room_type == ""]
    if kind == "apartment":
        n_bathrooms = params.apartment_bathrooms
    else:
        low_bath, high_bath = params.house_bathrooms
        n_bathrooms = int(rng.integers(low_bath, high_bath + 1))
    if kind == "apartment" and len(remaining) >= params.second_bathroom_min_rooms and \
            rng.random() < params.second_bathroom_prob:
        n_bathrooms = params.apartment_bathrooms + 1
    for k in remaining:
        area = rooms[k].rect.area
        if n_bathrooms > 0 and area < params.bathroom_max_m2:
            rooms[k].room_type = "bathroom"
            n_bathrooms -= 1
        elif area < SMALL_ROOM_M2:
            rooms[k].room_type = "storage" if area < params.closet_max_m2 or \
                rng.random() < params.small_room_storage_prob else "bathroom"
    bedrooms = [k for k in by_area if rooms[k].room_type == ""]
    has_study = False
    for rank, k in enumerate(bedrooms):
        rooms[k].room_type = "bedroom"
        if rank >= params.study_min_rank and not has_study and \
                rng.random() < params.study_prob:
            rooms[k].room_type = "study"
            has_study = True
        if (kind == "house" and rank == len(bedrooms) - 1
                and len(bedrooms) > params.dining_more_bedrooms_than
                and living in neighbours[k] and rng.random() < params.dining_prob):
            rooms[k].room_type = "dining"
            style = "arch" if rng.random() < params.dining_arch_prob else "full"
            merges.append(Merge(living, k, style))
    for merge in merges:
        if rooms[merge.room_a].role == "annex":
            rooms[merge.room_a].room_type = rooms[merge.room_b].room_type


def assign_room_types(kind: str, rooms: list[PlanRoom], walls: Adjacency,
                      rng: np.random.Generator, kind_params: KindParams,
                      params: RoomTypeParams) -> list[Merge]:
    """Give every rectangle a room type (in place); return the open-plan merges.

    Args:
        kind: the scene kind.
        rooms: the plan rectangles (``role`` may change from ``annex`` to ``corridor``).
        walls: their :func:`adjacency`.
    """
    merges: list[Merge] = []
    neighbours = _neighbours(len(rooms), walls)
    circulation = "corridor" if kind == "office" else "hallway"
    for room in rooms:
        if room.role == "corridor":
            room.room_type = circulation
    # Annexes join the neighbouring room they share the longest wall with.
    for k, room in enumerate(rooms):
        if room.role != "annex":
            continue
        best, best_length = -1, 0.0
        for n in neighbours[k]:
            if rooms[n].role != "room":
                continue
            length = max(wall.length for wall in walls[(min(k, n), max(k, n))])
            if length > best_length:
                best, best_length = n, length
        if best < 0:  # no room beside it: the hallway runs on to the end
            room.role = "corridor"
            room.room_type = circulation
            continue
        merges.append(Merge(k, best, "full"))
    plain = [k for k, r in enumerate(rooms) if r.role == "room" and r.room_type == ""]
    if kind == "office":
        _office_types(rooms, plain, walls, neighbours, rng, params, merges)
    else:
        _home_types(kind, rooms, plain, neighbours, rng, kind_params, params, merges)
    return merges


def group_rooms(rooms: list[PlanRoom], merges: list[Merge]) -> int:
    """Set each rectangle's ``group`` (merged rooms numbered by their first rectangle);
    return the number of merged rooms."""
    components = UnionFind(len(rooms))
    for merge in merges:
        components.union(merge.room_a, merge.room_b)
    roots = sorted({components.find(k) for k in range(len(rooms))})
    group_of_root = {root: group for group, root in enumerate(roots)}
    for k, room in enumerate(rooms):
        room.group = group_of_root[components.find(k)]
    return len(roots)


def group_types(rooms: list[PlanRoom], n_groups: int) -> list[list[str]]:
    """Per merged room, the sorted room types of its rectangles."""
    types: list[set[str]] = [set() for _ in range(n_groups)]
    for room in rooms:
        types[room.group].add(room.room_type)
    return [sorted(t) for t in types]


def non_rectangular_groups(plan: Plan, cuts: list[CornerCut], notches: list[Notch]
                           ) -> list[int]:
    """Merged rooms whose floor is not a rectangle (before furniture): unions of
    rectangles, notched rooms and rooms at cut building corners."""
    result = set()
    by_group: dict[int, list[Rect]] = {}
    for room in plan.rooms:
        by_group.setdefault(room.group, []).append(room.rect)
    for group, rects in by_group.items():
        x0, y0 = min(r.x0 for r in rects), min(r.y0 for r in rects)
        x1, y1 = max(r.x1 for r in rects), max(r.y1 for r in rects)
        if sum(r.area for r in rects) < (x1 - x0) * (y1 - y0) - EPS_M:
            result.add(group)
    for notch in notches:
        centre_x, centre_y = (notch.x0 + notch.x1) / 2, (notch.y0 + notch.y1) / 2
        for room in plan.rooms:
            r = room.rect
            if r.x0 <= centre_x <= r.x1 and r.y0 <= centre_y <= r.y1:
                result.add(room.group)
                break
    corner_points = {"SW": (0.0, 0.0), "SE": (plan.width_m, 0.0), "NW": (0.0, plan.height_m),
                     "NE": (plan.width_m, plan.height_m)}
    for cut in cuts:
        corner_x, corner_y = corner_points[cut.corner]
        for room in plan.rooms:
            r = room.rect
            if r.x0 - EPS_M <= corner_x <= r.x1 + EPS_M and \
                    r.y0 - EPS_M <= corner_y <= r.y1 + EPS_M:
                result.add(room.group)
    return sorted(result)
