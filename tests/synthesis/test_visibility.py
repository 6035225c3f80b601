"""Viewshed (SPEC §3) against a brute-force line-of-sight oracle and hand-worked facts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.synthesis.config import CameraConfig
from flatlands.synthesis.visibility import viewshed


def line_of_sight_reference(height: np.ndarray, valid: np.ndarray, cell_size_m: float,
                            camera_rc: tuple[float, float], camera: CameraConfig, *,
                            sample_spacing: float = 0.1,
                            cells: np.ndarray | None = None) -> np.ndarray:
    """Brute-force observed footprint, one cell at a time (vectorised across cells only).

    A valid cell c is observed iff the point at height z(c) above its centre projects
    inside the 640 x 480 pinhole image (rotation by the pitch, then perspective division),
    and, sampling the straight 3-D segment from the optical centre to that point every
    ``sample_spacing`` cells of horizontal travel, no sample lies over another valid cell
    whose obstacle height reaches the segment's height there.

    Args:
        height, valid, cell_size_m, camera_rc, camera: as for :func:`viewshed`.
        sample_spacing: horizontal distance between segment samples, cells.
        cells: optional int ``(N,)`` flat indices to decide (default: every cell).

    Returns:
        bool ``(N,)`` for ``cells``, else bool ``(H, W)``.
    """
    rows, cols = height.shape
    flat = np.arange(rows * cols) if cells is None else np.asarray(cells)
    row, col = np.divmod(flat, cols)
    cam_row, cam_col = camera_rc
    z = height.ravel()[flat].astype(np.float64)
    forward = (cam_row - (row + 0.5)) * cell_size_m
    right = (col + 0.5 - cam_col) * cell_size_m
    up = z - camera.height_m
    pitch = math.radians(camera.pitch_deg)
    axis = np.array([math.cos(pitch), 0.0, math.sin(pitch)])     # (forward, right, up)
    image_right = np.array([0.0, 1.0, 0.0])
    image_down = np.array([math.sin(pitch), 0.0, -math.cos(pitch)])
    points = np.stack([forward, right, up], axis=1)
    depth = points @ axis
    focal = (camera.image_width / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        px = camera.image_width / 2 + focal * (points @ image_right) / depth
        py = camera.image_height / 2 + focal * (points @ image_down) / depth
    seen = (valid.ravel()[flat] & (depth > 0) & (px >= 0) & (px <= camera.image_width)
            & (py >= 0) & (py <= camera.image_height))

    distance = np.hypot(forward, right) / cell_size_m            # cells
    todo = np.flatnonzero(seen)
    d_todo = distance[todo]
    dir_row = (row[todo] + 0.5 - cam_row) / np.maximum(d_todo, 1e-12)
    dir_col = (col[todo] + 0.5 - cam_col) / np.maximum(d_todo, 1e-12)
    z_todo, own = z[todo], flat[todo]
    blocked = np.zeros(len(todo), dtype=bool)
    height_flat, valid_flat = height.ravel(), valid.ravel()
    t = sample_spacing
    while True:
        active = np.flatnonzero((t < d_todo) & ~blocked)
        if len(active) == 0:
            break
        b_row = np.floor(cam_row + t * dir_row[active]).astype(np.int64)
        b_col = np.floor(cam_col + t * dir_col[active]).astype(np.int64)
        inside = (b_row >= 0) & (b_row < rows) & (b_col >= 0) & (b_col < cols)
        b = np.where(inside, b_row * cols + b_col, 0)
        segment = camera.height_m + (z_todo[active] - camera.height_m) * t / d_todo[active]
        hits = (inside & (b != own[active]) & valid_flat[b]
                & (height_flat[b] >= segment - 1e-9))
        blocked[active[hits]] = True
        t += sample_spacing
    seen[todo[blocked]] = False
    return seen if cells is not None else seen.reshape(rows, cols)


# ---------------------------------------------------------------- canvases

CAMERA = CameraConfig()
CELL = 0.02                      # metres; 0.02 m cells keep walls and legs several cells wide
SIZE = 400                       # 8 m x 8 m canvas
CAMERA_RC = (350.5, 200.5)       # 1 m from the bottom edge, centred, at a cell centre


def open_canvas(size: int = SIZE) -> tuple[np.ndarray, np.ndarray]:
    """All floor, all valid."""
    return np.zeros((size, size), np.float32), np.ones((size, size), bool)


def cells_ahead(distance_m: float) -> int:
    """Row of the cell on the camera's column whose centre is ``distance_m`` ahead."""
    return math.floor(CAMERA_RC[0] - distance_m / CELL)


def furnished_canvas(seed: int, size: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Walls (full height, 0.1 m thick), tables (0.75 m), beds (0.5 m), counters (0.9 m),
    pillars (full height) and an unscanned (invalid) band, placed at random."""
    rng = np.random.default_rng(seed)
    height, valid = open_canvas(size)
    thick = max(2, round(0.1 / cell))
    for _ in range(5):
        row, col = rng.integers(0, size, 2)
        length = rng.integers(size // 6, size // 2)
        if rng.random() < 0.5:
            height[row:row + thick, col:col + length] = 1.25
        else:
            height[row:row + length, col:col + thick] = 1.25
    for z in (0.75, 0.75, 0.5, 0.9, 0.45, 0.75, 0.5):
        row, col = rng.integers(0, size, 2)
        extent = rng.integers(round(0.4 / cell), round(1.4 / cell), 2)
        height[row:row + extent[0], col:col + extent[1]] = z
    for _ in range(4):
        row, col = rng.integers(0, size, 2)
        side = max(2, round(0.3 / cell))
        height[row:row + side, col:col + side] = 1.25
    valid[:size // 12] = False
    height[~valid] = 0.0
    return height, valid


# ---------------------------------------------------------------- against the oracle


@pytest.mark.parametrize(("seed", "size", "pitch_deg"), [(0, 256, 0.0), (1, 256, 0.0),
                                                        (2, 256, -25.0), (3, 320, 10.0)])
def test_sweep_agrees_with_the_oracle(seed, size, pitch_deg):
    cell = 10.0 / 256                       # the canonical cell: the hardest case (thin walls)
    camera = CameraConfig(pitch_deg=pitch_deg)
    height, valid = furnished_canvas(seed, size, cell)
    camera_rc = (0.75 * size + 0.5, 0.5 * size + 0.5)
    r0, c0 = int(camera_rc[0]), int(camera_rc[1])
    height[r0 - 3:r0 + 4, c0 - 3:c0 + 4] = 0.0   # the camera stands on floor
    observed = viewshed(height, valid, cell, camera_rc, camera)
    reference = line_of_sight_reference(height, valid, cell, camera_rc, camera)
    assert reference.sum() > 0.05 * reference.size       # a real test: much is seen
    assert (height[reference] > 0).sum() > 100             # ... including obstacles
    assert (observed == reference).mean() >= 0.995          # SPEC §3
    seen_by_either = observed | reference
    assert (observed == reference)[seen_by_either].mean() >= 0.97


def test_sweep_agrees_with_the_oracle_on_a_supersampled_canvas():
    cell = 10.0 / 1024                       # the synthesis canvas at s = 4
    size = 640
    height, valid = furnished_canvas(7, size, cell)
    camera_rc = (600.5, 320.5)
    height[590:611, 310:331] = 0.0
    observed = viewshed(height, valid, cell, camera_rc, CAMERA)
    rng = np.random.default_rng(0)
    cells = rng.choice(size * size, 12000, replace=False)
    reference = line_of_sight_reference(height, valid, cell, camera_rc, CAMERA, cells=cells)
    assert reference.mean() > 0.05
    assert (observed.ravel()[cells] == reference).mean() >= 0.998


# ---------------------------------------------------------------- hand-worked facts


def test_full_height_wall_is_seen_and_hides_what_is_behind():
    height, valid = open_canvas()
    wall_near = cells_ahead(3.0)
    height[wall_near - 4:wall_near + 1, :] = 1.25          # 5 rows (0.1 m) of full-height wall
    observed = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    col = int(CAMERA_RC[1])
    assert observed[wall_near, col]                         # the wall's face
    assert not observed[wall_near - 4:wall_near, col].any()  # the wall's inside
    assert not observed[:wall_near - 4, 150:251].any()       # everything behind it
    assert observed[cells_ahead(2.9):cells_ahead(1.7), col].all()  # the floor before it


def test_table_top_is_seen_and_its_shadow_follows_similar_triangles():
    height, valid = open_canvas()
    near_edge, far_edge, table_z = 2.0, 2.6, 0.75
    height[cells_ahead(far_edge) + 1:cells_ahead(near_edge) + 1, 180:221] = table_z
    observed = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    col = int(CAMERA_RC[1])
    # shadow of the far edge ends where (0 - h) / D = (z - h) / d: D = d h / (h - z)
    shadow_end = far_edge * 1.25 / (1.25 - table_z)         # 6.5 m
    assert observed[cells_ahead(far_edge) + 2:cells_ahead(near_edge), col].all()   # top
    assert not observed[cells_ahead(shadow_end - 0.05):cells_ahead(far_edge + 0.05),
                        col].any()                          # floor in the shadow
    assert observed[cells_ahead(6.9):cells_ahead(shadow_end + 0.05), col].all()     # beyond


def test_floor_nearer_than_the_lower_image_edge_is_unseen_at_pitch_zero():
    height, valid = open_canvas()
    observed = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    nearest = 1.25 / math.tan(math.radians(CAMERA.vfov_deg / 2))
    assert nearest == pytest.approx(1.6667, abs=1e-4)
    col = int(CAMERA_RC[1])
    assert not observed[cells_ahead(nearest - 0.03):, col].any()
    assert observed[cells_ahead(6.0):cells_ahead(nearest + 0.03), col].all()


@pytest.mark.parametrize(("size", "cell", "camera_rc"), [(SIZE, CELL, CAMERA_RC),
                                                         (1024, 10 / 1024, (770.0, 514.0))])
def test_open_floor_is_seen_exactly_inside_the_wedge(size, cell, camera_rc):
    height, valid = open_canvas(size)
    observed = viewshed(height, valid, cell, camera_rc, CAMERA)
    rows, cols = np.indices(observed.shape)
    forward = camera_rc[0] - (rows + 0.5)
    right = cols + 0.5 - camera_rc[1]
    assert not observed[np.abs(right) > forward + 1e-9].any()
    beyond_blind_zone = forward * cell > CAMERA.nearest_floor_m + cell
    # floor never occludes floor: every cell inside the wedge is seen
    assert observed[(np.abs(right) < forward - 1.0) & beyond_blind_zone].all()


def test_invalid_cells_are_never_observed_and_never_occlude():
    height, valid = open_canvas()
    rng = np.random.default_rng(3)
    valid &= rng.random(valid.shape) > 0.3
    band = slice(cells_ahead(3.1), cells_ahead(3.0))
    valid[band] = False
    height[band] = 1.25                      # a "wall" outside the scanned extent
    observed = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    assert not (observed & ~valid).any()
    beyond = observed[cells_ahead(6.0):cells_ahead(3.2), 190:211]
    assert beyond[valid[cells_ahead(6.0):cells_ahead(3.2), 190:211]].all()


def test_pitch_down_sees_the_near_floor_and_loses_the_far_floor():
    height, valid = open_canvas()
    col = int(CAMERA_RC[1])
    half_vfov = CAMERA.vfov_deg / 2
    tilted = CameraConfig(pitch_deg=-20.0)
    nearest = 1.25 / math.tan(math.radians(20.0 + half_vfov))      # 0.815 m
    observed = viewshed(height, valid, CELL, CAMERA_RC, tilted)
    level = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    assert not level[cells_ahead(1.2), col]
    assert observed[cells_ahead(6.0):cells_ahead(nearest + 0.03), col].all()
    assert not observed[cells_ahead(nearest - 0.03):, col].any()
    steep = CameraConfig(pitch_deg=-50.0)                           # upper edge below horizon
    farthest = 1.25 / math.tan(math.radians(50.0 - half_vfov))     # 5.36 m
    observed = viewshed(height, valid, CELL, CAMERA_RC, steep)
    assert observed[cells_ahead(farthest - 0.05):cells_ahead(1.0), col].all()
    assert not observed[:cells_ahead(farthest + 0.05), col].any()


def test_equal_elevation_is_not_strictly_greater():
    # every full-height cell has elevation angle exactly 0: a second wall behind a first
    # one, with floor between, is hidden although nothing is higher than it
    height, valid = open_canvas()
    col = int(CAMERA_RC[1])
    first, second = cells_ahead(2.0), cells_ahead(4.0)
    height[first, col - 20:col + 21] = 1.25
    height[second, col - 20:col + 21] = 1.25
    observed = viewshed(height, valid, CELL, CAMERA_RC, CAMERA)
    assert observed[first, col - 5:col + 6].all()
    assert not observed[second, col - 5:col + 6].any()
    assert not observed[second + 1:first, col].any()


def test_camera_on_a_cell_corner_against_a_wall_behind_it():
    # the synthesis canvas puts the camera on a cell corner; a wall right behind it (a
    # camera at the wall's face) must not hide the view ahead
    height, valid = open_canvas()
    camera_rc = (350.0, 200.0)
    height[350:, :] = 1.25
    observed = viewshed(height, valid, CELL, camera_rc, CAMERA)
    cells = np.random.default_rng(0).choice(350 * SIZE, 4000, replace=False)
    reference = line_of_sight_reference(height, valid, CELL, camera_rc, CAMERA, cells=cells)
    assert observed[cells_ahead(6.0):cells_ahead(2.0), 200].all()
    assert reference.mean() > 0.2
    assert (observed.ravel()[cells] == reference).mean() >= 0.999


def test_rejects_heights_above_the_ceiling():
    height, valid = open_canvas(20)
    height[3, 3] = 1.5
    with pytest.raises(ValueError, match=r"\[0, 1\.25\]"):
        viewshed(height, valid, CELL, (15.5, 10.5), CAMERA)
