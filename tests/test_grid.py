"""Tests for flatlands.grid: constants (SPEC §1), area pooling, nearest upsampling."""

import numpy as np
import pytest

from flatlands import grid


def test_canonical_grid_covers_ten_metres():
    assert grid.GRID_SIZE == 256
    assert grid.CELL_SIZE_M == 0.0390625
    assert grid.GRID_SIZE * grid.CELL_SIZE_M == pytest.approx(10.0, abs=1e-12)
    assert grid.EXTENT_M == pytest.approx(10.0, abs=1e-12)


def test_camera_anchor_gives_view_extents():
    row, col = grid.CAMERA_CELL
    assert (row, col) == (192, 128)
    cell = grid.CELL_SIZE_M
    assert row * cell == pytest.approx(7.5)  # ahead (towards row 0)
    assert (grid.GRID_SIZE - row) * cell == pytest.approx(2.5)  # behind
    assert col * cell == pytest.approx(5.0)  # left
    assert (grid.GRID_SIZE - col) * cell == pytest.approx(5.0)  # right


@pytest.mark.parametrize(("resolution", "factor"), [(256, 1), (128, 2), (64, 4), (1, 256)])
def test_pool_factor(resolution, factor):
    assert grid.pool_factor(resolution) == factor


@pytest.mark.parametrize("resolution", [0, -64, 100, 512])
def test_pool_factor_rejects_non_divisors(resolution):
    with pytest.raises(ValueError):
        grid.pool_factor(resolution)


def test_area_pool_hand_worked_means():
    maps = np.array(
        [[1, 1, 0, 0],
         [1, 1, 0, 1],
         [1, 0, 0, 0],
         [0, 0, 1, 1]],
        dtype=bool,
    )
    pooled = grid.area_pool(maps, 2)
    assert pooled.dtype == np.float32
    np.testing.assert_array_equal(pooled, np.array([[1.0, 0.25], [0.25, 0.5]], np.float32))


def test_area_pool_keeps_leading_axes():
    maps = np.arange(2 * 3 * 4 * 6, dtype=np.float32).reshape(2, 3, 4, 6)
    pooled = grid.area_pool(maps, 2)
    assert pooled.shape == (2, 3, 2, 3)
    assert pooled[1, 2, 1, 2] == np.mean(maps[1, 2, 2:4, 4:6])


def test_area_pool_binary_threshold_is_inclusive_at_half():
    maps = np.array(
        [[1, 1, 1, 0],
         [0, 1, 0, 0],
         [1, 0, 0, 0],
         [0, 0, 0, 0]],
        dtype=bool,
    )
    # block means: 0.75, 0.25 / 0.25, 0.0 ; a mean of exactly 0.5 is floor
    np.testing.assert_array_equal(
        grid.area_pool_binary(maps, 2), np.array([[True, False], [False, False]])
    )
    half = np.array([[1, 0], [1, 0]], dtype=bool)
    assert grid.area_pool_binary(half, 2).tolist() == [[True]]
    quarter = np.array([[1, 0], [0, 0]], dtype=bool)
    assert grid.area_pool_binary(quarter, 2).tolist() == [[False]]


def test_area_pool_binary_factor_one_uses_same_threshold():
    fractions = np.array([[0.0, 0.3], [0.5, 0.9]], dtype=np.float32)
    np.testing.assert_array_equal(
        grid.area_pool_binary(fractions, 1), np.array([[False, False], [True, True]])
    )
    maps = np.array([[True, False]])
    result = grid.area_pool_binary(maps, 1)
    np.testing.assert_array_equal(result, maps)
    assert result is not maps


@pytest.mark.parametrize("factor", [1, 2, 4])
def test_upsample_then_pool_is_identity(factor):
    rng = np.random.default_rng(0)
    maps = rng.random((3, 8, 8)) < 0.5
    up = grid.upsample_nearest(maps, factor)
    assert up.shape == (3, 8 * factor, 8 * factor)
    assert up.dtype == np.bool_
    np.testing.assert_array_equal(grid.area_pool_binary(up, factor), maps)
    values = rng.random((8, 8)).astype(np.float32)
    np.testing.assert_allclose(grid.area_pool(grid.upsample_nearest(values, factor), factor),
                               values, rtol=1e-6)


def test_upsample_nearest_hand_worked():
    maps = np.array([[1, 2], [3, 4]])
    np.testing.assert_array_equal(
        grid.upsample_nearest(maps, 2),
        np.array([[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 4, 4], [3, 3, 4, 4]]),
    )


@pytest.mark.parametrize("factor", [0, -1])
def test_bad_factors_raise(factor):
    maps = np.zeros((4, 4), bool)
    with pytest.raises(ValueError):
        grid.area_pool(maps, factor)
    with pytest.raises(ValueError):
        grid.area_pool_binary(maps, factor)
    with pytest.raises(ValueError):
        grid.upsample_nearest(maps, factor)


def test_area_pool_rejects_indivisible_size():
    with pytest.raises(ValueError):
        grid.area_pool(np.zeros((6, 6), bool), 4)
    with pytest.raises(ValueError):
        grid.area_pool_binary(np.zeros((4, 6), bool), 4)


def test_to_canonical():
    maps = np.zeros((2, 64, 64), bool)
    maps[:, 10, 20] = True
    canonical = grid.to_canonical(maps)
    assert canonical.shape == (2, 256, 256)
    assert canonical[:, 40:44, 80:84].all()
    assert canonical.sum() == 2 * 16
    np.testing.assert_array_equal(grid.to_canonical(canonical), canonical)
    with pytest.raises(ValueError):
        grid.to_canonical(np.zeros((64, 32), bool))
    with pytest.raises(ValueError):
        grid.to_canonical(np.zeros((100, 100), bool))
