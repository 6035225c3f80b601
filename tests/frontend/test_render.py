"""The scene renderer, checked against closed forms and brute-force sums.

- a flat floor seen from 1.25 m at pitch 0: pixel row v below the horizon has z-depth
  ``1.25 fy / (v - cy)`` in every column, and nothing is hit above the horizon;
- a 0.5 m block 1.25 m tall, 3 m ahead and 0.5-1.0 m to the right of a camera heading
  +y: it fills exactly the pixel columns its corners project to, on the right;
- mesh areas and normals: floor area = floor cells x cell area, vertical wall area = the
  sum over neighbouring cell pairs of the height difference x cell side, every wall faces
  the lower side;
- the front end on a rendering recovers the camera height and pitch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.frontend.pipeline import observe_frame
from flatlands.frontend.render import (
    LabelSegmenter,
    camera_axes,
    face_is_floor,
    render_view,
    scene_mesh,
)
from flatlands.scenes.scene import BEVScene, SceneMetadata
from flatlands.synthesis.config import CameraConfig


def make_scene(floor: np.ndarray, height: np.ndarray, valid: np.ndarray, resolution: float,
               origin: tuple[float, float] = (0.0, 0.0)) -> BEVScene:
    scene = BEVScene(floor=floor, height=height.astype(np.float32), valid=valid,
                     resolution_m=resolution, origin_m=origin,
                     metadata=SceneMetadata(source="Test", scene_id="test"))
    scene.check()
    return scene


def flat_scene(size_m: float = 20.0, resolution: float = 0.5) -> BEVScene:
    cells = round(size_m / resolution)
    floor = np.ones((cells, cells), dtype=bool)
    return make_scene(floor, np.zeros(floor.shape), floor.copy(), resolution)


def block_scene() -> BEVScene:
    """20 m x 20 m floor at 0.1 m; a block x in [10.5, 11.0], y in [13.0, 13.5], 1.25 m."""
    scene = flat_scene(resolution=0.1)
    rows = scene.shape[0]
    row_of = lambda y: rows - round(y / 0.1)  # noqa: E731  (row whose top edge is at y)
    block = (slice(row_of(13.5), row_of(13.0)), slice(105, 110))
    scene.floor[block] = False
    scene.height[block] = 1.25
    scene.check()
    return scene


def test_flat_floor_depth_is_the_closed_form():
    mesh = scene_mesh(flat_scene())
    assert len(mesh.faces) == 2 * 40  # one quad per row of 40 floor cells
    view = render_view(mesh, None, (10.0, 10.0), heading_deg=30.0)
    k = view.intrinsics
    assert (k.width, k.height, k.cx, k.cy) == (640, 480, 320, 240)  # Intrinsics.from_fov
    assert k.fx == pytest.approx(320) and k.fy == pytest.approx(320)
    depth = view.depth_m.astype(np.float64)
    assert not (depth[: int(k.cy) + 1] > 0).any()  # horizon row and above: no hit
    assert not view.floor_label[: int(k.cy) + 1].any()
    rows = np.arange(k.height, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        expected = np.broadcast_to(1.25 * k.fy / (rows - k.cy), depth.shape)
    # a hit at z-depth Z lies within sqrt(2) Z of the camera: inside the 20 m square
    # (10 m from the camera) for every column when Z < 7 m
    near = expected < 7.0
    near[: int(k.cy) + 1] = False
    assert near.any() and (depth[near] > 0).all()
    np.testing.assert_allclose(depth[near], expected[near], rtol=1e-6)
    hit = depth > 0
    np.testing.assert_allclose(depth[hit], expected[hit], rtol=1e-6)  # every hit is floor
    assert np.array_equal(view.floor_label, hit)


def test_block_appears_in_the_expected_columns():
    mesh = scene_mesh(block_scene())
    view = render_view(mesh, None, (10.0, 10.0), heading_deg=90.0)
    k = view.intrinsics
    # camera +X is world +x when heading +y; the block spans X in [0.5, 1.0], Z in [3, 3.5]:
    # its silhouette runs from the far-left corner (0.5, 3.5) to the near-right (1.0, 3.0)
    u_left, u_right = k.cx + k.fx * 0.5 / 3.5, k.cx + k.fx * 1.0 / 3.0
    row = 250  # 10 px below the horizon: the floor beyond the scene, or the block
    columns = np.flatnonzero(view.depth_m[row] > 0)
    assert columns[0] == math.ceil(u_left) and columns[-1] == math.floor(u_right)
    assert len(columns) == columns[-1] - columns[0] + 1
    assert not view.floor_label[row].any()
    front = np.arange(math.ceil(k.cx + k.fx * 0.5 / 3.0), columns[-1] + 1)
    np.testing.assert_allclose(view.depth_m[row, front], 3.0, rtol=1e-6)
    side = np.arange(columns[0], front[0])
    assert ((view.depth_m[row, side] > 3.0) & (view.depth_m[row, side] < 3.5)).all()
    # nearer rows: the floor in front of the block (z-depth 2.5 m at v = 400) is floor
    assert view.floor_label[400].all()
    np.testing.assert_allclose(view.depth_m[400], 1.25 * k.fy / (400 - k.cy), rtol=1e-6)
    # the block's face at Z = 3 is hit where the ray is below 1.25 m and above the floor
    block_rows = np.flatnonzero(np.isclose(view.depth_m[:, 400], 3.0, rtol=1e-6))
    assert int(k.cy) <= block_rows.min() <= int(k.cy) + 1  # the horizon row grazes its top
    assert block_rows.max() == math.floor(k.cy + k.fy * 1.25 / 3.0)
    assert not view.floor_label[block_rows, 400].any()


def test_camera_axes_are_a_rotation_with_the_heading_and_pitch():
    axes = camera_axes(90.0, pitch_deg=-15.0)
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    np.testing.assert_allclose(axes[:, 0], [1.0, 0.0, 0.0], atol=1e-12)  # right = +x
    pitch = math.radians(-15.0)
    np.testing.assert_allclose(axes[:, 2], [0.0, math.cos(pitch), math.sin(pitch)],
                               atol=1e-12)  # looks along +y, 15 deg down


def _surface(scene: BEVScene) -> np.ndarray:
    """Per cell: the height of its top (0 for floor, holes and invalid cells)."""
    return np.where(scene.valid & ~scene.floor, scene.height, 0.0)


def random_scene(seed: int = 0) -> BEVScene:
    rng = np.random.default_rng(seed)
    shape = (12, 15)
    valid = rng.random(shape) < 0.85
    kind = rng.integers(0, 5, shape)  # 0-1 floor, 2 hole, 3-4 obstacles
    floor = valid & (kind <= 1)
    levels = np.array([0.3, 0.8, 1.25])
    height = np.where(valid & (kind >= 3), levels[rng.integers(0, 3, shape)], 0.0)
    return make_scene(floor, height, valid, 0.25, origin=(-1.0, 2.0))


def test_mesh_areas_and_outward_normals_match_a_brute_force_count():
    scene = random_scene()
    mesh = scene_mesh(scene)
    labels = face_is_floor(mesh)
    res = scene.resolution_m
    normals, areas, centres = mesh.face_normals, mesh.area_faces, mesh.triangles_center
    horizontal = np.abs(normals[:, 2]) > 0.999
    vertical = np.abs(normals[:, 2]) < 1e-9
    assert (horizontal | vertical).all() and (normals[horizontal, 2] > 0).all()  # tops face up
    assert areas[labels].sum() == pytest.approx(scene.floor.sum() * res**2)
    assert (horizontal[labels]).all()
    tops = horizontal & ~labels
    other_valid = scene.valid & ~scene.floor
    assert areas[tops].sum() == pytest.approx(other_valid.sum() * res**2)
    # brute force: every pair of neighbouring cells (and each edge cell with the outside)
    surface = np.pad(_surface(scene), 1)
    wall_area = 0.0
    for r in range(surface.shape[0]):
        for c in range(surface.shape[1]):
            if r + 1 < surface.shape[0]:
                wall_area += abs(surface[r, c] - surface[r + 1, c]) * res
            if c + 1 < surface.shape[1]:
                wall_area += abs(surface[r, c] - surface[r, c + 1]) * res
    assert areas[vertical].sum() == pytest.approx(wall_area)
    # every wall faces its lower side: just in front the top is below the face, just behind
    # it is above
    x, y, z = centres[vertical].T
    nx, ny = normals[vertical, 0], normals[vertical, 1]
    heights = _surface(scene)

    def top_at(px: np.ndarray, py: np.ndarray) -> np.ndarray:
        row, col = scene.cell_of(px, py)
        inside = (row >= 0) & (row < scene.shape[0]) & (col >= 0) & (col < scene.shape[1])
        return np.where(inside, heights[np.clip(row, 0, scene.shape[0] - 1),
                                        np.clip(col, 0, scene.shape[1] - 1)], 0.0)

    step = 0.25 * res
    assert (top_at(x + step * nx, y + step * ny) < z).all()
    assert (top_at(x - step * nx, y - step * ny) > z).all()
    # an invalid cell has no top face: a ray straight down through its centre escapes
    row, col = np.argwhere(~scene.valid)[0]
    cx, cy = scene.cell_centre(row, col)
    assert not mesh.ray.intersects_any([[float(cx), float(cy), 5.0]], [[0.0, 0.0, -1.0]])[0]


def test_runs_of_equal_cells_merge_into_one_quad():
    floor = np.ones((3, 8), dtype=bool)
    height = np.zeros((3, 8))
    floor[1, 2:6] = False
    height[1, 2:6] = 1.0  # one 4-cell block
    mesh = scene_mesh(make_scene(floor, height, np.ones_like(floor), 0.1))
    # tops: 1 + (1 + 1 block + 1) + 1 runs; walls: north, south (one run each), east, west
    assert len(mesh.faces) == 2 * (5 + 4)


def test_front_end_on_a_rendering_recovers_the_camera():
    mesh = scene_mesh(block_scene())
    for pitch in (0.0, -15.0):
        view = render_view(mesh, None, (10.0, 10.0), 90.0, CameraConfig(pitch_deg=pitch))
        rgb = np.zeros((*view.depth_m.shape, 3), dtype=np.uint8)
        frame = observe_frame(rgb, view.depth_m, view.intrinsics, floor="segformer",
                              segmenter=LabelSegmenter(view.floor_label))
        assert abs(frame.camera_height_m - 1.25) < 0.02
        assert frame.pitch_deg == pytest.approx(-pitch, abs=0.2)  # > 0 looks down
        # the block (0.5-1.0 m right, 3-3.5 m ahead) is never floor on the map (grid rule
        # of SPEC §1 applied by hand), and its front face, at 3 m, is seen
        r0, front = math.floor(192.5 - 25.6 * 3.45), math.floor(192.5 - 25.6 * 3.0)
        c0, c1 = math.floor(128.5 + 25.6 * 0.55), math.floor(128.5 + 25.6 * 0.95)
        assert not frame.observed_floor[r0:front + 1, c0:c1 + 1].any()
        assert frame.footprint[front, c0:c1 + 1].all()
        assert frame.observed_floor[front + 10, c0:c1 + 1].all()  # the floor before it
