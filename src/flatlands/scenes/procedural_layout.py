"""Building outlines: the footprint and its rectangles, before room types and doors.

Homes (apartments, houses): a rectangle, L, T or U footprint cut into blocks, the largest
block optionally split by a hallway (whose end may join a room as an annex), each block
cut by recursive binary space partition into rooms, then strips split off large rooms
until there are enough small rooms for bathrooms. Offices: a corridor spine along the
long axis with one or two bands of rooms, optionally a lobby at one end, a cross
corridor, deep rooms split in front and back, and rooms left out at one end of a band
(an L-shaped building). All coordinates are plan metres snapped to
:data:`~flatlands.scenes.procedural_plan.SNAP_M`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flatlands.scenes.procedural_params import (
    SMALL_ROOM_M2,
    HomePlanParams,
    KindParams,
    OfficePlanParams,
)
from flatlands.scenes.procedural_plan import (
    EPS_M,
    Outline,
    PlanRoom,
    Rect,
    coin,
    snap,
    uniform,
)


class Interval(NamedTuple):
    """``[lo, hi]`` along one axis, metres."""

    lo: float
    hi: float


class HallwayCut(NamedTuple):
    """A block cut by a hallway.

    Attributes:
        sides: the two pieces of the block beside the hallway (partitioned further).
        pieces: the hallway (role ``corridor``) and possibly its annex (role ``annex``).
    """

    sides: list[Rect]
    pieces: list[PlanRoom]


# ------------------------------------------------------------------------- homes
def _partition(rect: Rect, rng: np.random.Generator, target_m2: float, min_side_m: float,
               params: HomePlanParams, out: list[Rect]) -> None:
    """Recursive binary space partition of ``rect`` into rooms of about ``target_m2``
    (appended to ``out``), no side shorter than ``min_side_m``."""
    width, height = rect.width, rect.height
    can_cut_x, can_cut_y = width >= 2 * min_side_m, height >= 2 * min_side_m
    elongated = max(width, height) > params.max_room_aspect * min(width, height)
    stop = rect.area <= target_m2 * uniform(rng, params.stop_area_factor) and not elongated
    if stop or not (can_cut_x or can_cut_y):
        out.append(rect)
        return
    cut_x = can_cut_x and (not can_cut_y or (width >= height) ==
                           bool(rng.random() < params.split_long_side_prob))
    length = width if cut_x else height
    cut = snap(float(np.clip(length * uniform(rng, params.cut_fraction), min_side_m,
                             length - min_side_m)))
    if cut_x:
        parts = (Rect(rect.x0, rect.y0, rect.x0 + cut, rect.y1),
                 Rect(rect.x0 + cut, rect.y0, rect.x1, rect.y1))
    else:
        parts = (Rect(rect.x0, rect.y0, rect.x1, rect.y0 + cut),
                 Rect(rect.x0, rect.y0 + cut, rect.x1, rect.y1))
    for part in parts:
        _partition(part, rng, target_m2, min_side_m, params, out)


def _footprint_blocks(footprint: str, width: float, height: float, rng: np.random.Generator,
                      min_side_m: float, params: HomePlanParams) -> list[Rect]:
    """Rectangles tiling a rect / L / T / U footprint inside ``[0, width] x [0, height]``."""
    if footprint == "rect":
        return [Rect(0, 0, width, height)]
    depth = snap(height * uniform(rng, params.wing_depth_fraction))
    depth = float(np.clip(depth, min_side_m, height - min_side_m))
    if footprint == "L":
        cut = snap(float(np.clip(width * uniform(rng, params.l_cut_fraction), min_side_m,
                                 width - min_side_m)))
        keep_left = coin(rng)
        base = Rect(0, 0, width, height - depth)
        wing = Rect(0, height - depth, width - cut, height) if keep_left else \
            Rect(cut, height - depth, width, height)
        blocks = [base, wing]
    elif footprint == "T":
        stem = snap(float(np.clip(width * uniform(rng, params.t_stem_fraction), min_side_m,
                                  width - 2 * min_side_m)))
        left = snap(float(uniform(rng, (min_side_m, width - stem - min_side_m)))) if \
            width - stem - 2 * min_side_m > 0 else snap((width - stem) / 2)
        blocks = [Rect(0, depth, width, height), Rect(left, 0, left + stem, depth)]
    else:  # U: a base with two arms
        arm = snap(float(np.clip(width * uniform(rng, params.u_arm_fraction), min_side_m,
                                 width / 2 - params.courtyard_min_m / 2)))
        blocks = [Rect(0, 0, width, height - depth), Rect(0, height - depth, arm, height),
                  Rect(width - arm, height - depth, width, height)]
    if coin(rng):  # mirror vertically, so that wings point either way
        blocks = [Rect(b.x0, height - b.y1, b.x1, height - b.y0) for b in blocks]
    return blocks


def _cut_hallway(block: Rect, rng: np.random.Generator, kind_params: KindParams,
                 params: HomePlanParams) -> HallwayCut | None:
    """Cut a hallway strip along the long side of ``block`` (None if it does not fit)."""
    wide = block.width >= block.height
    short = block.height if wide else block.width
    hall_width = snap(uniform(rng, kind_params.hallway_width_m))
    min_side = kind_params.min_side_m
    if short < 2 * min_side + hall_width:
        return None
    start = snap(float(uniform(rng, (min_side, short - min_side - hall_width))))
    if wide:
        low = Rect(block.x0, block.y0, block.x1, block.y0 + start)
        strip = Rect(block.x0, block.y0 + start, block.x1, block.y0 + start + hall_width)
        high = Rect(block.x0, block.y0 + start + hall_width, block.x1, block.y1)
    else:
        low = Rect(block.x0, block.y0, block.x0 + start, block.y1)
        strip = Rect(block.x0 + start, block.y0, block.x0 + start + hall_width, block.y1)
        high = Rect(block.x0 + start + hall_width, block.y0, block.x1, block.y1)
    length = strip.width if wide else strip.height
    pieces = [PlanRoom(strip, role="corridor")]
    if rng.random() < params.annex_prob and length > params.annex_min_hallway_m:
        # The hallway stops short of one end; the rest becomes part of a room (an L).
        keep = snap(length * uniform(rng, params.hallway_keep_fraction))
        at_start = coin(rng)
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
    return HallwayCut([low, high], pieces)


def _ensure_small_rooms(rooms: list[PlanRoom], rng: np.random.Generator, wanted: int,
                        params: HomePlanParams) -> None:
    """Split strips off large rooms until ``wanted`` rooms are small (for bathrooms):
    homes need a bathroom even when the partition made only large rooms."""
    min_long_side = params.split_room_min_rest_m + params.strip_depth_m[1]
    for _ in range(params.max_small_room_splits):
        small = sum(r.role == "room" and r.rect.area < SMALL_ROOM_M2 for r in rooms)
        big = [k for k, r in enumerate(rooms) if r.role == "room"
               and r.rect.area > params.split_room_min_m2
               and max(r.rect.width, r.rect.height) >= min_long_side]
        if small >= wanted or not big:
            return
        k = big[int(rng.integers(len(big)))]
        rect = rooms[k].rect
        depth = snap(uniform(rng, params.strip_depth_m))
        along = snap(uniform(rng, params.strip_length_m))
        at_low = coin(rng)
        min_strip = along + params.strip_min_rest_m
        if rect.width >= rect.height:  # cut across the long (x) side
            x = rect.x0 + depth if at_low else rect.x1 - depth
            strip = Rect(rect.x0, rect.y0, x, rect.y1) if at_low else \
                Rect(x, rect.y0, rect.x1, rect.y1)
            rest = Rect(x, rect.y0, rect.x1, rect.y1) if at_low else \
                Rect(rect.x0, rect.y0, x, rect.y1)
            pieces = [strip] if strip.area < SMALL_ROOM_M2 or strip.height < min_strip else \
                [Rect(strip.x0, strip.y0, strip.x1, strip.y0 + along),
                 Rect(strip.x0, strip.y0 + along, strip.x1, strip.y1)]
        else:
            y = rect.y0 + depth if at_low else rect.y1 - depth
            strip = Rect(rect.x0, rect.y0, rect.x1, y) if at_low else \
                Rect(rect.x0, y, rect.x1, rect.y1)
            rest = Rect(rect.x0, y, rect.x1, rect.y1) if at_low else \
                Rect(rect.x0, rect.y0, rect.x1, y)
            pieces = [strip] if strip.area < SMALL_ROOM_M2 or strip.width < min_strip else \
                [Rect(strip.x0, strip.y0, strip.x0 + along, strip.y1),
                 Rect(strip.x0 + along, strip.y0, strip.x1, strip.y1)]
        rooms[k] = PlanRoom(rest)
        rooms.extend(PlanRoom(piece) for piece in pieces)


def home_outline(rng: np.random.Generator, kind_params: KindParams,
                 params: HomePlanParams) -> Outline:
    """The rectangles of an apartment or a house."""
    area = uniform(rng, kind_params.area_m2)
    aspect = uniform(rng, kind_params.aspect)
    min_side = kind_params.min_side_m
    width = snap(np.sqrt(area * aspect))
    height = snap(max(area / width, 2 * min_side + params.min_depth_margin_m))
    names = list(kind_params.shape_probs)
    footprint = names[int(rng.choice(len(names),
                                     p=np.array(list(kind_params.shape_probs.values()))))]
    if footprint != "rect" and min(width, height) < params.shaped_min_sides * min_side:
        footprint = "rect"
    if footprint == "U" and width < 2 * min_side + params.courtyard_min_m:
        footprint = "L"
    blocks = _footprint_blocks(footprint, width, height, rng, min_side, params)
    rooms: list[PlanRoom] = []
    target_m2 = uniform(rng, kind_params.room_area_m2)
    by_area = sorted(range(len(blocks)), key=lambda k: -blocks[k].area)
    for rank, k in enumerate(by_area):
        pieces: list[Rect] = [blocks[k]]
        if rank == 0 and rng.random() < kind_params.hallway_prob:
            hallway = _cut_hallway(blocks[k], rng, kind_params, params)
            if hallway is not None:
                pieces = hallway.sides
                rooms.extend(hallway.pieces)
        for piece in pieces:
            leaves: list[Rect] = []
            _partition(piece, rng, target_m2, min_side, params, leaves)
            rooms.extend(PlanRoom(leaf) for leaf in leaves)
    wanted = 1 + sum(int(width * height > area_m2) for area_m2 in params.small_rooms_over_m2)
    _ensure_small_rooms(rooms, rng, wanted, params)
    return Outline(footprint, width, height, rooms)


# ----------------------------------------------------------------------- offices
def _office_room_width(rng: np.random.Generator, params: OfficePlanParams) -> float:
    """A room width drawn from the width classes (two draws)."""
    u = rng.random()
    for cumulative, bounds in params.room_widths_m:
        if u < cumulative:
            return snap(uniform(rng, bounds))
    return snap(uniform(rng, params.room_widths_m[-1][1]))


def _fill_band(rooms: list[PlanRoom], span: Interval, band: Interval,
               rng: np.random.Generator, params: OfficePlanParams) -> None:
    """Rooms side by side along ``span`` across the whole ``band`` (deep rooms maybe split
    into a front room on the corridor and a back room)."""
    depth = band.hi - band.lo
    x = span.lo
    while x < span.hi - EPS_M:
        width = _office_room_width(rng, params)
        if span.hi - (x + width) < params.min_room_width_m:
            width = span.hi - x
        if depth > params.split_min_depth_m and width <= params.split_max_width_m and \
                rng.random() < params.split_prob:
            front = snap(uniform(rng, (params.split_front_min_m,
                                       depth - params.split_back_min_m)))
            if band.lo == 0.0:  # the corridor is above this band
                rooms += [PlanRoom(Rect(x, band.hi - front, x + width, band.hi)),
                          PlanRoom(Rect(x, band.lo, x + width, band.hi - front))]
            else:
                rooms += [PlanRoom(Rect(x, band.lo, x + width, band.lo + front)),
                          PlanRoom(Rect(x, band.lo + front, x + width, band.hi))]
        else:
            rooms.append(PlanRoom(Rect(x, band.lo, x + width, band.hi)))
        x += width


def office_outline(rng: np.random.Generator, kind_params: KindParams,
                   params: OfficePlanParams) -> Outline:
    """The rectangles of an office building (corridor pieces have role ``corridor``, the
    lobby has room type ``lobby``)."""
    corridor = snap(uniform(rng, kind_params.hallway_width_m))
    double_loaded = bool(rng.random() < params.double_loaded_prob)
    depths = [snap(uniform(rng, params.band_depth_m)) for _ in range(2 if double_loaded else 1)]
    height = sum(depths) + corridor
    area = uniform(rng, kind_params.area_m2)
    width = snap(float(np.clip(area / height, *params.length_m)))
    rooms: list[PlanRoom] = []
    x_lo, x_hi = 0.0, width
    if rng.random() < params.lobby_prob:  # lobby across the whole depth at one end
        lobby = snap(uniform(rng, params.lobby_width_m))
        if coin(rng):
            rooms.append(PlanRoom(Rect(0, 0, lobby, height), room_type="lobby"))
            x_lo = lobby
        else:
            rooms.append(PlanRoom(Rect(width - lobby, 0, width, height), room_type="lobby"))
            x_hi = width - lobby
    spans = [Interval(x_lo, x_hi)]
    if x_hi - x_lo > params.cross_corridor_min_m and \
            rng.random() < params.cross_corridor_prob:
        cross = snap(uniform(rng, params.cross_corridor_width_m))
        at = snap(x_lo + (x_hi - x_lo) * uniform(rng, params.cross_corridor_position))
        rooms.append(PlanRoom(Rect(at, 0, at + cross, height), role="corridor"))
        spans = [Interval(x_lo, at), Interval(at + cross, x_hi)]
    # Bands: below the corridor spine and (double-loaded) above it.
    bands = [Interval(0.0, depths[0])]
    spine = Interval(depths[0], depths[0] + corridor)
    if double_loaded:
        bands.append(Interval(spine.hi, height))
    for span in spans:
        rooms.append(PlanRoom(Rect(span.lo, spine.lo, span.hi, spine.hi), role="corridor"))
        for band in bands:
            _fill_band(rooms, span, band, rng, params)
    footprint = "rect"
    if rng.random() < kind_params.shape_probs["L"]:
        # Leave out the rooms at one end of one band: an L-shaped building.
        band = bands[int(rng.integers(len(bands)))]
        end_right = coin(rng)
        cut = uniform(rng, (params.l_cut_min_m, params.l_cut_max_fraction * width))
        edge = width - cut if end_right else cut
        drop = {k for k, r in enumerate(rooms) if r.role == "room" and r.room_type == ""
                and r.rect.y0 >= band.lo - EPS_M and r.rect.y1 <= band.hi + EPS_M
                and (r.rect.x0 >= edge - EPS_M if end_right else r.rect.x1 <= edge + EPS_M)}
        n_rooms = sum(r.role == "room" for r in rooms)
        if drop and n_rooms - len(drop) > params.l_rooms_left_over:
            rooms = [r for k, r in enumerate(rooms) if k not in drop]
            footprint = "L"
    return Outline(footprint, width, height, rooms)
