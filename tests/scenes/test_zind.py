"""ZInD floor plans: hand-written redraw- and merger-style files, checked against the
closed-form floor area, door connectivity, windows, camera candidates and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.scene import ROBOT_CEILING_M
from flatlands.scenes.zind import ZindConfig, load_zind_scenes

SCALE = 2.5  # metres per floor plan coordinate
WALL = 0.10
RES = 0.03  # no cell centre falls on a wall face (no ties): faces sit at 0.01, 0.02 mod 0.03
# Two rooms sharing the edge u = 1.6 (plan coordinates): A is 4 m x 3 m, B is 3 m x 3 m.
ROOM_A = [[0.0, 0.0], [1.6, 0.0], [1.6, 1.2], [0.0, 1.2]]
ROOM_B = [[1.6, 0.0], [2.8, 0.0], [2.8, 1.2], [1.6, 1.2]]
DOOR = [[1.6, 0.4], [1.6, 0.76]]  # 0.9 m on the shared wall
WINDOW = [[0.0, 0.4], [0.0, 0.8]]  # 1 m on A's outer left wall
PANOS = {"A": [0.8, 0.6], "B": [2.2, 0.6]}
ROOM_AREAS_M2 = (4 - WALL) * (3 - WALL) + (3 - WALL) * (3 - WALL)


def _world(u: float, v: float) -> tuple[float, float]:
    """Plan coordinates to world metres (the loader flips v so the plan is not mirrored)."""
    return u * SCALE, -v * SCALE


def _lookup(scene, u: float, v: float):
    x, y = _world(u, v)
    floor, height, valid = scene.lookup(np.array([x]), np.array([y]))
    return bool(floor[0]), float(height[0]), bool(valid[0])


def _to_local(points, translation, rotation_deg, scale):
    """Inverse of ZInD's local -> plan transform ``p @ R * scale + translation``."""
    r = math.radians(rotation_deg)
    rotation = np.array([[math.cos(r), math.sin(r)], [-math.sin(r), math.cos(r)]])
    return ((np.asarray(points, float) - translation) @ rotation.T / scale).tolist()


def _wdo(segments, transform):
    """Layout windows/doors/openings: [left, right, [z_bottom, z_top]] per element."""
    flat = []
    for left, right in segments:
        flat += [*_to_local([left, right], *transform), [-1.0, 0.9]]
    return flat


def _pano(room, transform, doors=(), windows=(), openings=(), internal=(),
          layout_key="layout_complete"):
    layout = {"vertices": _to_local(room, *transform), "doors": _wdo(doors, transform),
              "windows": _wdo(windows, transform), "openings": _wdo(openings, transform)}
    if layout_key == "layout_complete":
        layout["internal"] = [_to_local(poly, *transform) for poly in internal]
    translation, rotation, scale = transform
    return {"is_inside": True, "is_primary": True, "label": "room", "camera_height": 1.0,
            "ceiling_height": 2.6, "image_path": "panos/x.jpg",
            "floor_plan_transformation": {"translation": list(translation),
                                          "rotation": rotation, "scale": scale},
            layout_key: layout}


TRANSFORM_A = (np.array(PANOS["A"]), 30.0, 0.8)
TRANSFORM_B = (np.array(PANOS["B"]), -75.0, 1.3)


def _merger_floor(room_b=ROOM_B, door_a=(DOOR,), door_b=(DOOR,), openings=(),
                  internal=(), layout_key="layout_complete"):
    return {
        "complete_room_1": {"partial_room_1": {"pano_1": _pano(
            ROOM_A, TRANSFORM_A, doors=door_a, windows=[WINDOW], openings=openings,
            internal=internal, layout_key=layout_key)}},
        "complete_room_2": {"partial_room_2": {"pano_2": _pano(
            room_b, TRANSFORM_B, doors=door_b, openings=openings, layout_key=layout_key)}},
    }


def _redraw_floor(doors=(DOOR,), windows=(WINDOW,)):
    return {"room_01": {"vertices": ROOM_A, "doors": [list(d) for d in doors],
                        "windows": [list(w) for w in windows], "pins": []},
            "room_02": {"vertices": ROOM_B, "doors": [list(d)[::-1] for d in doors],
                        "windows": [], "pins": []}}


def _write(tmp_path: Path, data: dict, house: str = "0042") -> Path:
    folder = tmp_path / house
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "zind_data.json"
    path.write_text(json.dumps(data))
    return path


def _redraw_file(tmp_path, **floor):
    return _write(tmp_path, {"scale_meters_per_coordinate": {"floor_01": SCALE},
                             "redraw": {"floor_01": _redraw_floor(**floor)},
                             "merger": {"floor_01": _merger_floor()},
                             "floorplan_to_redraw_transformation": {}})


def _merger_file(tmp_path, **floor):
    return _write(tmp_path, {"scale_meters_per_coordinate": {"floor_01": SCALE},
                             "redraw": {}, "merger": {"floor_01": _merger_floor(**floor)}})


def _components(scene) -> int:
    return int(ndimage.label(scene.floor)[1])


def _floor_perimeter_tolerance() -> float:
    # Axis-aligned boundaries: at most one cell strip of error per unit of boundary length.
    perimeter = 2 * (4 - WALL + 3 - WALL) + 2 * (3 - WALL + 3 - WALL)
    return perimeter * RES


def test_redraw_floor_area_walls_door_and_window(tmp_path):
    (scene,) = load_zind_scenes(_redraw_file(tmp_path), ZindConfig(resolution_m=RES))
    assert scene.metadata.extra["geometry"] == "redraw"
    assert scene.metadata.scene_id == "0042_floor_01"
    assert scene.resolution_m == RES
    door_gap = 0.9 * WALL  # the shared wall's full thickness over the door width
    assert abs(scene.floor_area_m2 - (ROOM_AREAS_M2 + door_gap)) <= _floor_perimeter_tolerance()
    # The door connects the two rooms; the shared wall beside it is a full-height wall.
    assert _components(scene) == 1
    assert _lookup(scene, 1.6, 0.58) == (True, 0.0, True)
    assert _lookup(scene, 1.6, 0.2) == (False, np.float32(ROBOT_CEILING_M), True)
    # The window stays wall across the wall's whole thickness.
    for dx in np.linspace(-0.04, 0.04, 9):  # metres around u = 0, inside the 0.1 m wall
        floor, height, valid = _lookup(scene, dx / SCALE, 0.6)
        assert valid and not floor and height == np.float32(ROBOT_CEILING_M)
    # Outside: wall margin near the rooms, invalid further away.
    assert _lookup(scene, -0.1 / SCALE, 0.3)[2]
    assert not _lookup(scene, -1.0 / SCALE, 0.3)[2]
    # Inside the rooms, away from walls: floor.
    assert _lookup(scene, 0.8, 0.6)[0] and _lookup(scene, 2.2, 0.3)[0]


def test_no_door_means_two_rooms_and_a_window_does_not_connect(tmp_path):
    config = ZindConfig(resolution_m=RES)
    (closed,) = load_zind_scenes(_redraw_file(tmp_path / "a", doors=()), config)
    assert _components(closed) == 2
    assert abs(closed.floor_area_m2 - ROOM_AREAS_M2) <= _floor_perimeter_tolerance()
    # A window in place of the door leaves the shared wall closed.
    (window,) = load_zind_scenes(_redraw_file(tmp_path / "b", doors=(),
                                              windows=(WINDOW, DOOR)), config)
    assert _components(window) == 2
    assert np.array_equal(window.floor, closed.floor)


def test_camera_candidates_are_panorama_centres_in_metres(tmp_path):
    (scene,) = load_zind_scenes(_redraw_file(tmp_path), ZindConfig(resolution_m=RES))
    expected = np.array([_world(*PANOS["A"]), _world(*PANOS["B"])])
    assert scene.camera_candidates is not None
    assert np.allclose(scene.camera_candidates, expected)
    floor, _, _ = scene.lookup(scene.camera_candidates[:, 0], scene.camera_candidates[:, 1])
    assert floor.all()
    # Without flip_y the plan is mirrored: y = +s v.
    (mirrored,) = load_zind_scenes(_redraw_file(tmp_path / "m"),
                                   ZindConfig(resolution_m=RES, flip_y=False))
    assert np.allclose(mirrored.camera_candidates, expected * [1, -1])
    x, y = scene.cell_centre(*np.nonzero(np.ones(scene.shape, dtype=bool)))
    same = scene.lookup(x, y)[0] == mirrored.lookup(x, -y)[0]
    assert same.mean() > 0.999


def test_merger_style_places_layouts_with_their_transformations(tmp_path):
    config = ZindConfig(resolution_m=RES)
    (redraw,) = load_zind_scenes(_redraw_file(tmp_path / "r"), config)
    (merger,) = load_zind_scenes(_merger_file(tmp_path / "m"), config)
    assert merger.metadata.extra["geometry"] == "merger"
    assert merger.metadata.extra["doors"] == 2 and merger.metadata.extra["windows"] == 1
    # The same plan in rotated, scaled pano frames: the same layers (up to boundary ties).
    x, y = redraw.cell_centre(*np.nonzero(np.ones(redraw.shape, dtype=bool)))
    for redraw_layer, merger_layer in zip(redraw.lookup(x, y), merger.lookup(x, y),
                                          strict=True):
        assert (redraw_layer != merger_layer).sum() <= 0.001 * redraw.floor.sum()
    assert np.allclose(merger.camera_candidates, redraw.camera_candidates)
    (closed,) = load_zind_scenes(_merger_file(tmp_path / "c", door_a=(), door_b=()), config)
    assert _components(merger) == 1 and _components(closed) == 2


def test_merger_wall_gap_is_closed_and_the_door_crosses_it(tmp_path):
    gap = 0.04  # plan coordinates: 0.1 m between the two rooms' layouts (the real wall)
    room_b = [[u + gap if u > 1.5 else u, v] for u, v in ROOM_B]
    door_b = [[1.6 + gap, 0.4], [1.6 + gap, 0.76]]
    config = ZindConfig(resolution_m=RES)
    (scene,) = load_zind_scenes(_merger_file(tmp_path / "d", room_b=room_b,
                                             door_b=(door_b,)), config)
    assert _components(scene) == 1
    door_gap = 0.9 * (WALL + gap * SCALE)  # both half walls and the gap between them
    assert abs(scene.floor_area_m2 - (ROOM_AREAS_M2 + door_gap)) <= _floor_perimeter_tolerance()
    # Beside the door the gap between the layouts is wall, not a hole.
    floor, height, valid = _lookup(scene, 1.6 + gap / 2, 0.2)
    assert valid and not floor and height == np.float32(ROBOT_CEILING_M)
    (closed,) = load_zind_scenes(_merger_file(tmp_path / "c", room_b=room_b,
                                              door_a=(), door_b=()), config)
    assert _components(closed) == 2
    # An opening (no door) joins the rooms as well.
    (opened,) = load_zind_scenes(_merger_file(tmp_path / "o", room_b=room_b, door_a=(),
                                              door_b=(), openings=(DOOR, door_b)), config)
    assert _components(opened) == 1
    assert opened.metadata.extra["openings"] == 4  # each room lists both, harmlessly


def test_raw_layouts_and_internal_obstacles(tmp_path):
    config = ZindConfig(resolution_m=RES)
    (complete,) = load_zind_scenes(_merger_file(tmp_path / "c"), config)
    (raw,) = load_zind_scenes(_merger_file(tmp_path / "r", layout_key="layout_raw"), config)
    x, y = complete.cell_centre(*np.nonzero(np.ones(complete.shape, dtype=bool)))
    assert (raw.lookup(x, y)[0] != complete.floor.ravel()).sum() <= 0.001 * complete.floor.sum()
    island = [[0.6, 0.5], [1.0, 0.5], [1.0, 0.7], [0.6, 0.7]]  # 1 m x 0.5 m in room A
    (kitchen,) = load_zind_scenes(_merger_file(tmp_path / "k", internal=(island,)), config)
    assert _lookup(kitchen, 0.8, 0.6) == (False, np.float32(ROBOT_CEILING_M), True)
    lost = complete.floor_area_m2 - kitchen.floor_area_m2
    # The island plus its half-wall outline (rounded corners make it slightly less).
    assert 1.0 * 0.5 < lost <= (1.0 + WALL) * (0.5 + WALL) + 0.2 * RES * 3


def test_one_scene_per_floor_with_its_own_scale(tmp_path):
    path = _write(tmp_path, {
        "scale_meters_per_coordinate": {"floor_01": SCALE, "floor_02": 2.0},
        "redraw": {"floor_01": _redraw_floor(),
                   "floor_02": {"room_01": {"vertices": [[0, 0], [2, 0], [2, 2], [0, 2]],
                                            "doors": [], "windows": [], "pins": []}}},
        "merger": {"floor_01": _merger_floor()}}, house="0007")
    first, second = load_zind_scenes(path, ZindConfig(resolution_m=RES, source="MyZInD"))
    assert [first.metadata.scene_id, second.metadata.scene_id] == ["0007_floor_01",
                                                                    "0007_floor_02"]
    assert first.metadata.source == "MyZInD" and first.metadata.source_path == str(path)
    assert second.metadata.extra["scale_meters_per_coordinate"] == 2.0
    assert abs(second.floor_area_m2 - (4 - WALL) ** 2) <= 4 * (4 - WALL) * RES
    assert second.camera_candidates is None  # floor 2 has no panoramas


def test_bad_inputs_name_the_file_and_the_floor(tmp_path):
    broken = tmp_path / "broken" / "zind_data.json"
    broken.parent.mkdir()
    broken.write_text('{"merger": {')
    with pytest.raises(FlatLandsDataError, match="not valid JSON") as raised:
        load_zind_scenes(broken)
    assert raised.value.where == str(broken)
    with pytest.raises(FlatLandsDataError, match="not found"):
        load_zind_scenes(tmp_path / "missing" / "zind_data.json")
    no_scale = _write(tmp_path / "s", {"redraw": {"floor_01": _redraw_floor()}})
    with pytest.raises(FlatLandsDataError, match="scale_meters_per_coordinate"):
        load_zind_scenes(no_scale)
    null_scale = _write(tmp_path / "n", {
        "scale_meters_per_coordinate": {"floor_01": None, "floor_02": SCALE},
        "redraw": {"floor_01": _redraw_floor(), "floor_02": _redraw_floor()}})
    with pytest.raises(FlatLandsDataError, match="floor floor_01: no scale") as raised:
        load_zind_scenes(null_scale)
    assert raised.value.where == str(null_scale)
    kept = load_zind_scenes(null_scale, ZindConfig(resolution_m=0.05,
                                                   skip_unscaled_floors=True))
    assert [s.metadata.scene_id for s in kept] == ["0042_floor_02"]
    empty = _write(tmp_path / "e", {"scale_meters_per_coordinate": {"floor_01": SCALE,
                                                                    "floor_02": SCALE},
                                    "redraw": {"floor_01": _redraw_floor(), "floor_02": {}}})
    with pytest.raises(FlatLandsDataError, match="floor floor_02: no rooms"):
        load_zind_scenes(empty)
    flat_room = _write(tmp_path / "f", {"scale_meters_per_coordinate": {"floor_01": SCALE},
                                        "redraw": {"floor_01": {"room_01": {
                                            "vertices": [[0, 0], [1, 0]], "doors": [],
                                            "windows": []}}}})
    with pytest.raises(FlatLandsDataError, match=r"floor floor_01: redraw room_01\.vertices"):
        load_zind_scenes(flat_room)
