"""ZInD floor plans (``zind_data.json``, Zillow Indoor Dataset) as BEV scenes, one per floor.

The parts of the file used here (coordinates are unitless "floor plan coordinates")::

    scale_meters_per_coordinate: {floor_XX: float | null}
    redraw: {floor_XX: {room_YY: {vertices: [[x, y], ...],       # final, cleaned plan
                                  doors: [[[x, y], [x, y]], ...],  # left/right ends
                                  windows: [[[x, y], [x, y]], ...], pins: ...}}}
    merger: {floor_XX: {complete_room_A: {partial_room_B: {pano_C: {
        is_inside: bool, is_primary: bool,
        floor_plan_transformation: {translation: [x, y], rotation: deg, scale: s},
        layout_complete | layout_raw: {vertices: [[x, y], ...],    # pano-local
                                       doors | windows | openings:
                                           [left, right, [z_bottom, z_top]] * n,
                                       internal: [[[x, y], ...], ...]}}}}}}

A pano-local point ``p`` (row vector) goes to floor plan coordinates as
``p @ [[cos r, sin r], [-sin r, cos r]] * scale + translation`` (``r`` the rotation in
degrees), and the panorama centre is the local origin, i.e. ``translation``. Redraw and
merger geometry share the floor plan frame (ZInD aligns both to the floor plan image with
one transformation), so panorama positions serve as camera candidates for either.

Geometry per floor: ``redraw`` rooms when the floor has them (``geometry="auto"``), else
``merger``: per complete room the ``layout_complete`` of its first panorama that has one,
falling back to the ``layout_raw`` of its partial rooms' primary panoramas
(``merger_layout="raw"`` uses the raw layouts throughout).

World frame: metres, ``x = s * u`` and ``y = -s * v`` for floor plan coordinates
``(u, v)`` and ``s = scale_meters_per_coordinate`` of the floor. ZInD draws ``v``
downwards (image rows); flipping it keeps the plan the right way round in our y-up
frame (``flip_y=False`` keeps ``y = s * v``, a mirror image).

Rasterisation (:func:`rasterise_floor_plan`), on cells of ``resolution_m``:

- rooms (the union of the room polygons) are floor;
- walls are full-height obstacles: thick segments of ``wall_thickness_m`` centred on every
  room edge, with round caps so corners close;
- outside every room, cells within ``exterior_margin_m`` of a room are full-height
  obstacles too: room polygons trace the inner faces of walls, so this closes the wall
  between neighbouring rooms (merger layouts leave the wall's thickness as a gap) and
  gives outer walls their outside face. Beyond that margin is the unmapped exterior:
  invalid;
- doors and openings cut gaps: cells whose projection falls on the door segment and that
  lie within ``door_reach_m`` of it (flat caps, default: through the wall and the
  exterior margin) become floor when they were wall or margin, so the rooms on both sides
  connect. Windows stay wall;
- ``internal`` polygons of complete layouts (kitchen islands, pillars) are full-height
  obstacles.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.polygons import (
    SceneGrid,
    fill_polygons,
    polygon_signed_area,
    ring_edges,
    thick_segments,
)
from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

GEOMETRIES: tuple[str, ...] = ("auto", "redraw", "merger")
MERGER_LAYOUTS: tuple[str, ...] = ("complete", "raw")


@dataclass
class ZindConfig:
    """How ZInD floor plans become scenes (the module doc describes each step).

    Attributes:
        source: source name recorded in the scene metadata.
        resolution_m: side of one scene cell, metres.
        wall_thickness_m: thickness of the walls drawn on room edges, metres.
        exterior_margin_m: outside every room, cells this close to a room are walls.
        door_reach_m: half-depth of the door/opening cuts; ``None``: the larger of half
            the wall thickness and the exterior margin, plus one cell.
        geometry: ``auto`` (redraw when present, else merger), ``redraw`` or ``merger``.
        merger_layout: merger room shapes from ``complete`` or ``raw`` layouts.
        obstacle_height_m: height of every wall and internal obstacle (2D plans have no
            heights: the full 1.25 m by default).
        flip_y: world ``y = -s * v`` (True) or ``y = s * v``.
        pad_m: invalid border added around the plan's extent, metres.
        inside_panoramas_only: camera candidates only from panoramas marked
            ``is_inside`` (those taken inside the annotated room).
        skip_unscaled_floors: skip floors whose scale is null instead of raising (a file
            whose floors are all unscaled still raises).
    """

    source: str = "ZInD"
    resolution_m: float = 0.02
    wall_thickness_m: float = 0.10
    exterior_margin_m: float = 0.15
    door_reach_m: float | None = None
    geometry: str = "auto"
    merger_layout: str = "complete"
    obstacle_height_m: float = ROBOT_CEILING_M
    flip_y: bool = True
    pad_m: float = 0.5
    inside_panoramas_only: bool = True
    skip_unscaled_floors: bool = False

    def reach_m(self) -> float:
        """Half-depth of the door cuts, metres."""
        if self.door_reach_m is not None:
            return float(self.door_reach_m)
        return max(self.wall_thickness_m / 2, self.exterior_margin_m) + self.resolution_m


def _empty_segments() -> np.ndarray:
    return np.zeros((0, 2, 2), dtype=np.float64)


@dataclass
class FloorPlan:
    """One floor's plan in world metres (any 2D floor plan source can fill one).

    Attributes:
        rooms: room polygons, each float ``(N_i, 2)`` world ``(x, y)`` vertices.
        doors: float ``(D, 2, 2)`` door segments (two ends) on room edges.
        openings: float ``(O, 2, 2)`` wall openings (passages without a door).
        windows: float ``(W, 2, 2)`` window segments (they stay wall).
        internal: obstacle polygons inside rooms, each ``(N_j, 2)``.
        panoramas: float ``(P, 2)`` world positions of capture points.
        geometry: where the rooms came from (e.g. ``redraw``, ``merger``).
    """

    rooms: list[np.ndarray]
    doors: np.ndarray = field(default_factory=_empty_segments)
    openings: np.ndarray = field(default_factory=_empty_segments)
    windows: np.ndarray = field(default_factory=_empty_segments)
    internal: list[np.ndarray] = field(default_factory=list)
    panoramas: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    geometry: str = "redraw"


def _check_config(config: ZindConfig, where: Path) -> None:
    if not (math.isfinite(config.resolution_m) and config.resolution_m > 0):
        raise FlatLandsDataError(where, f"resolution {config.resolution_m} m is not positive")
    for name in ("wall_thickness_m", "exterior_margin_m", "pad_m"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0):
            raise FlatLandsDataError(where, f"{name} {value} must be >= 0")
    if config.geometry not in GEOMETRIES:
        raise FlatLandsDataError(where, f"geometry {config.geometry!r} not in {GEOMETRIES}")
    if config.merger_layout not in MERGER_LAYOUTS:
        raise FlatLandsDataError(
            where, f"merger_layout {config.merger_layout!r} not in {MERGER_LAYOUTS}")
    if not 0.0 < config.obstacle_height_m <= ROBOT_CEILING_M:
        raise FlatLandsDataError(where, f"obstacle height {config.obstacle_height_m} m "
                                        f"outside (0, {ROBOT_CEILING_M}]")


class _FloorReader:
    """Reads one floor's fields, raising errors that name the file and the floor."""

    def __init__(self, path: Path, floor: str, scale_m: float, flip_y: bool) -> None:
        self.path, self.floor, self.scale_m = path, floor, scale_m
        self.axes = np.array([scale_m, -scale_m if flip_y else scale_m])

    def error(self, rule: str) -> FlatLandsDataError:
        return FlatLandsDataError(self.path, f"floor {self.floor}: {rule}")

    def points(self, value: Any, what: str, minimum: int = 1) -> np.ndarray:
        """A list of ``[x, y]`` numbers as float64 ``(N, 2)``."""
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise self.error(f"{what} is not a list of [x, y] points") from error
        if array.size == 0 and minimum == 0:
            return np.zeros((0, 2))
        if array.ndim != 2 or array.shape[1] != 2 or len(array) < minimum:
            raise self.error(f"{what} must be >= {minimum} [x, y] points, got shape "
                             f"{array.shape}")
        if not np.isfinite(array).all():
            raise self.error(f"{what} has non-finite coordinates")
        return array

    def to_world(self, plan_xy: np.ndarray) -> np.ndarray:
        """Floor plan coordinates ``(N, 2)`` to world metres ``(N, 2)``."""
        return plan_xy * self.axes

    def room(self, value: Any, what: str) -> np.ndarray:
        ring = self.points(value, what, minimum=3)
        if abs(polygon_signed_area(ring)) <= 0:
            raise self.error(f"{what} has zero area")
        return ring

    def segment_list(self, value: Any, what: str) -> np.ndarray:
        """Redraw doors/windows: a list of point lists (the two farthest points make the
        segment), or a flat ``[left, right, z-range] * n`` list as in layouts."""
        if value is None or (isinstance(value, list) and len(value) == 0):
            return _empty_segments()
        if not isinstance(value, list):
            raise self.error(f"{what} must be a list")
        if all(isinstance(v, list) and len(v) == 2 and all(
                isinstance(c, int | float) and not isinstance(c, bool) for c in v)
               for v in value):
            return self.triples(value, what)
        segments = []
        for index, entry in enumerate(value):
            ends = self.points(entry, f"{what}[{index}]", minimum=2)
            gaps = np.linalg.norm(ends[:, None, :] - ends[None, :, :], axis=-1)
            a, b = np.unravel_index(int(np.argmax(gaps)), gaps.shape)
            segments.append(ends[[a, b]])
        return np.stack(segments)

    def triples(self, value: Any, what: str) -> np.ndarray:
        """Layout windows/doors/openings: ``[left, right, [z_bottom, z_top]] * n``."""
        if value is None or (isinstance(value, list) and len(value) == 0):
            return _empty_segments()
        if not isinstance(value, list):
            raise self.error(f"{what} must be a list")
        flat = self.points(value, what)
        if len(flat) % 3 != 0:
            raise self.error(f"{what} must hold [left, right, z-range] triples, got "
                             f"{len(flat)} points")
        return np.stack([flat[0::3], flat[1::3]], axis=1)


def _transformation(reader: _FloorReader, pano: dict[str, Any], what: str
                    ) -> tuple[np.ndarray, float, np.ndarray]:
    """``(rotation matrix (2, 2), scale, translation (2,))`` of a pano's
    ``floor_plan_transformation``."""
    transformation = pano.get("floor_plan_transformation")
    if not isinstance(transformation, dict):
        raise reader.error(f"{what} has no floor_plan_transformation")
    try:
        translation = np.asarray(transformation["translation"], dtype=np.float64).reshape(2)
        rotation = math.radians(float(transformation["rotation"]))
        scale = float(transformation["scale"])
    except (KeyError, TypeError, ValueError) as error:
        raise reader.error(f"{what}: floor_plan_transformation needs translation [x, y], "
                           "rotation and scale") from error
    if not (np.isfinite(translation).all() and math.isfinite(rotation)
            and math.isfinite(scale) and scale > 0):
        raise reader.error(f"{what}: floor_plan_transformation is not finite/positive")
    c, s = math.cos(rotation), math.sin(rotation)
    return np.array([[c, s], [-s, c]]), scale, translation


def _to_plan(points: np.ndarray, transformation: tuple[np.ndarray, float, np.ndarray]
             ) -> np.ndarray:
    rotation, scale, translation = transformation
    return points.reshape(-1, 2) @ rotation * scale + translation


def _iter_panos(reader: _FloorReader, floor_data: Any
                ) -> Iterable[tuple[str, str, str, dict[str, Any]]]:
    if not isinstance(floor_data, dict):
        raise reader.error("merger floor must be a mapping of complete rooms")
    for complete_id, complete in floor_data.items():
        if not isinstance(complete, dict):
            raise reader.error(f"merger {complete_id} must be a mapping of partial rooms")
        for partial_id, partial in complete.items():
            if not isinstance(partial, dict):
                raise reader.error(f"merger {complete_id}/{partial_id} must map panoramas")
            for pano_id, pano in partial.items():
                if not isinstance(pano, dict):
                    raise reader.error(f"merger {complete_id}/{partial_id}/{pano_id} "
                                       "must be a mapping")
                yield complete_id, partial_id, pano_id, pano


def _merger_panoramas(reader: _FloorReader, floor_data: Any, inside_only: bool
                      ) -> np.ndarray:
    """World positions ``(P, 2)`` of the floor's panoramas (the local origins)."""
    positions = []
    for complete_id, partial_id, pano_id, pano in _iter_panos(reader, floor_data):
        if inside_only and pano.get("is_inside", True) is False:
            continue
        what = f"merger {complete_id}/{partial_id}/{pano_id}"
        positions.append(_to_plan(np.zeros(2), _transformation(reader, pano, what))[0])
    if not positions:
        return np.zeros((0, 2))
    return reader.to_world(np.asarray(positions))


def _layout_geometry(reader: _FloorReader, layout: Any, transformation: Any, what: str
                     ) -> tuple[np.ndarray, dict[str, np.ndarray], list[np.ndarray]]:
    """Room ring, wall elements and internal polygons of one layout, in plan coords."""
    if not isinstance(layout, dict):
        raise reader.error(f"{what} must be a mapping")
    ring = _to_plan(reader.room(layout.get("vertices"), f"{what}.vertices"), transformation)
    elements = {}
    for kind in ("doors", "windows", "openings"):
        segments = reader.triples(layout.get(kind) or [], f"{what}.{kind}")
        elements[kind] = _to_plan(segments, transformation).reshape(-1, 2, 2)
    internal = [_to_plan(reader.room(poly, f"{what}.internal[{i}]"), transformation)
                for i, poly in enumerate(layout.get("internal") or [])]
    return ring, elements, internal


def _merger_plan(reader: _FloorReader, floor_data: Any, merger_layout: str) -> FloorPlan:
    """Rooms, wall elements and internal polygons of a merger floor, world metres."""
    by_complete: dict[str, list[tuple[str, str, dict[str, Any]]]] = {}
    for complete_id, partial_id, pano_id, pano in _iter_panos(reader, floor_data):
        by_complete.setdefault(complete_id, []).append((partial_id, pano_id, pano))
    rooms: list[np.ndarray] = []
    internal: list[np.ndarray] = []
    elements: dict[str, list[np.ndarray]] = {"doors": [], "windows": [], "openings": []}

    def add(pano: dict[str, Any], key: str, what: str) -> None:
        transformation = _transformation(reader, pano, what)
        ring, wdo, inner = _layout_geometry(reader, pano[key], transformation,
                                            f"{what}.{key}")
        rooms.append(ring)
        internal.extend(inner)
        for kind, segments in wdo.items():
            elements[kind].append(segments)

    for complete_id, panos in by_complete.items():
        if merger_layout == "complete":
            complete = [(p, q, pano) for p, q, pano in panos if "layout_complete" in pano]
            if complete:
                partial_id, pano_id, pano = complete[0]
                add(pano, "layout_complete", f"merger {complete_id}/{partial_id}/{pano_id}")
                continue
        # Raw layouts: one per partial room, from its primary panorama when it has one.
        by_partial: dict[str, list[tuple[str, dict[str, Any]]]] = {}
        for partial_id, pano_id, pano in panos:
            if "layout_raw" in pano:
                by_partial.setdefault(partial_id, []).append((pano_id, pano))
        for partial_id, candidates in by_partial.items():
            primary = [c for c in candidates if c[1].get("is_primary")] or candidates
            pano_id, pano = primary[0]
            add(pano, "layout_raw", f"merger {complete_id}/{partial_id}/{pano_id}")

    def world_segments(kind: str) -> np.ndarray:
        if not elements[kind]:
            return _empty_segments()
        plan = np.concatenate(elements[kind]).reshape(-1, 2)
        return reader.to_world(plan).reshape(-1, 2, 2)

    return FloorPlan(rooms=[reader.to_world(r) for r in rooms],
                     doors=world_segments("doors"), openings=world_segments("openings"),
                     windows=world_segments("windows"),
                     internal=[reader.to_world(p) for p in internal], geometry="merger")


def _redraw_plan(reader: _FloorReader, floor_data: Any) -> FloorPlan:
    """Rooms, doors and windows of a redraw floor (redraw has no openings), world metres."""
    if not isinstance(floor_data, dict):
        raise reader.error("redraw floor must be a mapping of rooms")
    rooms, doors, windows = [], [], []
    for room_id, room in floor_data.items():
        if not isinstance(room, dict):
            raise reader.error(f"redraw {room_id} must be a mapping")
        rooms.append(reader.to_world(reader.room(room.get("vertices"),
                                                 f"redraw {room_id}.vertices")))
        for kind, out in (("doors", doors), ("windows", windows)):
            segments = reader.segment_list(room.get(kind), f"redraw {room_id}.{kind}")
            out.append(reader.to_world(segments.reshape(-1, 2)).reshape(-1, 2, 2))
    return FloorPlan(rooms=rooms,
                     doors=np.concatenate(doors) if doors else _empty_segments(),
                     windows=np.concatenate(windows) if windows else _empty_segments(),
                     geometry="redraw")


def rasterise_floor_plan(plan: FloorPlan, config: ZindConfig, metadata: SceneMetadata
                         ) -> BEVScene:
    """Turn a :class:`FloorPlan` (world metres) into a :class:`BEVScene`.

    The raster covers the plan's extent plus walls, exterior margin and ``pad_m``; layer
    rules are in the module doc. Panoramas on floor cells become ``camera_candidates``
    (float64 ``(M, 2)`` world metres), ``None`` when there are none.
    """
    if not plan.rooms:
        raise FlatLandsDataError(metadata.source_path or metadata.scene_id,
                                 "floor plan has no rooms")
    res = config.resolution_m
    half_wall = config.wall_thickness_m / 2
    vertices = np.concatenate(plan.rooms + plan.internal)
    grid = SceneGrid.covering(vertices.min(axis=0), vertices.max(axis=0), res,
                              pad_m=config.pad_m + max(half_wall, config.exterior_margin_m)
                              + config.reach_m() + res)
    # Nonzero winding over rings made counter-clockwise: the union of overlapping rooms.
    ccw = [r if polygon_signed_area(r) > 0 else r[::-1] for r in plan.rooms]
    rooms = fill_polygons(ccw, grid, rule="nonzero")
    walls = thick_segments(ring_edges(plan.rooms), half_wall, grid, caps="round")
    internal = np.zeros(grid.shape, dtype=bool)
    if plan.internal:
        internal = fill_polygons(
            [r if polygon_signed_area(r) > 0 else r[::-1] for r in plan.internal],
            grid, rule="nonzero")
        internal |= thick_segments(ring_edges(plan.internal), half_wall, grid, caps="round")
    outside = ~rooms
    if config.exterior_margin_m > 0 and rooms.any():
        # Distance (metres) from every outside cell centre to the nearest room cell centre.
        distance = ndimage.distance_transform_edt(outside) * res
        margin = outside & (distance <= config.exterior_margin_m)
    else:
        margin = np.zeros(grid.shape, dtype=bool)
    structure = walls | margin
    passages = np.concatenate([plan.doors.reshape(-1, 2, 2), plan.openings.reshape(-1, 2, 2)])
    cut = (thick_segments(passages, config.reach_m(), grid, caps="flat") & structure
           if len(passages) else np.zeros(grid.shape, dtype=bool))
    obstacle = (structure & ~cut) | internal
    floor = (rooms | cut) & ~obstacle
    valid = floor | obstacle
    height = np.where(obstacle, np.float32(config.obstacle_height_m),
                      np.float32(0.0)).astype(np.float32)
    scene = BEVScene(floor=floor, height=height, valid=valid, resolution_m=res,
                     origin_m=grid.origin_m, metadata=metadata)
    candidates = None
    if len(plan.panoramas):
        on_floor, _, _ = scene.lookup(plan.panoramas[:, 0], plan.panoramas[:, 1])
        if on_floor.any():
            candidates = np.asarray(plan.panoramas[on_floor], dtype=np.float64)
        metadata.extra["panoramas"] = len(plan.panoramas)
        metadata.extra["panoramas_on_floor"] = int(on_floor.sum())
    scene.camera_candidates = candidates
    return scene


def _house_id(path: Path) -> str:
    return path.parent.name if path.name == "zind_data.json" and path.parent.name \
        else path.stem


def _floor_scene_id(house: str, floor: str) -> str:
    return f"{house}_{floor}" if floor.startswith("floor_") else f"{house}_floor_{floor}"


def read_zind_json(json_path: str | Path) -> dict[str, Any]:
    """Parse ``zind_data.json``; raise :class:`FlatLandsDataError` naming the file when it
    is missing, not JSON, or not a mapping."""
    path = Path(json_path)
    if not path.is_file():
        raise FlatLandsDataError(path, "ZInD file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise FlatLandsDataError(path, f"not valid JSON: {error}") from error
    if not isinstance(data, dict):
        raise FlatLandsDataError(path, "top level must be a JSON object")
    return data


def load_zind_floor_plans(json_path: str | Path, config: ZindConfig | None = None
                          ) -> dict[str, tuple[FloorPlan, float]]:
    """Every floor's :class:`FloorPlan` (world metres) and scale (m per coordinate),
    keyed by floor name in sorted order.

    Raises:
        FlatLandsDataError: naming the file (and the floor): broken JSON, no
            ``scale_meters_per_coordinate``, a floor without a positive scale (unless
            ``skip_unscaled_floors``), a floor without rooms, malformed geometry.
    """
    config = config or ZindConfig()
    path = Path(json_path)
    _check_config(config, path)
    data = read_zind_json(path)
    scales = data.get("scale_meters_per_coordinate")
    if not isinstance(scales, dict):
        raise FlatLandsDataError(path, "no scale_meters_per_coordinate mapping")
    redraw = data.get("redraw") or {}
    merger = data.get("merger") or {}
    if not isinstance(redraw, dict) or not isinstance(merger, dict):
        raise FlatLandsDataError(path, "redraw and merger must be mappings of floors")
    floors = sorted(set(scales) | set(redraw) | set(merger))
    if not floors:
        raise FlatLandsDataError(path, "the file has no floors")
    plans: dict[str, tuple[FloorPlan, float]] = {}
    for floor in floors:
        scale = scales.get(floor)
        if scale is None:
            if config.skip_unscaled_floors:
                continue
            raise FlatLandsDataError(path, f"floor {floor}: no scale_meters_per_coordinate")
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not (
                math.isfinite(scale) and scale > 0):
            raise FlatLandsDataError(path, f"floor {floor}: scale_meters_per_coordinate "
                                           f"{scale!r} is not a positive number")
        reader = _FloorReader(path, floor, float(scale), config.flip_y)
        has_redraw = isinstance(redraw.get(floor), dict) and len(redraw[floor]) > 0
        has_merger = isinstance(merger.get(floor), dict) and len(merger[floor]) > 0
        use_redraw = config.geometry == "redraw" or (config.geometry == "auto" and has_redraw)
        if use_redraw and not has_redraw:
            raise reader.error("no rooms in redraw")
        if not use_redraw and not has_merger:
            raise reader.error("no rooms (neither redraw nor merger geometry)")
        plan = (_redraw_plan(reader, redraw[floor]) if use_redraw
                else _merger_plan(reader, merger[floor], config.merger_layout))
        if not plan.rooms:
            raise reader.error(f"no rooms in {plan.geometry}")
        if has_merger:
            plan.panoramas = _merger_panoramas(reader, merger[floor],
                                               config.inside_panoramas_only)
        plans[floor] = (plan, float(scale))
    if not plans:
        raise FlatLandsDataError(path, "no floor has a scale_meters_per_coordinate")
    return plans


def load_zind_scenes(json_path: str | Path, config: ZindConfig | None = None
                     ) -> list[BEVScene]:
    """Load a ZInD ``zind_data.json`` as one :class:`BEVScene` per floor.

    Args:
        json_path: the file; the house id is its folder's name (ZInD's layout
            ``<house>/zind_data.json``), or the file's stem for other names.
        config: rasterisation and geometry choices.

    Returns:
        Scenes in floor order, ``scene_id = "<house>_floor_<n>"``, ``camera_candidates``
        the panorama centres on floor (world metres) or ``None``.

    Raises:
        FlatLandsDataError: see :func:`load_zind_floor_plans`, and a floor whose raster
            has no floor cell.
    """
    config = config or ZindConfig()
    path = Path(json_path)
    house = _house_id(path)
    scenes = []
    for floor, (plan, scale) in load_zind_floor_plans(path, config).items():
        metadata = SceneMetadata(
            source=config.source, scene_id=_floor_scene_id(house, floor),
            source_path=str(path), floor_height_m=0.0,
            axis_transform="flip_y" if config.flip_y else "identity",
            extra={"floor": floor, "geometry": plan.geometry,
                   "scale_meters_per_coordinate": scale, "rooms": len(plan.rooms),
                   "doors": len(plan.doors), "windows": len(plan.windows),
                   "openings": len(plan.openings), "internal": len(plan.internal),
                   "wall_thickness_m": config.wall_thickness_m})
        scene = rasterise_floor_plan(plan, config, metadata)
        if not scene.floor.any():
            raise FlatLandsDataError(path, f"floor {floor}: empty floor after rasterising")
        scene.check()
        scenes.append(scene)
    return scenes
