"""Procedural scenes: determinism, scene checks, one connected floor, doorways measured in
the raster, rooms recovered by closing the doors, furniture heights per kind,
non-rectangular rooms, and a layout that furniture never changes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import ndimage

from flatlands.scenes.procedural import (
    KINDS,
    ProceduralConfig,
    generate_scene,
    generate_scene_with_layout,
)
from flatlands.scenes.procedural_furniture import FURNITURE_HEIGHTS_M, SEAT_HEIGHT_M
from flatlands.scenes.procedural_params import (
    DOORS,
    FURNISHING,
    HOME_PLAN,
    KIND_PARAMS,
    OFFICE_PLAN,
    ROOM_TYPING,
    SHAPES,
)
from flatlands.scenes.procedural_plan import PlanRoom, Rect, UnionFind, shared_wall
from flatlands.scenes.procedural_raster import Grid
from flatlands.scenes.procedural_rooms import adjacency
from flatlands.scenes.scene import ROBOT_CEILING_M

N_SCENES = 30
SEED = 11
BARE = ProceduralConfig(furnish=False)


@pytest.fixture(scope="module")
def furnished():
    return [generate_scene_with_layout(i, SEED) for i in range(N_SCENES)]


@pytest.fixture(scope="module")
def bare():
    return [generate_scene_with_layout(i, SEED, BARE) for i in range(N_SCENES)]


def test_same_seed_and_index_give_identical_scenes():
    first, second = generate_scene(5, 3), generate_scene(5, 3)
    for name in ("floor", "height", "valid"):
        assert np.array_equal(getattr(first, name), getattr(second, name))
    assert first.origin_m == second.origin_m
    assert first.metadata == second.metadata
    # Scenes do not depend on which others were generated before.
    generate_scene(4, 3)
    assert np.array_equal(generate_scene(5, 3).floor, first.floor)
    for other in (generate_scene(6, 3), generate_scene(5, 4)):
        assert other.floor.shape != first.floor.shape or not np.array_equal(
            other.floor, first.floor)


def test_scenes_pass_the_check_with_their_metadata(furnished):
    kinds = set()
    for index, (scene, layout) in enumerate(furnished):
        scene.check()
        meta = scene.metadata
        assert meta.source == "Procedural"
        assert meta.scene_id == f"proc_{SEED}_{index:06d}"
        assert scene.resolution_m == 0.02
        assert meta.extra["kind"] == layout.kind in KINDS
        assert meta.extra["rooms"] == layout.n_groups >= 2
        assert meta.extra["doors"] == len(layout.doors) == len(meta.extra["door_segments"])
        assert meta.extra["furniture"] == len(layout.furniture)
        assert layout.walled_up == 0
        assert json.loads(json.dumps(meta.extra)) == meta.extra
        kinds.add(layout.kind)
    assert kinds == set(KINDS)


def test_walls_separate_floor_from_the_outside(furnished):
    for scene, _ in furnished:
        # Every valid non-floor cell is an obstacle (no holes), walls are full height.
        assert (scene.height[scene.valid & ~scene.floor] > 0).all()
        assert scene.height.max() == pytest.approx(ROBOT_CEILING_M)
        # No floor cell touches an invalid one: the exterior wall lies in between.
        grown = ndimage.binary_dilation(scene.floor)
        assert not (grown & ~scene.valid).any()
        # The raster's border (the margin outside the building) is invalid.
        assert not scene.valid[[0, -1], :].any() and not scene.valid[:, [0, -1]].any()


def test_floor_is_one_connected_component(furnished, bare):
    for scene, _ in furnished + bare:
        _, n = ndimage.label(scene.floor)
        assert n == 1, scene.metadata.scene_id


def close_door(scene, floor, segment, reach_m):
    """Set to non-floor the cells whose centres lie within ``reach_m`` across a door
    segment (``[x0, y0, x1, y1]`` on the wall centre line)."""
    x0, y0, x1, y1 = segment
    if y0 == y1:
        lo_x, hi_x, lo_y, hi_y = x0, x1, y0 - reach_m, y0 + reach_m
    else:
        lo_x, hi_x, lo_y, hi_y = x0 - reach_m, x0 + reach_m, y0, y1
    (r_top, c_lo), (r_bottom, c_hi) = scene.cell_of(lo_x, hi_y), scene.cell_of(hi_x, lo_y)
    rows = np.arange(r_top, r_bottom + 1)[:, None]
    cols = np.arange(c_lo, c_hi + 1)[None, :]
    xs, ys = scene.cell_centre(rows, cols)
    inside = (xs >= lo_x) & (xs <= hi_x) & (ys >= lo_y) & (ys <= hi_y)
    floor[rows, cols] &= ~inside


def test_doorways_are_realistic_open_and_flanked_by_wall(furnished):
    n_doors = 0
    for scene, layout in furnished:
        res = scene.resolution_m
        t = layout.interior_wall_m
        for x0, y0, x1, y1 in scene.metadata.extra["door_segments"]:
            along_x = y0 == y1
            width = (x1 - x0) if along_x else (y1 - y0)
            assert 0.7 - 1e-9 <= width <= 1.2 + 1e-9
            steps = np.arange(res, width - res, res / 2)
            xs = x0 + steps if along_x else np.full_like(steps, x0)
            ys = np.full_like(steps, y0) if along_x else y0 + steps
            floor, _, _ = scene.lookup(xs, ys)
            assert floor.all()
            # 0.06 m beyond either end along the wall: full-height obstacle.
            for end, sign in ((x0, -1), (x1, 1)) if along_x else ((y0, -1), (y1, 1)):
                px, py = (end + sign * 0.06, y0) if along_x else (x0, end + sign * 0.06)
                f, h, v = scene.lookup(np.array([px]), np.array([py]))
                assert v[0] and not f[0] and h[0] == pytest.approx(ROBOT_CEILING_M)
            # Clear floor on both sides of the door (the clearance zone).
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            off = t / 2 + 0.3
            pts = ([cx, cx], [cy - off, cy + off]) if along_x else ([cx - off, cx + off],
                                                                      [cy, cy])
            assert scene.lookup(np.array(pts[0]), np.array(pts[1]))[0].all()
            # Measured in the raster: the run of floor cells along the wall line.
            row, col = scene.cell_of(cx, cy)
            line = scene.floor[row, :] if along_x else scene.floor[:, col]
            centre = col if along_x else row
            lo = centre
            while line[lo - 1]:
                lo -= 1
            hi = centre
            while line[hi + 1]:
                hi += 1
            assert abs((hi - lo + 1) * res - width) <= 2 * res
            n_doors += 1
    assert n_doors > 3 * N_SCENES


def closed_rooms(scene, layout):
    """Floor components once every doorway's wall band is closed (4-connected)."""
    floor = scene.floor.copy()
    for segment in scene.metadata.extra["door_segments"]:
        close_door(scene, floor, segment, layout.interior_wall_m / 2 + scene.resolution_m)
    return ndimage.label(floor)


def test_closing_the_doors_separates_exactly_the_rooms(bare):
    for scene, layout in bare:
        _, n = closed_rooms(scene, layout)
        assert n == layout.n_groups == scene.metadata.extra["rooms"], scene.metadata.scene_id


def test_non_rectangular_rooms_occur(bare):
    with_odd_room, cut_corners, notched = 0, 0, 0
    for scene, layout in bare:
        labels, _ = closed_rooms(scene, layout)
        boxes = ndimage.find_objects(labels)
        areas = np.bincount(labels.ravel())[1:]
        fill = [areas[k] / ((b[0].stop - b[0].start) * (b[1].stop - b[1].start))
                for k, b in enumerate(boxes)]
        with_odd_room += min(fill) < 0.95
        cut_corners += bool(layout.corner_cuts)
        notched += bool(layout.notches)
        for corner, _, _ in layout.corner_cuts:
            # The building's bounding-box corner itself lies outside the cut wall.
            x = 0.05 if corner.endswith("W") else max(r.rect.x1 for r in layout.rooms) - 0.05
            y = 0.05 if corner.startswith("S") else max(r.rect.y1 for r in layout.rooms) - 0.05
            assert not scene.lookup(np.array([x]), np.array([y]))[2][0]
    assert with_odd_room >= N_SCENES // 3
    assert cut_corners >= 2 and notched >= 2


def test_corridors_and_open_plan_occur(bare):
    types = [set(t) for _, layout in bare for t in layout.group_types]
    assert any({"corridor"} <= t for t in types) and any({"hallway"} <= t for t in types)
    assert any({"kitchen", "living"} <= t for t in types)  # an open-plan kitchen-living
    assert sum(len(layout.openings) > 0 for _, layout in bare) >= N_SCENES // 3


# Height ranges the issue asks for, in metres (independent of the catalogue).
EXPECTED_HEIGHTS = {
    "bed": (0.40, 0.60), "table": (0.70, 0.80), "desk": (0.70, 0.80),
    "meeting_table": (0.70, 0.80), "counter": (0.85, 0.95), "chair": (0.40, 0.50),
    "sofa": (0.80, 0.90), "wardrobe": (1.25, 1.25), "shelf": (1.25, 1.25),
    "pillar": (1.25, 1.25), "fridge": (1.25, 1.25),
}


def test_furniture_heights_match_their_kinds(furnished):
    seen = set()
    for scene, layout in furnished:
        res = scene.resolution_m
        for item in layout.furniture:
            lo, hi = FURNITURE_HEIGHTS_M[item.kind]
            assert lo - 1e-6 <= item.height_m <= hi + 1e-6
            if item.kind in EXPECTED_HEIGHTS:
                e_lo, e_hi = EXPECTED_HEIGHTS[item.kind]
                assert e_lo - 1e-6 <= item.height_m <= e_hi + 1e-6, item
            seen.add(item.kind)
            cx, cy = (item.x0 + item.x1) / 2, (item.y0 + item.y1) / 2
            if item.style in ("box", "disc"):
                if item.style == "box":
                    xs, ys = np.meshgrid(np.linspace(item.x0 + res, item.x1 - res, 5),
                                         np.linspace(item.y0 + res, item.y1 - res, 5))
                else:
                    xs, ys = np.array([cx]), np.array([cy])
                floor, height, _ = scene.lookup(xs, ys)
                assert not floor.any()
                assert np.allclose(height, item.height_m, atol=1e-4), item
            elif item.style == "legs":
                floor, height, _ = scene.lookup(np.array([item.x0 + res / 2, cx]),
                                                np.array([item.y0 + res / 2, cy]))
                assert height[0] == pytest.approx(item.height_m, abs=1e-4)
                assert floor[1]  # between the legs the floor shows
            else:  # sofa / armchair: back strip along the wall, seat in front
                assert SEAT_HEIGHT_M[0] - 1e-6 <= item.seat_height_m <= SEAT_HEIGHT_M[1] + 1e-6
                back = {"S": (cx, item.y0 + res), "N": (cx, item.y1 - res),
                        "W": (item.x0 + res, cy), "E": (item.x1 - res, cy)}[item.back]
                front = {"S": (cx, item.y1 - res), "N": (cx, item.y0 + res),
                         "W": (item.x1 - res, cy), "E": (item.x0 + res, cy)}[item.back]
                _, height, _ = scene.lookup(np.array([back[0], front[0]]),
                                            np.array([back[1], front[1]]))
                assert height == pytest.approx([item.height_m, item.seat_height_m], abs=1e-4)
            if item.kind == "bed":
                long, short = sorted((item.x1 - item.x0, item.y1 - item.y0), reverse=True)
                assert 1.8 - res <= long <= 2.0 + res and 0.9 - res <= short <= 1.8 + res
    assert {"bed", "wardrobe", "sofa", "counter", "chair", "shelf", "pillar"} <= seen
    assert seen & {"table", "meeting_table"} and "desk" in seen


def test_furniture_only_removes_floor(furnished, bare):
    for (scene, _), (empty, empty_layout) in zip(furnished, bare, strict=True):
        assert np.array_equal(scene.valid, empty.valid)
        assert not (scene.floor & ~empty.floor).any()
        walls = empty.valid & ~empty.floor
        assert np.allclose(scene.height[walls], ROBOT_CEILING_M)
        assert scene.metadata.extra["door_segments"] == empty.metadata.extra["door_segments"]
        assert len(empty_layout.furniture) == 0


def test_some_scenes_are_left_unfurnished_and_others_are_cluttered(furnished):
    levels = np.array([layout.furnish_level for _, layout in furnished])
    counts = np.array([len(layout.furniture) for _, layout in furnished])
    assert (levels == 0).any() and (counts[levels == 0] == 0).all()
    assert counts.max() >= 30


def test_other_resolution():
    config = ProceduralConfig(resolution_m=0.05)
    for index in range(4):
        scene = generate_scene(index, SEED, config)
        scene.check()
        assert scene.resolution_m == 0.05
        assert ndimage.label(scene.floor)[1] == 1
        fine = generate_scene(index, SEED)
        assert scene.floor_area_m2 == pytest.approx(fine.floor_area_m2, rel=0.15)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="kind_weights"):
        ProceduralConfig(kind_weights=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="door_width_m"):
        ProceduralConfig(door_width_m=(1.2, 0.7))
    with pytest.raises(ValueError, match="resolution_m"):
        ProceduralConfig(resolution_m=0.0)


def test_kind_weights_select_the_kind():
    offices = ProceduralConfig(kind_weights=(0.0, 1.0, 0.0))
    assert {generate_scene(i, SEED, offices).metadata.extra["kind"] for i in range(4)} == {
        "office"}


def test_parameters_are_consistent():
    for kind in KINDS:
        assert sum(KIND_PARAMS[kind].shape_probs.values()) == pytest.approx(1.0)
    cumulative = [c for c, _ in OFFICE_PLAN.room_widths_m]
    assert cumulative == sorted(cumulative) and cumulative[-1] == 1.0
    for params in (*KIND_PARAMS.values(), HOME_PLAN, OFFICE_PLAN, ROOM_TYPING, DOORS, SHAPES,
                   FURNISHING):
        for f in dataclasses.fields(params):
            value = getattr(params, f.name)
            if f.name.endswith("_prob"):
                assert 0 <= value <= 1, f.name
            elif isinstance(value, tuple) and len(value) == 2 and \
                    all(isinstance(v, int | float) for v in value):
                assert value[0] <= value[1], f.name  # a (low, high) range


def test_shared_walls_and_adjacency():
    left, right, above = Rect(0, 0, 3, 2), Rect(3, 0.5, 5, 4), Rect(0, 2, 1, 3)
    wall = shared_wall(left, right)
    assert (wall.axis, wall.line, wall.lo, wall.hi) == ("y", 3, 0.5, 2) and wall.length == 1.5
    assert shared_wall(left, above).axis == "x"
    assert shared_wall(right, above) is None
    walls = adjacency([PlanRoom(left), PlanRoom(right), PlanRoom(above)], min_length_m=1.2)
    assert set(walls) == {(0, 1)}  # the 1 m wall to ``above`` is too short


def test_union_find_roots_are_smallest_members():
    sets = UnionFind(5)
    sets.union(3, 1)
    sets.union(4, 3)
    assert [sets.find(k) for k in range(5)] == [0, 1, 2, 1, 1]


def test_grid_takes_cells_by_their_centres():
    grid = Grid((-0.1, -0.1), (10, 20), 0.05)
    # Cell i has its centre at -0.1 + (i + 0.5) 0.05: [0, 0.1) holds centres of cells 2, 3.
    assert grid.span(0.0, 0.1, "x") == (2, 4)
    assert grid.box(0.0, 0.0, 0.1, 0.3) == (slice(2, 8), slice(2, 4))
    assert grid.span(-1.0, 5.0, "y") == (0, 10)  # clipped to the raster
