"""Point-cloud scene source: points sampled uniformly on a hand-built room's surfaces
(floor, walls and ceiling at 2.5 m, a table with its top at 0.75 m) checked against the
hand-counted cells; closing fills the sampling gaps; axis transform; bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.pointcloud import (
    PointCloudSourceConfig,
    close_mask,
    disc,
    load_pointcloud_scene,
)

RES = 0.05
DENSITY = 800.0  # points per square metre: about 2 per floor cell, so many cells are empty
# Same room as tests/scenes/test_mesh.py: x in [0.01, 4.01], y in [0.01, 3.01], walls and
# ceiling at 2.5 m, table x in [1.51, 2.51], y in [1.01, 1.61], top at 0.75 m.
X0, Y0, WIDTH, DEPTH, WALL_TOP = 0.01, 0.01, 4.0, 3.0, 2.5
TABLE = (1.51, 2.51, 1.01, 1.61, 0.75)
FLOOR_ID, WALL_ID, TABLE_ID, CEILING_ID = 2, 1, 7, 22
# Hand count on the 0.05 m raster (origin (0, 0), 61 x 81 cells): walls in columns 0 and
# 80 and bottom-up rows 0 and 60; the table's top and sides in columns 30..50, rows 20..32.
SHAPE = (61, 81)
TABLE_COLS, TABLE_VROWS = slice(30, 51), slice(20, 33)


def sample_rectangle(rng: np.random.Generator, corner, edge_u, edge_v) -> np.ndarray:
    """Uniform points on the rectangle corner + s edge_u + t edge_v, ``DENSITY`` per m^2."""
    corner, edge_u, edge_v = (np.asarray(a, float) for a in (corner, edge_u, edge_v))
    count = round(float(np.linalg.norm(np.cross(edge_u, edge_v))) * DENSITY)
    s, t = rng.uniform(size=(2, count, 1))
    return corner + s * edge_u + t * edge_v


def room_points(seed: int = 0, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3), labels (N,)) sampled on the room's surfaces, z-up."""
    rng = np.random.default_rng(seed)
    o = np.array([X0, Y0, 0.0])
    ex, ey, up = np.array([WIDTH, 0, 0]), np.array([0, DEPTH, 0]), np.array([0, 0, WALL_TOP])
    x0, x1, y0, y1, top = TABLE
    tx, ty, tz = np.array([x1 - x0, 0, 0]), np.array([0, y1 - y0, 0]), np.array([0, 0, top])
    t0 = np.array([x0, y0, 0.0])
    surfaces = [
        (FLOOR_ID, o, ex, ey), (CEILING_ID, o + up, ex, ey),
        (WALL_ID, o, ex, up), (WALL_ID, o, ey, up), (WALL_ID, o + ex, ey, up),
        (WALL_ID, o + ey, ex, up),
        (TABLE_ID, t0 + tz, tx, ty), (TABLE_ID, t0, tx, tz), (TABLE_ID, t0, ty, tz),
        (TABLE_ID, t0 + tx, ty, tz), (TABLE_ID, t0 + ty, tx, tz),
    ]
    points, labels = [], []
    for label, corner, edge_u, edge_v in surfaces:
        sampled = sample_rectangle(rng, corner, edge_u, edge_v)
        points.append(sampled)
        labels.append(np.full(len(sampled), label))
    return np.concatenate(points) + np.array([0.0, 0.0, floor_z]), np.concatenate(labels)


def write_points_ply(path: Path, points: np.ndarray, labels: np.ndarray | None = None) -> Path:
    """ASCII PLY with vertices only (and an int ``label`` per vertex when given)."""
    header = ["ply", "format ascii 1.0", f"element vertex {len(points)}",
              "property float x", "property float y", "property float z"]
    columns = [points]
    if labels is not None:
        header.append("property int label")
        columns.append(labels[:, None])
    header.append("end_header")
    body = np.hstack(columns)
    fmt = ["%.6f"] * 3 + (["%d"] if labels is not None else [])
    with path.open("w") as handle:
        handle.write("\n".join(header) + "\n")
        np.savetxt(handle, body, fmt=fmt)
    return path


def config(**overrides) -> PointCloudSourceConfig:
    return PointCloudSourceConfig(resolution_m=RES, source="Test", **overrides)


def bottom_up(cells: np.ndarray) -> np.ndarray:
    return cells[::-1]


def expected_layers() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(floor, table cells, wall cells) of the hand count, row 0 at the top."""
    table = np.zeros(SHAPE, bool)
    table[TABLE_VROWS, TABLE_COLS] = True
    wall = np.zeros(SHAPE, bool)
    wall[[0, 60], :] = True
    wall[:, [0, 80]] = True
    floor = ~(table | wall)
    return bottom_up(floor), bottom_up(table), bottom_up(wall)


def corner_zones(size: int) -> np.ndarray:
    """The ``size x size`` cells inside each of the room's four inner corners."""
    zone = np.zeros(SHAPE, bool)
    for rows in (slice(1, 1 + size), slice(60 - size, 60)):
        for cols in (slice(1, 1 + size), slice(80 - size, 80)):
            zone[rows, cols] = True
    return bottom_up(zone)


@pytest.fixture(scope="module")
def labelled_room(tmp_path_factory) -> Path:
    points, labels = room_points()
    return write_points_ply(tmp_path_factory.mktemp("pc") / "room_pc.ply", points, labels)


def test_closing_fills_the_sampling_gaps_and_the_table_is_an_obstacle(labelled_room):
    floor, table, wall = expected_layers()
    scene = load_pointcloud_scene(labelled_room, config(closing_radius_m=0.1))
    assert scene.shape == SHAPE and scene.origin_m == (0.0, 0.0)
    assert scene.metadata.extra["label_source"] == "vertex:label"
    assert scene.metadata.floor_height_m == 0.0
    # closing the walls' L-shapes rounds each inner room corner by at most the 2 x 2 cells
    # next to it; everywhere else the layers are the hand count, sampling gaps closed
    corners = corner_zones(2)
    np.testing.assert_array_equal(scene.floor[~corners], floor[~corners])
    np.testing.assert_array_equal(scene.obstacles[~corners], (table | wall)[~corners])
    assert not (scene.floor & ~floor).any()
    assert scene.valid.all()
    # the table's inner cells carry its top height, its rim cells a side or top height
    inner = np.zeros(SHAPE, bool)
    inner[21:32, 31:50] = True
    inner = bottom_up(inner)
    assert np.all(scene.height[inner] == np.float32(0.75))
    assert np.all((scene.height[table] > 0.5) & (scene.height[table] <= 0.75))
    # walls are cut at the 1.25 m ceiling; the ceiling at 2.5 m leaves nothing behind
    assert np.all((scene.height[wall] > 1.0) & (scene.height[wall] <= 1.25))
    assert scene.height.max() <= 1.25


def test_without_closing_the_sampling_gaps_stay(labelled_room):
    floor, table, _ = expected_layers()
    scene = load_pointcloud_scene(labelled_room, config(closing_radius_m=0.0))
    # about exp(-DENSITY * cell area) = exp(-2) of the floor cells receive no point
    missing = 1 - (scene.floor & floor).sum() / floor.sum()
    assert 0.08 < missing < 0.2
    # and table-top cells without a point let the floor points under the table through
    assert (scene.floor & table).any()
    assert not (scene.floor & ~floor & ~table).any()


def test_unlabelled_cloud_gives_the_same_scene_through_the_percentile_rule(labelled_room,
                                                                          tmp_path):
    points, _ = room_points()
    plain = load_pointcloud_scene(write_points_ply(tmp_path / "plain.ply", points), config())
    labelled = load_pointcloud_scene(labelled_room, config())
    assert plain.metadata.extra["label_source"] == "height_percentile"
    assert plain.metadata.floor_height_m == 0.0
    np.testing.assert_array_equal(plain.floor, labelled.floor)
    np.testing.assert_array_equal(plain.obstacles, labelled.obstacles)
    np.testing.assert_array_equal(plain.valid, labelled.valid)


def test_floor_below_the_origin_and_y_up_axes(tmp_path):
    floor, table, wall = expected_layers()
    points, labels = room_points(seed=1, floor_z=-1.3)  # e.g. a camera-centred frame
    y_up = np.column_stack([points[:, 0], points[:, 2], -points[:, 1]])
    scene = load_pointcloud_scene(write_points_ply(tmp_path / "y_up.ply", y_up, labels),
                                  config(axis_transform="swap_yz"))
    assert scene.metadata.floor_height_m == pytest.approx(-1.3, abs=1e-6)
    assert scene.metadata.axis_transform == "swap_yz"
    corners = corner_zones(2)
    np.testing.assert_array_equal(scene.floor[~corners], floor[~corners])
    np.testing.assert_array_equal(scene.obstacles[~corners], (table | wall)[~corners])


def test_metadata_counts_the_points(labelled_room):
    points, labels = room_points()
    scene = load_pointcloud_scene(labelled_room, config(scene_id="r1"))
    extra = scene.metadata.extra
    assert scene.metadata.scene_id == "r1" and scene.metadata.source_path == str(labelled_room)
    assert extra["n_points"] == len(points)
    assert extra["n_floor_points"] == int((labels == FLOOR_ID).sum())
    height = points[:, 2]
    expected_obstacles = (labels != FLOOR_ID) & (height > 0.05) & (height <= 1.25)
    assert extra["n_obstacle_points"] == int(expected_obstacles.sum())


def test_closing_by_a_disc_fills_gaps_but_not_at_the_border():
    assert disc(1).sum() == 5 and disc(2).sum() == 13  # lattice points in the disc
    mask = np.zeros((9, 9), bool)
    mask[:, 0:4] = True
    mask[4, 1] = False  # a one-cell gap, closed
    mask[0:4, 7:9] = True  # a block touching the border: not eroded
    closed = close_mask(mask, 1)
    assert closed[4, 1]
    np.testing.assert_array_equal(closed[0:4, 7:9], True)
    np.testing.assert_array_equal(closed[:, 4:7], False)  # the 3-cell channel stays open


# --------------------------------------------------------------------------- bad input


def test_bad_point_clouds_raise_data_errors(tmp_path):
    with pytest.raises(FlatLandsDataError, match="not found"):
        load_pointcloud_scene(tmp_path / "absent.ply", config())
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n"
                        b"property float x\nproperty float y\nproperty float z\n"
                        b"end_header\n\x00\x01")
    with pytest.raises(FlatLandsDataError, match="cannot read"):
        load_pointcloud_scene(garbage, config())
    empty = write_points_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    with pytest.raises(FlatLandsDataError, match="no vertices"):
        load_pointcloud_scene(empty, config())
    points, labels = room_points()
    plain = write_points_ply(tmp_path / "plain.ply", points)
    with pytest.raises(FlatLandsDataError, match="labels requested"):
        load_pointcloud_scene(plain, config(floor_from="labels"))
    labelled = write_points_ply(tmp_path / "labelled.ply", points, labels)
    with pytest.raises(FlatLandsDataError, match="no floor found"):
        load_pointcloud_scene(labelled, config(floor_labels=(5,)))
    broken = points.copy()
    broken[3, 1] = np.nan
    with pytest.raises(FlatLandsDataError, match="non-finite"):
        load_pointcloud_scene(write_points_ply(tmp_path / "nan.ply", broken), config())


def test_a_mesh_file_is_read_as_its_vertices(tmp_path):
    vertices = np.array([[0.01, 0.01, 0], [1.01, 0.01, 0], [1.01, 1.01, 0], [0.01, 1.01, 0]])
    lines = ["ply", "format ascii 1.0", "element vertex 4", "property float x",
             "property float y", "property float z", "element face 2",
             "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(f"{c:.6f}" for c in v) for v in vertices] + ["3 0 1 2", "3 0 2 3"]
    path = tmp_path / "quad.ply"
    path.write_text("\n".join(lines) + "\n")
    scene = load_pointcloud_scene(path, config(closing_radius_m=0.0))
    assert scene.metadata.extra["n_faces_ignored"] == 2
    # four corner points -> the four corner cells of a 21 x 21 raster
    assert scene.shape == (21, 21) and scene.floor.sum() == 4
    assert scene.floor[0, 0] and scene.floor[20, 20] and scene.floor[0, 20] and scene.floor[20, 0]


def test_bad_config_values_are_refused():
    for bad in ({"closing_radius_m": -0.1}, {"axis_transform": "swap_xz"},
                {"floor_tolerance_m": 2.0}):
        with pytest.raises(ValueError):
            PointCloudSourceConfig(**bad)
