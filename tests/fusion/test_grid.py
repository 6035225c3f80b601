"""The fused grid: frames with known poses fuse to the union of what they saw, a pose
error of a known size moves the map by that size, log-odds accumulate and clip, windows
and write-back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.fusion.grid import LOG_ODDS_HIT, LOG_ODDS_MAX, FusedGrid, Pose2D
from flatlands.grid import CELLS_PER_METRE

CELL = 1 / CELLS_PER_METRE


def room(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The true floor in map coordinates (metres): a 6 m x 5 m room with a pillar."""
    inside = (x > -3.0) & (x < 3.0) & (y > -1.0) & (y < 4.0)
    pillar = (np.abs(x - 1.0) < 0.3) & (np.abs(y - 2.0) < 0.3)
    return inside & ~pillar


def view(pose: Pose2D, half: str) -> tuple[np.ndarray, np.ndarray]:
    """The egocentric (F_obs, O) of a camera at ``pose`` that sees the left or the right
    half of its window, computed cell by cell from the room (independent of the grid's
    affine code): an ego cell centre (x right, y forward) is at
    ``p + x (cos t, sin t) + y (-sin t, cos t)`` on the map."""
    rows, cols = np.mgrid[0:256, 0:256]
    x, y = (cols - 128) * CELL, (192 - rows) * CELL
    cos, sin = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    map_x = pose.x_m + x * cos - y * sin
    map_y = pose.y_m + x * sin + y * cos
    footprint = (cols < 128) if half == "left" else (cols >= 128)
    return room(map_x, map_y) & footprint, footprint


def map_coordinates(grid: FusedGrid) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
    return (cols - grid.origin[1]) * CELL, (grid.origin[0] - rows) * CELL


def test_one_frame_at_the_origin_is_its_own_map():
    grid = FusedGrid()
    observed_floor, footprint = view(Pose2D(), "left")
    assert grid.insert(observed_floor, footprint, Pose2D()) == footprint.sum()
    assert grid.shape == (256, 256)
    assert np.array_equal(grid.observed(), footprint)
    assert np.array_equal(grid.observed_floor(), observed_floor)


def test_two_frames_seeing_two_halves_of_a_room_fuse_to_the_union_exactly():
    # the second camera stands 40 cells right and 24 ahead, turned a quarter left: its
    # window lies on the lattice of the first, so nearest-cell resampling is exact
    second = Pose2D(40 * CELL, 24 * CELL, math.pi / 2)
    grid = FusedGrid()
    seen = []
    for pose, half in ((Pose2D(), "left"), (second, "right")):
        observed_floor, footprint = view(pose, half)
        grid.insert(observed_floor, footprint, pose)
        seen.append((pose, half))
    x, y = map_coordinates(grid)
    # which map cells each camera saw, from the cameras' own geometry
    covered = np.zeros(grid.shape, dtype=bool)
    for pose, half in seen:
        cos, sin = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        ego_x = (x - pose.x_m) * cos + (y - pose.y_m) * sin
        ego_y = -(x - pose.x_m) * sin + (y - pose.y_m) * cos
        col = np.floor(128.5 + CELLS_PER_METRE * ego_x)
        row = np.floor(192.5 - CELLS_PER_METRE * ego_y)
        on_window = (row >= 0) & (row < 256) & (col >= 0) & (col < 256)
        covered |= on_window & ((col < 128) if half == "left" else (col >= 128))
    assert grid.shape != (256, 256)  # the second window ran off the first grid
    assert np.array_equal(grid.observed(), covered)
    assert np.array_equal(grid.observed_floor(), covered & room(x, y))
    both = grid.observations == 2
    assert both.any()  # the halves overlap, and the overlap agrees
    assert np.allclose(grid.log_odds[both & room(x, y)], 2 * LOG_ODDS_HIT)


@pytest.mark.parametrize("error_cells", [(10, 0), (0, -7), (13, 5)])
def test_a_pose_error_shifts_the_fused_map_by_its_size(error_cells):
    observed_floor, footprint = view(Pose2D(), "left")
    truth, shifted = FusedGrid(), FusedGrid()
    truth.insert(observed_floor, footprint, Pose2D())
    right, ahead = error_cells
    shifted.insert(observed_floor, footprint, Pose2D(right * CELL, ahead * CELL, 0.0))
    assert shifted.observed().sum() == truth.observed().sum()
    # the map cell of each floor cell moves by (-ahead rows, +right cols)
    true_cells = np.argwhere(truth.observed_floor()) - np.array(truth.origin, dtype=int)
    moved_cells = np.argwhere(shifted.observed_floor()) - np.array(shifted.origin, dtype=int)
    expected = true_cells + np.array([-ahead, right])
    assert sorted(map(tuple, moved_cells)) == sorted(map(tuple, expected))


def test_a_heading_error_of_a_quarter_turn_rotates_the_map_about_the_camera():
    observed_floor, footprint = view(Pose2D(), "right")
    grid = FusedGrid()
    grid.insert(observed_floor, footprint, Pose2D(0.0, 0.0, math.pi / 2))
    camera = np.array(grid.origin, dtype=int)
    cells = np.argwhere(grid.observed_floor()) - camera
    ego = np.argwhere(observed_floor) - np.array([192, 128])
    # turning left by 90 degrees: ego forward (-row) becomes map -x (-col), ego right
    # (+col) becomes map forward (-row)
    expected = np.stack([-ego[:, 1], ego[:, 0]], axis=1)
    assert sorted(map(tuple, cells)) == sorted(map(tuple, expected))


def test_log_odds_add_up_cancel_and_clip():
    floor = np.zeros((256, 256), dtype=bool)
    floor[100, 100] = True
    footprint = floor.copy()
    grid = FusedGrid()
    grid.insert(floor, footprint, Pose2D())
    grid.insert(np.zeros_like(floor), footprint, Pose2D())  # seen as non-floor
    assert grid.log_odds[100, 100] == 0 and grid.observations[100, 100] == 2
    assert not grid.observed_floor()[100, 100] and grid.observed()[100, 100]
    for _ in range(5):
        grid.insert(floor, footprint, Pose2D())
    assert grid.log_odds[100, 100] == pytest.approx(LOG_ODDS_MAX)
    assert grid.floor_probability()[100, 100] == pytest.approx(0.99)


def test_the_window_is_the_evidence_and_never_observed_cells_are_its_u():
    observed_floor, footprint = view(Pose2D(), "left")
    grid = FusedGrid()
    grid.insert(observed_floor, footprint, Pose2D())
    window_floor, unobserved = grid.window(Pose2D())
    assert np.array_equal(window_floor, observed_floor)
    assert np.array_equal(unobserved, ~footprint)
    # 20 cells further ahead: the window's bottom 20 rows come from the map's next rows,
    # its top 20 rows lie off the map and are unobserved
    window_floor, unobserved = grid.window(Pose2D(0.0, 20 * CELL, 0.0))
    assert np.array_equal(window_floor[20:], observed_floor[:-20])
    assert unobserved[:20].all()


def test_completions_fill_only_cells_never_observed():
    observed_floor, footprint = view(Pose2D(), "left")
    grid = FusedGrid()
    grid.insert(observed_floor, footprint, Pose2D())
    probability = np.full((256, 256), 0.25, dtype=np.float32)
    agree = np.zeros((256, 256), dtype=bool)
    agree[:, :128] = True
    written = grid.write_completion(probability, Pose2D(), agree=agree)
    assert written == (~footprint).sum()
    result = grid.floor_probability()
    assert np.allclose(result[~footprint], 0.25)
    # the samples' agreement lands on the same cells, NaN on the observed ones
    assert np.array_equal(grid.completed_agree[~footprint], agree[~footprint].astype(float))
    assert np.isnan(grid.completed_agree[footprint]).all()
    # a one-sample completion sets no condition: NaN where it writes
    grid.write_completion(probability, Pose2D())
    assert np.isnan(grid.completed_agree).all()
    assert np.allclose(result[observed_floor], 0.8) and np.allclose(
        result[footprint & ~observed_floor], 0.2)
    # a window elsewhere: cells it never covers stay unknown (NaN)
    grid.insert(observed_floor, footprint, Pose2D(0.0, 300 * CELL, 0.0))
    assert np.isnan(grid.floor_probability()).any()
    with pytest.raises(ValueError, match="256 x 256"):
        grid.write_completion(probability[:10], Pose2D())
    with pytest.raises(ValueError, match="inside the footprint"):
        grid.insert(observed_floor, np.zeros_like(footprint), Pose2D())


def test_cell_of_finds_the_camera_after_growth():
    grid = FusedGrid()
    floor = np.zeros((256, 256), dtype=bool)
    floor[192, 128] = True  # the camera's own cell
    pose = Pose2D(-9.0, 7.5, 0.3)
    grid.insert(floor, floor, pose)
    assert grid.origin != (192.0, 128.0)
    assert tuple(np.argwhere(grid.observed_floor())[0]) == grid.cell_of(pose.x_m, pose.y_m)
