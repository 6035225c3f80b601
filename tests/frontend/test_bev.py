"""Rasterising floor-frame points: the grid rule and the F_obs / O / V / U semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.frontend import BEVConfig, floor_frame_to_cells, rasterise, valid_region


def point_at(row: int, col: int, z: float = 0.0) -> list[float]:
    """Floor-frame point at the centre of a cell (inverse of the grid rule)."""
    return [(col - 128) / 25.6, (192 - row) / 25.6, z]


def assert_invariants(bev) -> None:
    assert not (bev.observed_floor & ~bev.footprint).any()
    assert not (bev.footprint & ~bev.valid).any()
    assert np.array_equal(bev.unobserved, bev.valid & ~bev.footprint)
    assert not (bev.observed_floor & bev.unobserved).any()
    assert not (bev.obstacle & bev.observed_floor).any()
    for name in ("observed_floor", "footprint", "valid", "unobserved", "obstacle"):
        values = getattr(bev, name)
        assert values.dtype == np.bool_ and values.shape == (256, 256)


def test_grid_rule_by_hand():
    points = np.array([
        [0.0, 1.0],      # floor(192.5 - 25.6) = 166, floor(128.5) = 128
        [0.0, 0.0],      # the camera cell
        [1.0, 0.0],      # col floor(128.5 + 25.6) = 154
        [-0.5, -1.0],    # row floor(192.5 + 25.6) = 218, col floor(128.5 - 12.8) = 115
        [0.0, 7.5],      # row floor(0.5) = 0: the top row
        [0.0, 7.52],     # row floor(-0.012) = -1: off the canvas
        [-5.0, 0.0],     # col floor(0.5) = 0
        [5.0, 0.0],      # col floor(256.5) = 256: off
        [np.nan, 0.0],
        [1e30, -1e30],
    ])
    rows, cols, inside = floor_frame_to_cells(points)
    assert rows[:5].tolist() == [166, 192, 192, 218, 0]
    assert cols[:5].tolist() == [128, 128, 154, 115, 128]
    assert inside.tolist() == [True] * 5 + [False, True, False, False, False]
    assert (rows[6], cols[6]) == (192, 0)
    assert rows.dtype == np.int64 and rows.min() >= -1 and cols.max() <= 256
    rows3, cols3, _ = floor_frame_to_cells(np.column_stack([points, np.ones(len(points))]))
    assert np.array_equal(rows3, rows) and np.array_equal(cols3, cols)


def test_floor_obstacle_and_height_band():
    floor = np.array([point_at(100, 100), point_at(100, 101), point_at(100, 102),
                      point_at(100, 103), point_at(100, 104), point_at(100, 105)])
    obstacle = np.array([
        point_at(100, 101, z=0.30),    # an obstacle on a floor cell: not floor, observed
        point_at(100, 102, z=0.02),    # floor-level clutter: ignored, the cell stays floor
        point_at(100, 103, z=0.05),    # band is (0.05, 1.25]: 0.05 itself is ignored
        point_at(100, 104, z=1.25),    # ... and 1.25 counts
        point_at(100, 105, z=1.30),    # above the robot ceiling: ignored
        point_at(50, 50, z=0.5),       # an obstacle cell with no floor point: observed
        point_at(60, 60, z=0.01),      # only a low non-floor point: not observed
        point_at(10, 300, z=0.5),      # off the canvas
    ])
    bev = rasterise(floor, obstacle, BEVConfig(close_holes=0))
    assert_invariants(bev)
    f_obs, footprint = bev.observed_floor, bev.footprint
    assert [bool(f_obs[100, col]) for col in range(100, 106)] == [True, False, True, True,
                                                                    False, True]
    assert footprint[100, 100:106].all()
    assert footprint[50, 50] and not f_obs[50, 50] and bev.obstacle[50, 50]
    assert not footprint[60, 60] and bev.unobserved[60, 60]
    assert f_obs.sum() == 4 and footprint.sum() == 7 and bev.obstacle.sum() == 3
    assert bev.counts == {
        "floor_points": 6, "obstacle_points": 4, "ignored_points": 4, "off_grid_points": 1,
        "observed_floor_cells": 4, "footprint_cells": 7, "valid_cells": 256 * 256,
        "unobserved_cells": 256 * 256 - 7,
    }


def floor_block(top: int, left: int, size: int, holes=()) -> np.ndarray:
    return np.array([point_at(row, col) for row in range(top, top + size)
                     for col in range(left, left + size) if (row, col) not in holes])


def test_closing_fills_one_cell_holes_but_not_obstacles():
    floor = floor_block(100, 100, 7, holes={(103, 103), (105, 101)})
    obstacle = np.array([point_at(102, 105, z=0.4)])  # inside the block
    open_maps = rasterise(floor, obstacle, BEVConfig(close_holes=0))
    closed = rasterise(floor, obstacle, BEVConfig(close_holes=1))
    for bev in (open_maps, closed):
        assert_invariants(bev)
        assert not bev.observed_floor[102, 105] and bev.footprint[102, 105]
    assert not open_maps.footprint[103, 103] and not open_maps.observed_floor[105, 101]
    assert closed.observed_floor[103, 103] and closed.observed_floor[105, 101]
    # closing never reaches past the block's outline
    assert closed.footprint.sum() == 49 and closed.observed_floor.sum() == 48
    # at the canvas edge the closing only adds: the corner block keeps all its cells
    corner = rasterise(floor_block(0, 0, 3), np.zeros((0, 3)), BEVConfig(close_holes=2))
    assert corner.observed_floor[:3, :3].all() and corner.observed_floor.sum() == 9


def test_range_disc_limits_valid():
    valid = valid_region(1.0)
    assert valid[192, 128] and valid[192, 128 + 25] and not valid[192, 128 + 26]  # 0.98 / 1.02 m
    assert valid[192 - 18, 128 + 18] and not valid[192 - 19, 128 + 18]  # 25.5 / 26.2 cells
    assert abs(valid.sum() - math.pi * 25.6**2) < 0.02 * math.pi * 25.6**2
    assert valid_region(None).all()
    floor = np.array([point_at(192 - 10, 128), point_at(192 - 40, 128)])  # 0.39 m, 1.56 m
    bev = rasterise(floor, [], BEVConfig(range_m=1.0, close_holes=0))
    assert_invariants(bev)
    assert bev.observed_floor[182, 128] and not bev.observed_floor[152, 128]
    assert not bev.unobserved[152, 128] and not bev.valid[152, 128]  # outside V: neither
    assert bev.unobserved.sum() == valid.sum() - 1


def test_bad_inputs():
    with pytest.raises(ValueError, match="floor_points"):
        rasterise(np.zeros((3, 2)), [])
    with pytest.raises(ValueError, match="obstacle_points"):
        rasterise([], np.array([[np.nan, 0.0, 0.5]]))
    with pytest.raises(ValueError, match="min_obstacle_height_m"):
        BEVConfig(min_obstacle_height_m=1.0, max_obstacle_height_m=0.5)
    with pytest.raises(ValueError, match="range_m"):
        BEVConfig(range_m=0.0)
    empty = rasterise([], [])
    assert_invariants(empty)
    assert empty.unobserved.all() and empty.counts["floor_points"] == 0
