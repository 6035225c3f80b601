"""Parameters of the procedural scene generator: every probability and size it draws.

Units: lengths in metres (``_m``), areas in square metres (``_m2``), probabilities in
[0, 1] (``_prob``), fractions of a length (``_fraction``); a ``(low, high)`` pair is the
range of a uniform draw. :class:`KindParams` holds what differs between apartments,
offices and houses; the other dataclasses hold what the kinds share, one per step of the
generator (home plans, office plans, room types, doors, corner shapes, furnishing), with
the defaults of the embedded data set in the module-level instances below.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS: tuple[str, ...] = ("apartment", "office", "house")
"""Scene kinds, in the order of :attr:`ProceduralConfig.kind_weights`."""

Range = tuple[float, float]
"""``(low, high)`` bounds of a uniform draw."""


@dataclass(frozen=True)
class KindParams:
    """Size and shape parameters of one scene kind.

    Offices use ``area_m2``, ``hallway_width_m`` (the corridor), ``shape_probs["L"]``,
    ``corner_cut_prob``, ``notch_prob`` and the door probabilities; their rooms are laid
    out along the corridor (:class:`OfficePlanParams`), so ``aspect``, ``room_area_m2`` and
    ``min_side_m`` apply to apartments and houses only.

    Attributes:
        area_m2: range of the footprint's bounding-box area, m².
        aspect: range of the bounding box's width / height (>= 1).
        room_area_m2: range of the per-scene target room area of the partition, m².
        min_side_m: smallest room side the partition makes, metres.
        hallway_prob: probability that the largest block gets a hallway.
        hallway_width_m: range of the hallway (offices: corridor) width, metres.
        shape_probs: probability of each footprint (``rect``, ``L``, ``T``, ``U``); offices
            read only ``L`` (rooms left out at one end of a band).
        corner_cut_prob: probability, per building corner, of a diagonal or round cut.
        open_kitchen_prob: probability that a kitchen next to the living room is merged
            with it (open plan).
        notch_prob: probability, per eligible room, of a wall block or diagonal corner.
        extra_door_prob: probability of a door between two rooms already connected.
        second_door_prob: probability of a second door on the wall of a door.
    """

    area_m2: Range
    aspect: Range
    room_area_m2: Range
    min_side_m: float
    hallway_prob: float
    hallway_width_m: Range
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

SMALL_ROOM_M2: float = 7.5
"""Bathrooms and storage rooms are the rooms below this area, m²."""


@dataclass(frozen=True)
class HomePlanParams:
    """Footprint and room partition of apartments and houses (both kinds).

    Attributes:
        min_depth_margin_m: the footprint is at least ``2 min_side_m`` plus this deep, m.
        shaped_min_sides: an L, T or U footprint needs both sides at least this many
            ``min_side_m`` long (otherwise a rectangle).
        courtyard_min_m: smallest width of the courtyard between the arms of a U, metres
            (narrower footprints become an L).
        wing_depth_fraction: range of the depth of the wing(s) of an L, T or U, as a
            fraction of the footprint's height.
        l_cut_fraction: range of the width of the L's missing corner, fraction of width.
        t_stem_fraction: range of the width of the T's stem, fraction of width.
        u_arm_fraction: range of the width of each arm of a U, fraction of width.
        stop_area_factor: a block stops splitting once its area is below the target room
            area times a factor drawn in this range.
        max_room_aspect: blocks longer than this many times their width are split
            further, whatever their area.
        split_long_side_prob: probability of cutting across the longer side (when both
            sides can be cut).
        cut_fraction: range of the cut position, fraction of the side (then clipped to
            ``min_side_m`` from each end and snapped).
        annex_prob: probability that a hallway stops short of one end (its end joins a
            room: an L-shaped room).
        annex_min_hallway_m: only hallways longer than this (metres) get an annex.
        hallway_keep_fraction: range of the length kept as hallway, fraction.
        small_rooms_over_m2: one small room is wanted, plus one more beyond each of these
            footprint areas, m².
        max_small_room_splits: strips split off for small rooms at most this many times.
        split_room_min_m2: only rooms larger than this (m²) give a strip for small rooms.
        split_room_min_rest_m: what a room keeps beside the deepest strip, metres.
        strip_depth_m: range of the depth of a small-room strip, metres.
        strip_length_m: range of the length of a small room cut from a long strip, metres.
        strip_min_rest_m: a strip is cut in two only if this much (metres) is left
            beyond ``strip_length_m``.
    """

    min_depth_margin_m: float = 0.6
    shaped_min_sides: float = 3.0
    courtyard_min_m: float = 2.4
    wing_depth_fraction: Range = (0.35, 0.55)
    l_cut_fraction: Range = (0.3, 0.5)
    t_stem_fraction: Range = (0.3, 0.5)
    u_arm_fraction: Range = (0.25, 0.38)
    stop_area_factor: Range = (0.8, 1.7)
    max_room_aspect: float = 2.6
    split_long_side_prob: float = 0.85
    cut_fraction: Range = (0.3, 0.7)
    annex_prob: float = 0.6
    annex_min_hallway_m: float = 4.0
    hallway_keep_fraction: Range = (0.45, 0.8)
    small_rooms_over_m2: tuple[float, ...] = (90.0, 160.0)
    max_small_room_splits: int = 8
    split_room_min_m2: float = 14.0
    split_room_min_rest_m: float = 2.2
    strip_depth_m: Range = (1.7, 2.4)
    strip_length_m: Range = (2.0, 3.0)
    strip_min_rest_m: float = 1.2


@dataclass(frozen=True)
class OfficePlanParams:
    """Corridor building of offices: bands of rooms along a corridor spine.

    Attributes:
        double_loaded_prob: probability of rooms on both sides of the corridor.
        band_depth_m: range of the depth of each band of rooms, metres.
        length_m: the building's length (along the corridor) is clipped to this, metres.
        lobby_prob: probability of a lobby across the whole depth at one end.
        lobby_width_m: range of the lobby's width, metres.
        cross_corridor_min_m: only wings longer than this (metres) get a cross corridor.
        cross_corridor_prob: probability of a cross corridor in a long enough wing.
        cross_corridor_width_m: range of the cross corridor's width, metres.
        cross_corridor_position: range of its position along the wing, fraction.
        room_widths_m: room width classes, ``(cumulative probability, width range)``:
            a uniform draw picks the first class whose cumulative probability exceeds it
            (offices, larger rooms, open-plan rooms).
        min_room_width_m: a band's leftover narrower than this (metres) joins its last room.
        split_min_depth_m: rooms in bands deeper than this (metres) may be split in a
            front and a back room.
        split_max_width_m: only rooms at most this wide (metres) are split so.
        split_prob: probability of that split.
        split_front_min_m: smallest depth of the front room, metres.
        split_back_min_m: smallest depth of the back room, metres.
        l_cut_min_m: shortest end of a band left out for an L-shaped building, metres.
        l_cut_max_fraction: longest such end, fraction of the building's length.
        l_rooms_left_over: the L is made only if more than this many rooms are left.
    """

    double_loaded_prob: float = 0.8
    band_depth_m: Range = (3.5, 6.5)
    length_m: Range = (12.0, 45.0)
    lobby_prob: float = 0.35
    lobby_width_m: Range = (4.0, 8.0)
    cross_corridor_min_m: float = 22.0
    cross_corridor_prob: float = 0.6
    cross_corridor_width_m: Range = (1.6, 2.4)
    cross_corridor_position: Range = (0.3, 0.7)
    room_widths_m: tuple[tuple[float, Range], ...] = ((0.65, (2.6, 4.6)), (0.9, (5.0, 9.0)),
                                                      (1.0, (9.0, 16.0)))
    min_room_width_m: float = 2.6
    split_min_depth_m: float = 5.5
    split_max_width_m: float = 5.0
    split_prob: float = 0.25
    split_front_min_m: float = 2.6
    split_back_min_m: float = 2.4
    l_cut_min_m: float = 4.0
    l_cut_max_fraction: float = 0.35
    l_rooms_left_over: int = 2


@dataclass(frozen=True)
class RoomTypeParams:
    """Room types by area and adjacency, and open-plan merges.

    Attributes:
        min_shared_wall_m: rectangles are neighbours if they share this much wall, metres.
        kitchenette_max_m2: office rooms below this area (m²) are kitchenettes or storage.
        kitchenette_prob: probability that such a room is a kitchenette.
        office_max_m2: office rooms below this area (m²) are (cellular) offices.
        meeting_max_m2: rooms below this area (m²) are meeting rooms or open offices;
            larger ones are open offices.
        meeting_prob: probability of a meeting room in that class.
        lobby_merge_prob: probability that a lobby is merged with the corridor.
        office_pair_merge_prob: probability that two neighbouring offices are merged.
        office_pair_arch_prob: probability that such a merge is an archway (else full).
        open_office_arch_prob: probability of an archway between an open office and the
            corridor.
        kitchen_area_m2: a neighbour of the living room in this area range (m²) may be
            the kitchen.
        kitchen_target_m2: the kitchen is the candidate closest to this area, m².
        open_kitchen_full_prob: probability that an open kitchen has no wall left (else
            an archway).
        bathroom_max_m2: bathrooms are the smallest rooms below this area, m².
        apartment_bathrooms: bathrooms of an apartment.
        second_bathroom_min_rooms: an apartment with this many untyped rooms left may get
            a second bathroom...
        second_bathroom_prob: ...with this probability.
        house_bathrooms: inclusive range of the bathrooms of a house (uniform integer).
        closet_max_m2: small rooms below this area (m²) are storage.
        small_room_storage_prob: probability that another small room is storage (else a
            bathroom).
        study_min_rank: bedrooms from this rank on (0 = the largest) may be the study.
        study_prob: probability of the study, per eligible bedroom until one is made.
        dining_more_bedrooms_than: a house with more bedrooms than this may turn its
            smallest bedroom next to the living room into a dining room...
        dining_prob: ...with this probability (merged with the living room).
        dining_arch_prob: probability that the dining merge is an archway (else full).
    """

    min_shared_wall_m: float = 0.3
    kitchenette_max_m2: float = 6.0
    kitchenette_prob: float = 0.3
    office_max_m2: float = 20.0
    meeting_max_m2: float = 45.0
    meeting_prob: float = 0.4
    lobby_merge_prob: float = 0.7
    office_pair_merge_prob: float = 0.08
    office_pair_arch_prob: float = 0.5
    open_office_arch_prob: float = 0.2
    kitchen_area_m2: Range = (5.0, 18.0)
    kitchen_target_m2: float = 10.0
    open_kitchen_full_prob: float = 0.6
    bathroom_max_m2: float = 9.0
    apartment_bathrooms: int = 1
    second_bathroom_min_rooms: int = 4
    second_bathroom_prob: float = 0.4
    house_bathrooms: tuple[int, int] = (1, 2)
    closet_max_m2: float = 4.0
    small_room_storage_prob: float = 0.5
    study_min_rank: int = 2
    study_prob: float = 0.5
    dining_more_bedrooms_than: int = 2
    dining_prob: float = 0.5
    dining_arch_prob: float = 0.5


@dataclass(frozen=True)
class DoorParams:
    """Doorways, their placement on shared walls, and open-plan openings.

    Door widths are further clipped to :attr:`ProceduralConfig.door_width_m`. Spanning-tree
    weights: each room pair draws a uniform weight in [0, 1), scaled and shifted below;
    the lowest weights become doors first.

    Attributes:
        end_margin_m: doors and archways keep this far (metres) beyond half the wall
            thickness from each end of a wall.
        small_room_types: room types with narrow doors and no extra or second doors.
        small_room_width_m: range of their door widths, metres.
        wide_prob: probability of a wide door elsewhere.
        wide_width_m: range of wide door widths, metres.
        normal_width_m: range of the other door widths, metres.
        near_corner_prob: probability that a door sits near one end of its wall.
        corner_slack_m: range of its distance from that end (beyond the margin), metres.
        circulation_types: room types doors preferably open onto.
        circulation_weight: weight factor of a pair with a circulation room.
        living_weight: weight factor of a pair with the living room.
        avoided_pairs: room-type pairs that preferably get no door...
        avoided_penalty: ...weight added to them.
        private_types: room types among which doors are avoided...
        private_penalty: ...weight added to a pair of two different such types.
        longest_wall_prob: probability that a door goes on the longest shared wall (else
            a random one).
        second_door_gap_m: a second door keeps this far (metres) from the first.
        door_clearance_m: furniture-free depth on both sides of a door, metres.
        door_clearance_along_m: the door clearance reaches this far (metres) beyond each
            end of the door along the wall.
        arch_width_m: range of archway widths, metres (the low end is the smallest wall
            an archway goes in, margins aside).
        opening_clearance_m: furniture-free depth on both sides of an opening, metres.
        opening_clearance_along_m: how far (metres) that zone reaches beyond the ends.
    """

    end_margin_m: float = 0.1
    small_room_types: frozenset[str] = frozenset({"bathroom", "storage"})
    small_room_width_m: Range = (0.7, 0.8)
    wide_prob: float = 0.12
    wide_width_m: Range = (1.0, 1.2)
    normal_width_m: Range = (0.78, 0.95)
    near_corner_prob: float = 0.5
    corner_slack_m: Range = (0.0, 0.4)
    circulation_types: frozenset[str] = frozenset({"corridor", "hallway", "lobby"})
    circulation_weight: float = 0.25
    living_weight: float = 0.6
    avoided_pairs: tuple[frozenset[str], ...] = (frozenset({"bathroom", "kitchen"}),
                                                 frozenset({"bathroom", "living"}))
    avoided_penalty: float = 1.0
    private_types: frozenset[str] = frozenset({"bathroom", "storage", "bedroom"})
    private_penalty: float = 0.5
    longest_wall_prob: float = 0.7
    second_door_gap_m: float = 1.0
    door_clearance_m: float = 1.0
    door_clearance_along_m: float = 0.1
    arch_width_m: Range = (1.4, 3.0)
    opening_clearance_m: float = 0.6
    opening_clearance_along_m: float = 0.0


@dataclass(frozen=True)
class ShapeParams:
    """Non-rectangular shapes: cut building corners and notched room corners.

    Attributes:
        corner_cut_min_m: smallest corner cut (legs of the diagonal, radius), metres.
        corner_cut_max_m: largest corner cut, metres...
        corner_cut_max_fraction: ...and at most this fraction of the corner room's
            shorter side.
        corner_diagonal_prob: probability that a cut is diagonal (else round).
        corner_window_pad_m: the raster window of a cut reaches this far (metres) beyond
            the cut and one wall thickness.
        notch_types: room types that may get a notch.
        notch_min_room_m: only rooms with both sides at least this long (metres).
        notch_size_m: range of a notch's sides, metres (the low end is also the smallest
            notch made)...
        notch_max_fraction: ...each at most this fraction of the room's side.
        notch_diagonal_prob: probability of a diagonal wall (else a solid block).
        notch_backing_cells: a notch needs wall this many cells deep behind both sides.
    """

    corner_cut_min_m: float = 1.0
    corner_cut_max_m: float = 4.0
    corner_cut_max_fraction: float = 0.6
    corner_diagonal_prob: float = 0.65
    corner_window_pad_m: float = 0.05
    notch_types: frozenset[str] = frozenset({"living", "bedroom", "office", "meeting",
                                             "open_office", "lobby", "kitchen", "study",
                                             "dining"})
    notch_min_room_m: float = 2.8
    notch_size_m: Range = (0.4, 1.5)
    notch_max_fraction: float = 0.35
    notch_diagonal_prob: float = 0.4
    notch_backing_cells: int = 2


@dataclass(frozen=True)
class FurnishingParams:
    """Scene-level furnishing choices (the room recipes are in
    :mod:`flatlands.scenes.procedural_furniture`).

    Attributes:
        legs_chair_prob: probability that a scene draws chairs as four legs (else solid).
        office_columns_prob: probability that an office building has structural columns
            in the room corners (all rooms but corridors and hallways).
        pillar_grid_prob: probability of a pillar grid in an open office or lobby.
        pillar_spacing_m: range of the pillar grid's spacing, metres.
    """

    legs_chair_prob: float = 0.3
    office_columns_prob: float = 0.4
    pillar_grid_prob: float = 0.6
    pillar_spacing_m: Range = (4.0, 7.0)


HOME_PLAN = HomePlanParams()
"""Defaults of the home plans."""

OFFICE_PLAN = OfficePlanParams()
"""Defaults of the office plans."""

ROOM_TYPING = RoomTypeParams()
"""Defaults of the room types and open-plan merges."""

DOORS = DoorParams()
"""Defaults of the doors and openings."""

SHAPES = ShapeParams()
"""Defaults of the corner cuts and notches."""

FURNISHING = FurnishingParams()
"""Defaults of the scene-level furnishing choices."""
