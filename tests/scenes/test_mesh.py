"""Mesh scene source: a hand-built room (labelled floor, table, tall walls, ceiling) checked
against hand-counted cells; the rasteriser and clipper against closed forms; axis
transforms; bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

import flatlands.scenes.mesh as mesh_module
from flatlands.errors import FlatLandsDataError
from flatlands.scenes.axes import (
    AXIS_TRANSFORMS,
    apply_axis_transform,
    axis_transform_matrix,
    invert_axis_transform,
)
from flatlands.scenes.mesh import (
    MeshSourceConfig,
    RasterFrame,
    clip_triangles_below,
    load_mesh_scene,
    rasterise_triangle_coverage,
    rasterise_triangle_max_height,
)

RES = 0.05
# Room x in [0.01, 4.01], y in [0.01, 3.01] (edges off the 0.05 m cell lines), walls and
# ceiling at 2.5 m, a solid table x in [1.51, 2.51], y in [1.01, 1.61], top at 0.75 m.
X0, Y0, WIDTH, DEPTH, WALL_TOP = 0.01, 0.01, 4.0, 3.0, 2.5
TABLE = (1.51, 2.51, 1.01, 1.61, 0.75)
FLOOR_ID, WALL_ID, TABLE_ID, CEILING_ID = 2, 1, 7, 22

# Hand count on the 0.05 m raster with origin (0, 0) and 81 x 61 cells. Floor faces cover
# the cell centres of columns 0..79 and bottom-up rows 0..59. Wall footprints fall in
# columns 0 and 80 and bottom-up rows 0 and 60. The table covers the centres of columns
# 30..49 and rows 20..31, and its side faces (x = 2.51, y = 1.61) add column 50 and row 32.
SHAPE = (61, 81)
TABLE_COLS, TABLE_VROWS = slice(30, 51), slice(20, 33)
FLOOR_CELLS = 79 * 59 - 21 * 13


def grid_quads(corner: np.ndarray, edge_u: np.ndarray, edge_v: np.ndarray, nu: int, nv: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """A rectangle split into nu x nv quads (two triangles each): (vertices, faces)."""
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    vertices = corner + s.reshape(-1, 1) * edge_u + t.reshape(-1, 1) * edge_v
    index = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return vertices, faces


def room_parts(floor_z: float = 0.0) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """(vertices, faces, label) of every part of the room, z-up, floor at ``floor_z``."""
    up = np.array([0.0, 0.0, WALL_TOP])
    ex, ey = np.array([WIDTH, 0.0, 0.0]), np.array([0.0, DEPTH, 0.0])
    origin = np.array([X0, Y0, 0.0])
    parts = [(*grid_quads(origin, ex, ey, 20, 15), FLOOR_ID)]
    for corner, edge in ((origin, ex), (origin, ey), (origin + ex, ey), (origin + ey, ex)):
        parts.append((*grid_quads(corner, edge, up, 1, 1), WALL_ID))
    parts.append((*grid_quads(origin + up, ex, ey, 1, 1), CEILING_ID))
    x0, x1, y0, y1, top = TABLE
    box = trimesh.creation.box(bounds=[[x0, y0, 0.0], [x1, y1, top]])
    parts.append((np.asarray(box.vertices), np.asarray(box.faces), TABLE_ID))
    return [(v + np.array([0.0, 0.0, floor_z]), f, label) for v, f, label in parts]


def room_arrays(floor_z: float = 0.0, with_ceiling: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Welded-per-part room: (vertices, faces, face labels, vertex labels)."""
    vertices, faces, face_labels, vertex_labels, offset = [], [], [], [], 0
    for v, f, label in room_parts(floor_z):
        if label == CEILING_ID and not with_ceiling:
            continue
        vertices.append(v)
        faces.append(f + offset)
        face_labels.append(np.full(len(f), label))
        vertex_labels.append(np.full(len(v), label))
        offset += len(v)
    return (np.concatenate(vertices), np.concatenate(faces), np.concatenate(face_labels),
            np.concatenate(vertex_labels))


def write_ply_ascii(path: Path, vertices: np.ndarray, faces: list | np.ndarray | None = None,
                    vertex_props: dict[str, np.ndarray] | None = None,
                    face_props: dict[str, np.ndarray] | None = None) -> Path:
    """Minimal ASCII PLY writer (independent of trimesh's exporter); faces may be polygons."""
    vertex_props, face_props = vertex_props or {}, face_props or {}
    faces = [] if faces is None else list(faces)
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z"]
    lines += [f"property int {name}" for name in vertex_props]
    if faces:
        lines += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        lines += [f"property int {name}" for name in face_props]
    lines.append("end_header")
    for i, point in enumerate(vertices):
        extra = "".join(f" {int(values[i])}" for values in vertex_props.values())
        lines.append(f"{point[0]:.6f} {point[1]:.6f} {point[2]:.6f}{extra}")
    for i, face in enumerate(faces):
        extra = "".join(f" {int(values[i])}" for values in face_props.values())
        lines.append(f"{len(face)} " + " ".join(str(int(k)) for k in face) + extra)
    path.write_text("\n".join(lines) + "\n")
    return path


def write_room_ply(path: Path, floor_z: float = 0.0, labels: str | None = "face",
                   with_ceiling: bool = True) -> Path:
    vertices, faces, face_labels, vertex_labels = room_arrays(floor_z, with_ceiling)
    if labels == "vertex":  # binary PLY through trimesh's exporter, per-vertex labels
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        mesh.vertex_attributes["label"] = vertex_labels.astype(np.int32)
        path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary",
                                                         include_attributes=True))
        return path
    face_props = {"label": face_labels} if labels == "face" else None
    return write_ply_ascii(path, vertices, faces, face_props=face_props)


def config(**overrides) -> MeshSourceConfig:
    return MeshSourceConfig(resolution_m=RES, source="Test", **overrides)


def expected_floor() -> np.ndarray:
    """The hand-counted floor layer (see the module constants)."""
    floor_bottom_up = np.zeros(SHAPE, dtype=bool)
    floor_bottom_up[1:60, 1:80] = True
    floor_bottom_up[TABLE_VROWS, TABLE_COLS] = False
    return floor_bottom_up[::-1]


def table_cells() -> np.ndarray:
    table = np.zeros(SHAPE, dtype=bool)
    table[TABLE_VROWS, TABLE_COLS] = True
    return table[::-1]


def wall_cells() -> np.ndarray:
    wall = np.zeros(SHAPE, dtype=bool)
    wall[[0, 60], :] = True
    wall[:, [0, 80]] = True
    return wall[::-1]


# --------------------------------------------------------------------------- the room


def test_labelled_room_matches_the_hand_count(tmp_path):
    scene = load_mesh_scene(write_room_ply(tmp_path / "room.ply"), config())
    assert scene.shape == SHAPE and scene.origin_m == (0.0, 0.0)
    np.testing.assert_array_equal(scene.floor, expected_floor())
    assert scene.valid.all()  # walls enclose everything
    assert scene.metadata.floor_height_m == 0.0
    assert scene.metadata.extra["label_source"] == "face:label"
    assert scene.metadata.extra["n_floor_faces"] == 600
    # the table footprint is an obstacle of height 0.75 and not floor
    assert np.all(scene.height[table_cells()] == np.float32(0.75))
    assert not (scene.floor & table_cells()).any()
    # walls 2.5 m tall come out at exactly the 1.25 m ceiling
    assert np.all(scene.height[wall_cells()] == np.float32(1.25))
    # the 2.5 m ceiling is removed entirely: nothing else is an obstacle
    assert np.array_equal(scene.obstacles, table_cells() | wall_cells())
    assert scene.height.max() == np.float32(1.25)


def test_floor_area_matches_the_polygon_area_within_a_cell_perimeter(tmp_path):
    scene = load_mesh_scene(write_room_ply(tmp_path / "room.ply"), config())
    x0, x1, y0, y1, _ = TABLE
    area = WIDTH * DEPTH - (x1 - x0) * (y1 - y0)
    perimeter = 2 * (WIDTH + DEPTH) + 2 * ((x1 - x0) + (y1 - y0))
    assert abs(scene.floor_area_m2 - area) <= perimeter * RES
    assert int(scene.floor.sum()) == FLOOR_CELLS


def test_unlabelled_room_gives_the_same_floor_through_the_percentile_rule(tmp_path):
    labelled = load_mesh_scene(write_room_ply(tmp_path / "a.ply"), config())
    plain = load_mesh_scene(write_room_ply(tmp_path / "b.ply", labels=None), config())
    assert plain.metadata.extra["label_source"] == "height_percentile"
    assert plain.metadata.floor_height_m == 0.0
    np.testing.assert_array_equal(plain.floor, labelled.floor)
    np.testing.assert_array_equal(plain.height, labelled.height)
    np.testing.assert_array_equal(plain.valid, labelled.valid)
    # labels are ignored on request
    ignored = load_mesh_scene(tmp_path / "a.ply", config(floor_from="height"))
    assert ignored.metadata.extra["label_source"] == "height_percentile"
    np.testing.assert_array_equal(ignored.floor, labelled.floor)


def test_per_vertex_labels_in_a_binary_ply_and_a_raised_floor(tmp_path):
    # floor at z = 0.4: heights are measured from the floor, not from z = 0
    scene = load_mesh_scene(write_room_ply(tmp_path / "v.ply", floor_z=0.4, labels="vertex"),
                            config())
    assert scene.metadata.extra["label_source"] == "vertex:label"
    assert scene.metadata.floor_height_m == pytest.approx(0.4)
    np.testing.assert_array_equal(scene.floor, expected_floor())
    np.testing.assert_allclose(scene.height[table_cells()], 0.75, atol=1e-6)
    assert np.all(scene.height[wall_cells()] == np.float32(1.25))


def test_floor_label_names_resolve_through_the_label_table(tmp_path):
    path = write_room_ply(tmp_path / "room.ply")
    names = ((WALL_ID, "wall"), (FLOOR_ID, "Wood_Floor"), (TABLE_ID, "table"))
    scene = load_mesh_scene(path, config(floor_labels=("floor",), label_names=names))
    assert scene.metadata.extra["floor_label_ids"] == [FLOOR_ID]
    np.testing.assert_array_equal(scene.floor, expected_floor())


def test_metadata_records_source_and_counts(tmp_path):
    path = write_room_ply(tmp_path / "kitchen_07.ply")
    scene = load_mesh_scene(path, config())
    meta = scene.metadata
    assert (meta.source, meta.scene_id, meta.source_path) == ("Test", "kitchen_07", str(path))
    assert meta.axis_transform == "identity"
    vertices, faces, _, _ = room_arrays()
    assert meta.extra["n_vertices"] == len(vertices) and meta.extra["n_faces"] == len(faces)
    assert load_mesh_scene(path, config(scene_id="k7")).metadata.scene_id == "k7"


def test_quads_mixed_with_triangles_keep_their_face_labels(tmp_path):
    # trimesh reorders faces when a PLY mixes quads and triangles; labels must follow them
    vertices = np.array([
        [0.01, 0.01, 0], [2.01, 0.01, 0], [2.01, 1.01, 0], [0.01, 1.01, 0],        # floor quad
        [0.51, 0.31, 0.6], [1.01, 0.31, 0.6], [1.01, 0.71, 0.6], [0.51, 0.71, 0.6],  # shelf
        [0.01, 0.01, 1.0], [2.01, 0.01, 1.0],                                      # wall top
    ])
    faces = [[0, 1, 9], [0, 9, 8], [0, 1, 2, 3], [4, 5, 6, 7]]
    labels = np.array([WALL_ID, WALL_ID, FLOOR_ID, TABLE_ID])
    path = write_ply_ascii(tmp_path / "mixed.ply", vertices, faces, face_props={"label": labels})
    scene = load_mesh_scene(path, config())
    # floor: centres of columns 0..39, bottom-up rows 0..19, minus the shelf and the wall
    assert scene.shape == (21, 41)
    shelf = np.zeros(scene.shape, dtype=bool)
    shelf[6:15, 10:21] = True  # columns 10..20 (x 0.51..1.01), rows 6..14 (y 0.31..0.71)
    shelf = shelf[::-1]
    np.testing.assert_allclose(scene.height[shelf], 0.6, atol=1e-6)
    wall = np.zeros(scene.shape, dtype=bool)
    wall[0, 0:41] = True
    wall = wall[::-1]
    assert np.all(scene.height[wall] == np.float32(1.0))
    assert not (scene.floor & (shelf | wall)).any()
    assert int(scene.floor.sum()) == 40 * 20 - 40 - 11 * 9


def test_floor_only_mesh_is_all_floor(tmp_path):
    vertices, faces = grid_quads(np.array([0.01, 0.01, 0.0]), np.array([1.0, 0, 0]),
                                 np.array([0, 0.5, 0]), 4, 2)
    scene = load_mesh_scene(write_ply_ascii(tmp_path / "floor.ply", vertices, faces), config())
    assert scene.shape == (11, 21) and not scene.obstacles.any()
    assert int(scene.floor.sum()) == 20 * 10  # centres of columns 0..19, rows 0..9
    np.testing.assert_array_equal(scene.valid, scene.floor)


# --------------------------------------------------------------------------- axes


def test_axis_transforms_are_proper_rotations_with_the_documented_maps():
    for name in AXIS_TRANSFORMS:
        rotation = axis_transform_matrix(name)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3))
        assert np.linalg.det(rotation) == pytest.approx(1.0)
    # swap_yz: a y-up source's up (+y) becomes +z, its forward (-z) becomes +y
    np.testing.assert_allclose(apply_axis_transform([0, 1, 0], "swap_yz"), [0, 0, 1])
    np.testing.assert_allclose(apply_axis_transform([0, 0, -1], "swap_yz"), [0, 1, 0])
    np.testing.assert_allclose(apply_axis_transform([[1, 2, 3]], "swap_yz"), [[1, -3, 2]])
    # flip_z: down becomes up, plan view not mirrored (x kept, y negated with z)
    np.testing.assert_allclose(apply_axis_transform([1, 2, 3], "flip_z"), [1, -2, -3])
    points = np.random.default_rng(0).normal(size=(10, 3))
    for name in AXIS_TRANSFORMS:
        np.testing.assert_allclose(invert_axis_transform(apply_axis_transform(points, name),
                                                         name), points)
    with pytest.raises(ValueError, match="axis_transform"):
        apply_axis_transform(points, "swap_xy")


def test_y_up_obj_with_swap_yz_gives_the_z_up_scene(tmp_path):
    vertices, faces, _, _ = room_arrays()
    z_up = trimesh.Trimesh(vertices, faces, process=False)
    z_up.export(tmp_path / "z_up.obj")
    # the same room as a y-up exporter writes it: (x, y, z) -> (x, z, -y)
    y_up = trimesh.Trimesh(np.column_stack([vertices[:, 0], vertices[:, 2], -vertices[:, 1]]),
                           faces, process=False)
    y_up.export(tmp_path / "y_up.obj")
    reference = load_mesh_scene(tmp_path / "z_up.obj", config())
    turned = load_mesh_scene(tmp_path / "y_up.obj", config(axis_transform="swap_yz"))
    assert turned.metadata.axis_transform == "swap_yz"
    assert turned.origin_m == reference.origin_m
    np.testing.assert_array_equal(turned.floor, reference.floor)
    np.testing.assert_array_equal(turned.height, reference.height)
    np.testing.assert_array_equal(turned.valid, reference.valid)
    np.testing.assert_array_equal(reference.floor, expected_floor())  # OBJ: height rule


def test_z_down_mesh_with_flip_z_gives_the_z_up_scene(tmp_path):
    vertices, faces, face_labels, _ = room_arrays()
    reference = load_mesh_scene(write_room_ply(tmp_path / "up.ply"), config())
    down = vertices * [1.0, -1.0, -1.0]
    path = write_ply_ascii(tmp_path / "down.ply", down, faces, face_props={"label": face_labels})
    flipped = load_mesh_scene(path, config(axis_transform="flip_z"))
    assert flipped.origin_m == reference.origin_m
    np.testing.assert_array_equal(flipped.floor, reference.floor)
    np.testing.assert_array_equal(flipped.height, reference.height)
    # without the transform the room hangs below its floor: nothing is left as an obstacle
    hanging = load_mesh_scene(path, config(floor_from="height"))
    assert not hanging.obstacles.any() and hanging.origin_m[1] < 0


# --------------------------------------------------------------------------- rasteriser


def test_triangle_fill_counts_cell_centres_in_closed_form():
    # right triangle with legs of L cells from the origin: centres (i + .5, j + .5) inside
    # iff i + j <= L - 1, i.e. L (L + 1) / 2 cells
    for legs in (1, 7, 40):
        frame = RasterFrame((0.0, 0.0), legs, legs, 1.0)
        triangle = np.array([[[0.0, 0.0], [legs, 0.0], [0.0, legs]]])
        assert rasterise_triangle_coverage(triangle, frame).sum() == legs * (legs + 1) // 2


def test_polygon_fill_of_a_disc_matches_its_area():
    radius, res = 1.0, 0.02
    angles = np.linspace(0, 2 * np.pi, 257)
    rim = np.column_stack([np.cos(angles), np.sin(angles)]) * radius + 1.5
    triangles = np.stack([np.broadcast_to([1.5, 1.5], (256, 2)), rim[:-1], rim[1:]], axis=1)
    frame = RasterFrame.covering(np.array([0.0, 0.0]), np.array([3.0, 3.0]), res, 10**6, "t")
    area = rasterise_triangle_coverage(triangles, frame).sum() * res**2
    polygon_area = 0.5 * 256 * radius**2 * math.sin(2 * math.pi / 256)
    assert abs(area - polygon_area) <= 2 * math.pi * radius * res / 2


def test_vertical_triangle_marks_its_footprint_with_the_height_of_its_top_edge():
    # wall triangle above y = 0.02 rising linearly from 0 at x = 0.01 to 1 m at x = 2.01
    res = 0.05
    triangle = np.array([[[0.01, 0.02, 0.0], [2.01, 0.02, 0.0], [2.01, 0.02, 1.0]]])
    frame = RasterFrame((0.0, 0.0), 1, 41, res)
    best = rasterise_triangle_max_height(triangle, frame)[0]
    right_edge = np.minimum((np.arange(41) + 1) * res, 2.01)
    exact = (right_edge - 0.01) / 2.0  # the top edge's height at the cell's right side
    assert np.isfinite(best).all()
    assert np.all(best <= exact + 1e-12)
    assert np.all(best >= exact - 0.5 * res * 0.5 - 1e-12)  # samples half a cell apart


def brute_force_coverage(triangles: np.ndarray, frame: RasterFrame) -> np.ndarray:
    """Per triangle and cell centre, barycentric coordinates by solving the 2 x 2 system."""
    covered = np.zeros(frame.shape, dtype=bool)
    for triangle in triangles:
        basis = np.column_stack([triangle[1] - triangle[0], triangle[2] - triangle[0]])
        for row in range(frame.rows):
            for col in range(frame.cols):
                centre = np.array([frame.origin_m[0] + (col + 0.5) * frame.resolution_m,
                                   frame.origin_m[1] + (frame.rows - row - 0.5)
                                   * frame.resolution_m])
                s, t = np.linalg.solve(basis, centre - triangle[0])
                covered[row, col] |= s >= -1e-9 and t >= -1e-9 and s + t <= 1 + 1e-9
    return covered


def test_triangle_fill_matches_a_brute_force_reference_and_chunking(monkeypatch):
    rng = np.random.default_rng(3)
    frame = RasterFrame((-0.2, 0.1), 24, 30, 0.1)
    corners = rng.uniform([-0.5, -0.2], [3.5, 2.8], size=(40, 3, 2))  # some leave the raster
    reference = brute_force_coverage(corners, frame)
    np.testing.assert_array_equal(rasterise_triangle_coverage(corners, frame), reference)
    heights = np.concatenate([corners, rng.uniform(0, 1, size=(40, 3, 1))], axis=2)
    best = rasterise_triangle_max_height(heights, frame)
    # tiny chunks and bounding-box limits force the split and chunk paths: same answers
    monkeypatch.setattr(mesh_module, "_CHUNK_PAIRS", 16)
    np.testing.assert_array_equal(rasterise_triangle_coverage(corners, frame), reference)
    np.testing.assert_allclose(rasterise_triangle_max_height(heights, frame), best)


def test_clip_triangles_below_keeps_the_part_under_the_plane():
    def area(triangles):
        return 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0],
                                             triangles[:, 2] - triangles[:, 0]), axis=1).sum()

    one_above = np.array([[[0, 0, 0], [1, 0, 0], [0, 0, 2]]], float)  # area 1
    two_above = np.array([[[0, 0, 0], [1, 0, 2], [0, 0, 2]]], float)  # area 1
    below = np.array([[[0, 0, 0], [1, 0, 0.5], [0, 1, 1]]], float)
    above = np.array([[[0, 0, 1.5], [1, 0, 2], [0, 1, 3]]], float)
    clipped = clip_triangles_below(one_above, 1.0)
    assert len(clipped) == 2 and area(clipped) == pytest.approx(0.75)  # trapezoid
    clipped = clip_triangles_below(two_above, 1.0)
    assert len(clipped) == 1 and area(clipped) == pytest.approx(0.25)  # similar, half size
    assert clipped[:, :, 2].max() == 1.0
    np.testing.assert_array_equal(clip_triangles_below(below, 1.0), below)
    assert len(clip_triangles_below(above, 1.0)) == 0


# --------------------------------------------------------------------------- bad input


def test_missing_corrupt_and_truncated_files_raise_data_errors(tmp_path):
    with pytest.raises(FlatLandsDataError, match="not found"):
        load_mesh_scene(tmp_path / "absent.ply", config())
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x00\x01 not a ply at all")
    with pytest.raises(FlatLandsDataError, match="cannot read") as caught:
        load_mesh_scene(garbage, config())
    assert caught.value.where == str(garbage)
    good = write_room_ply(tmp_path / "good.ply", labels="vertex")
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(good.read_bytes()[:-40])
    with pytest.raises(FlatLandsDataError, match="cannot read"):
        load_mesh_scene(truncated, config())


def test_point_cloud_given_to_the_mesh_loader_says_so(tmp_path):
    points = np.random.default_rng(1).uniform(0, 1, size=(50, 3))
    path = write_ply_ascii(tmp_path / "cloud.ply", points)
    with pytest.raises(FlatLandsDataError, match=r"not a mesh.*point-cloud"):
        load_mesh_scene(path, config())
    empty = write_ply_ascii(tmp_path / "empty.ply", np.zeros((0, 3)))
    with pytest.raises(FlatLandsDataError, match="no vertices"):
        load_mesh_scene(empty, config())


def test_missing_labels_and_missing_floor_raise_data_errors(tmp_path):
    vertices, faces, _, _ = room_arrays()
    trimesh.Trimesh(vertices, faces, process=False).export(tmp_path / "room.obj")
    with pytest.raises(FlatLandsDataError, match="labels requested"):
        load_mesh_scene(tmp_path / "room.obj", config(floor_from="labels"))
    labelled = write_room_ply(tmp_path / "room.ply")
    with pytest.raises(FlatLandsDataError, match=r"no floor found.*values present: 1, 2, 7, 22"):
        load_mesh_scene(labelled, config(floor_labels=(99,)))
    # only walls: no face lies within the floor band of the 15th-percentile height
    walls = [part for part in room_parts() if part[2] == WALL_ID]
    wall_vertices = np.concatenate([v for v, _, _ in walls])
    wall_faces = np.concatenate([f + 4 * i for i, (_, f, _) in enumerate(walls)])
    path = write_ply_ascii(tmp_path / "walls.ply", wall_vertices, wall_faces)
    with pytest.raises(FlatLandsDataError, match="no floor found"):
        load_mesh_scene(path, config())


def test_millimetre_mesh_is_refused_as_too_large(tmp_path):
    vertices, faces, face_labels, _ = room_arrays()
    path = write_ply_ascii(tmp_path / "mm.ply", vertices * 1000, faces,
                           face_props={"label": face_labels})
    with pytest.raises(FlatLandsDataError, match="check the units"):
        load_mesh_scene(path, config())


def test_bad_config_values_are_refused():
    for bad in ({"axis_transform": "rotate"}, {"resolution_m": 0.0}, {"ceiling_m": 2.0},
                {"floor_from": "magic"}, {"floor_percentile": 150.0},
                {"floor_labels": (True,)}, {"label_names": ((2,),)}):
        with pytest.raises(ValueError):
            MeshSourceConfig(**bad)
