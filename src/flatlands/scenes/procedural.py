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

Code: this module (configuration, the generator, the layout it returns) and one module
per step: :mod:`~flatlands.scenes.procedural_params` (every probability and size, per
kind and per step), :mod:`~flatlands.scenes.procedural_plan` (plan types, geometry),
:mod:`~flatlands.scenes.procedural_layout` (1-2), :mod:`~flatlands.scenes.procedural_rooms`
(3-4), :mod:`~flatlands.scenes.procedural_doors` (4-5),
:mod:`~flatlands.scenes.procedural_raster` (6-7) and
:mod:`~flatlands.scenes.procedural_furniture` (8).

World frame (that of :mod:`flatlands.scenes.scene`): the building's bounding box spans
``[0, W] x [0, H]`` metres; ``origin_m`` (the raster's bottom-left corner) lies the
exterior wall and ``margin_m`` further out, at ``(-p, -p)`` with ``p`` rounded up to whole
cells. ``seed`` and ``index`` are non-negative integers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy import ndimage

from flatlands.scenes.procedural_doors import open_plan_openings, place_doors
from flatlands.scenes.procedural_furniture import (
    FULL_HEIGHT_M,
    MAX_POCKET_M2,
    FurnitureItem,
    PlanRaster,
    furnish_plan,
)
from flatlands.scenes.procedural_layout import home_outline, office_outline
from flatlands.scenes.procedural_params import (
    DOORS,
    FURNISHING,
    HOME_PLAN,
    KIND_PARAMS,
    KINDS,
    OFFICE_PLAN,
    ROOM_TYPING,
    SHAPES,
    SMALL_ROOM_M2,
    KindParams,
)
from flatlands.scenes.procedural_plan import (
    SNAP_M,
    CornerCut,
    Notch,
    Plan,
    PlanRoom,
    Rect,
    WallGap,
    uniform,
)
from flatlands.scenes.procedural_raster import (
    Grid,
    cut_building_corners,
    cut_gap,
    mark_clearance,
    notch_room_corners,
    rasterise_plan,
)
from flatlands.scenes.procedural_rooms import (
    adjacency,
    assign_room_types,
    group_rooms,
    group_types,
    non_rectangular_groups,
)
from flatlands.scenes.scene import BEVScene, SceneMetadata

__all__ = [
    "KINDS",
    "KIND_PARAMS",
    "MAX_ATTEMPTS",
    "PROFILES",
    "SMALL_ROOM_M2",
    "SNAP_M",
    "SOURCE_NAME",
    "CornerCut",
    "FurnitureItem",
    "KindParams",
    "Notch",
    "PlanRoom",
    "ProceduralConfig",
    "ProceduralLayout",
    "Rect",
    "WallGap",
    "generate_scene",
    "generate_scene_with_layout",
    "kind_params_of",
    "profile_config",
]

SOURCE_NAME: str = "Procedural"
"""``SceneMetadata.source`` of every procedural scene."""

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
        home_room_scale: factor on the target room area of apartments and houses
            (:attr:`KindParams.room_area_m2`).
        home_min_side_extra_m: added to the smallest room side of apartments and houses,
            metres.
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
    home_room_scale: float = 1.0
    home_min_side_extra_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kind_weights", "interior_wall_m", "exterior_wall_m", "door_width_m",
                     "furnish_level"):  # JSON gives lists
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not self.home_room_scale > 0 or self.home_min_side_extra_m < 0:
            raise ValueError("home_room_scale must be > 0 and home_min_side_extra_m >= 0, got "
                             f"{self.home_room_scale} and {self.home_min_side_extra_m}")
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


PROFILES: dict[str, dict[str, Any]] = {
    "default": {},
    "real": {"kind_weights": (0.2, 0.6, 0.2), "empty_prob": 0.35, "furnish_level": (0.1, 0.6),
             "home_room_scale": 1.5, "home_min_side_extra_m": 0.4},
}
"""Named generator settings, as :class:`ProceduralConfig` fields that differ from the
defaults. ``default`` is the embedded data set; ``real`` moves the layout statistics towards
the real maps (``benchmarks/bench_procedural_stats.py --profile real``): more offices, fewer
furnished rooms, 1.5 x larger rooms with sides 0.4 m longer in homes, so the median room
is 16.5 m² (default 11.3; IPA 14.4), 4.4 rooms per 100 m² (8.2; IPA 3.4), floor prevalence
in 10 m windows 0.89 (0.83; KTH 0.91, IPA 0.90) and obstacle fraction 0.13 (0.19; 0.09,
0.11), measured on 60 scenes of seed 0."""


def profile_config(name: str, **overrides: Any) -> ProceduralConfig:
    """The :class:`ProceduralConfig` of profile ``name`` (:data:`PROFILES`).

    Raises:
        ValueError: unknown profile (the message lists them).
    """
    if name not in PROFILES:
        raise ValueError(f"unknown procedural profile {name!r}; choose {', '.join(PROFILES)}")
    return ProceduralConfig(**{**PROFILES[name], **overrides})


def kind_params_of(kind: str, config: ProceduralConfig) -> KindParams:
    """The size and shape parameters of ``kind`` under ``config`` (homes' room sizes
    scaled by :attr:`ProceduralConfig.home_room_scale` and
    :attr:`ProceduralConfig.home_min_side_extra_m`)."""
    params = KIND_PARAMS[kind]
    if kind == "office" or (config.home_room_scale == 1.0
                            and config.home_min_side_extra_m == 0.0):
        return params
    low, high = params.room_area_m2
    return dataclasses.replace(
        params, room_area_m2=(low * config.home_room_scale, high * config.home_room_scale),
        min_side_m=params.min_side_m + config.home_min_side_extra_m)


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
        corner_cuts: cut building corners (``(corner, style, size_m)``).
        notches: wall blocks and diagonal corners (``(style, x0, y0, x1, y1)``).
        furniture: placed items.
        interior_wall_m, exterior_wall_m: wall thicknesses, metres.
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
    corner_cuts: list[CornerCut]
    notches: list[Notch]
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


class _Realised(NamedTuple):
    """A rasterised, furnished plan: bottom-up ``(rows, cols)`` layers (bool floor,
    float32 height in metres, bool validity), their grid and the layout."""

    floor: np.ndarray
    height: np.ndarray
    valid: np.ndarray
    grid: Grid
    layout: ProceduralLayout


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
    resolution_m = float(config.resolution_m)
    kind = KINDS[int(rng.choice(len(KINDS), p=np.asarray(config.kind_weights) /
                                np.sum(config.kind_weights)))]
    # Interior walls: an even number of cells (a centred band); exterior: whole cells.
    two_cells = 2 * resolution_m
    interior_wall_m = max(two_cells, round(uniform(rng, config.interior_wall_m) / two_cells)
                          * two_cells)
    exterior_wall_m = max(interior_wall_m / 2 + resolution_m,
                          round(uniform(rng, config.exterior_wall_m) / resolution_m)
                          * resolution_m)
    empty = bool(furniture_rng.random() < config.empty_prob) or not config.furnish
    level = 0.0 if empty else uniform(furniture_rng, config.furnish_level)
    chair_style = "legs" if furniture_rng.random() < FURNISHING.legs_chair_prob else "solid"

    realised: _Realised | None = None
    for attempt in range(MAX_ATTEMPTS):
        plan = _draw_plan(rng, kind, config, interior_wall_m, exterior_wall_m)
        last = attempt == MAX_ATTEMPTS - 1
        if plan.unreached and not last:
            continue
        realised = _realise_plan(plan, config, rng, furniture_rng, level, chair_style, last)
        if realised is not None:
            break
    assert realised is not None  # the last attempt always returns
    layout, grid = realised.layout, realised.grid
    layout.attempts = attempt + 1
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
        floor=np.ascontiguousarray(realised.floor[::-1]),
        height=np.ascontiguousarray(realised.height[::-1]),
        valid=np.ascontiguousarray(realised.valid[::-1]),
        resolution_m=resolution_m,
        origin_m=(float(grid.origin_x), float(grid.origin_y)),
        metadata=SceneMetadata(source=SOURCE_NAME, scene_id=f"proc_{seed}_{index:06d}",
                               extra=extra),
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


def _draw_plan(rng: np.random.Generator, kind: str, config: ProceduralConfig,
               interior_wall_m: float, exterior_wall_m: float) -> Plan:
    """Steps 1-5: outline, room types, merges, openings and doors (plan metres)."""
    kind_params = kind_params_of(kind, config)
    if kind == "office":
        outline = office_outline(rng, kind_params, OFFICE_PLAN)
    else:
        outline = home_outline(rng, kind_params, HOME_PLAN)
    rooms = outline.rooms
    walls = adjacency(rooms, ROOM_TYPING.min_shared_wall_m)
    merges = assign_room_types(kind, rooms, walls, rng, kind_params, ROOM_TYPING)
    n_groups = group_rooms(rooms, merges)
    openings = open_plan_openings(rooms, walls, merges, rng, interior_wall_m, DOORS)
    doors = place_doors(rooms, n_groups, walls, rng, config.door_width_m, interior_wall_m,
                        kind_params, DOORS)
    return Plan(kind=kind, footprint=outline.footprint, width_m=outline.width_m,
                height_m=outline.height_m, rooms=rooms, n_groups=n_groups, doors=doors.doors,
                openings=openings, unreached=doors.unreached, interior_wall_m=interior_wall_m,
                exterior_wall_m=exterior_wall_m)


def _realise_plan(plan: Plan, config: ProceduralConfig, rng: np.random.Generator,
                  furniture_rng: np.random.Generator, level: float, chair_style: str,
                  last: bool) -> _Realised | None:
    """Steps 6-8: raster, gaps, corner shapes, furniture and the final floor check.

    Returns None when the floor falls apart into pieces larger than a pocket (the plan is
    then redrawn), unless ``last``: then the smaller pieces are filled.
    """
    kind_params = kind_params_of(plan.kind, config)
    resolution_m = float(config.resolution_m)
    thickness = plan.interior_wall_m
    grid, layers = rasterise_plan(plan, resolution_m, config.margin_m)
    cuts = cut_building_corners(plan, grid, layers, rng, kind_params.corner_cut_prob, SHAPES)
    for gap in plan.openings:
        cut_gap(layers, grid, gap, gap.rooms[0] + 1, thickness)
        mark_clearance(layers, grid, gap, DOORS.opening_clearance_m,
                       DOORS.opening_clearance_along_m, thickness)
    for door in plan.doors:
        cut_gap(layers, grid, door, 0, thickness)
        mark_clearance(layers, grid, door, DOORS.door_clearance_m,
                       DOORS.door_clearance_along_m, thickness)
    layers.room[layers.wall | ~layers.inside] = 0
    notches = notch_room_corners(plan, grid, layers, rng, kind_params.notch_prob, SHAPES)
    for group in plan.unreached:  # last attempt only: fill the rooms no door reaches
        layers.wall |= layers.room == group + 1
    floor = layers.inside & ~layers.wall & layers.valid
    layers.room[~floor] = 0
    height = np.where(layers.wall & layers.valid, np.float32(FULL_HEIGHT_M),
                      np.float32(0)).astype(np.float32)
    raster = PlanRaster(floor=floor, height=height, room=layers.room, keepout=layers.keepout,
                        reserved=np.zeros_like(floor), clearance=np.zeros_like(floor),
                        resolution_m=resolution_m, origin_m=(grid.origin_x, grid.origin_y))
    furniture: list[FurnitureItem] = []
    if level > 0:
        furniture = furnish_plan(raster, plan, grid, furniture_rng, level, chair_style,
                                 FURNISHING)
    if not _keep_main_floor(raster, fill_large=last):
        return None
    layout = ProceduralLayout(
        kind=plan.kind, footprint=plan.footprint, rooms=plan.rooms,
        group_types=group_types(plan.rooms, plan.n_groups), doors=plan.doors,
        openings=plan.openings, corner_cuts=cuts, notches=notches, furniture=furniture,
        interior_wall_m=thickness, exterior_wall_m=plan.exterior_wall_m,
        furnish_level=level, walled_up=len(plan.unreached),
        non_rectangular=non_rectangular_groups(plan, cuts, notches))
    return _Realised(raster.floor, raster.height, layers.valid, grid, layout)


def _keep_main_floor(raster: PlanRaster, fill_large: bool) -> bool:
    """Make the floor one 4-connected component by filling (full height) every piece but
    the largest. Pieces over :data:`MAX_POCKET_M2` are filled only if ``fill_large``;
    otherwise returns False and leaves the raster as it is."""
    pieces, n = ndimage.label(raster.floor)
    if n > 1:
        sizes = np.bincount(pieces.ravel())
        sizes[0] = 0
        main = int(sizes.argmax())
        others = (pieces > 0) & (pieces != main)
        largest_other_m2 = sizes[np.unique(pieces[others])].max() * raster.resolution_m**2
        if largest_other_m2 > MAX_POCKET_M2 and not fill_large:
            return False
        raster.floor[others] = False
        raster.height[others] = FULL_HEIGHT_M
    return True
