"""The canonical BEV grid (SPEC §1) and resampling between resolutions.

The canonical map is 256 x 256 cells at 25.6 cells/m (10 m x 10 m). Array index is
``[row, col]`` with row 0 at the top; the camera sits at the centre of cell
``(192, 128)`` looking towards row 0 ("forward" = -row, "right" = +col).

Other resolutions are the canonical map area-pooled by an integer factor; predictions
come back by nearest-neighbour upsampling, so every score is taken on 256 x 256.
"""

from __future__ import annotations

import numpy as np

GRID_SIZE: int = 256
"""Cells per side of the canonical map."""

CELLS_PER_METRE: float = 25.6
"""Canonical resolution (cells per metre)."""

CELL_SIZE_M: float = 1.0 / CELLS_PER_METRE
"""Side of one canonical cell in metres (0.0390625 m)."""

EXTENT_M: float = GRID_SIZE * CELL_SIZE_M
"""Side of the canonical map in metres (10 m)."""

CAMERA_CELL: tuple[int, int] = (192, 128)
"""``(row, col)`` of the cell whose centre is the camera's floor position."""

CAMERA_HEIGHT_M: float = 1.25
"""Height of the optical centre above the floor (also the robot ceiling)."""

HFOV_DEG: float = 90.0
"""Horizontal field of view of the virtual camera."""

IMAGE_SIZE: tuple[int, int] = (640, 480)
"""Virtual camera image ``(width, height)`` in pixels."""

SUPERSAMPLING: int = 4
"""Default synthesis supersampling factor (1024 x 1024 over the same 10 m window)."""


def pool_factor(resolution: int, base: int = GRID_SIZE) -> int:
    """Return the integer factor that pools a ``base`` grid to ``resolution``.

    Raises:
        ValueError: if ``resolution`` does not divide ``base``.
    """
    if resolution <= 0 or base % resolution != 0:
        raise ValueError(
            f"resolution {resolution} is not an integer divisor of the {base} x {base} grid"
        )
    return base // resolution


def area_pool(maps: np.ndarray, factor: int) -> np.ndarray:
    """Average-pool the last two axes by ``factor`` (area pooling).

    Args:
        maps: array ``(..., H, W)`` of bool or float; ``H`` and ``W`` divisible by ``factor``.
        factor: integer pooling factor (1 returns a float copy).

    Returns:
        float32 array ``(..., H / factor, W / factor)`` of the mean of each block.
    """
    if factor < 1:
        raise ValueError(f"pool factor must be >= 1, got {factor}")
    *lead, height, width = maps.shape
    if height % factor or width % factor:
        raise ValueError(f"map of size {height} x {width} is not divisible by factor {factor}")
    blocks = maps.astype(np.float32, copy=False).reshape(
        *lead, height // factor, factor, width // factor, factor
    )
    return blocks.mean(axis=(-3, -1), dtype=np.float32)


def area_pool_binary(maps: np.ndarray, factor: int) -> np.ndarray:
    """Area-pool a binary map and binarise at >= 0.5 (SPEC §1). Returns bool ``(..., h, w)``."""
    if factor == 1:
        return np.asarray(maps) >= 0.5  # same threshold as the pooled path, also for floats
    return area_pool(maps, factor) >= 0.5


def upsample_nearest(maps: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upsampling of the last two axes by an integer ``factor``.

    Args:
        maps: array ``(..., h, w)``.

    Returns:
        array ``(..., h * factor, w * factor)`` of the same dtype.
    """
    if factor < 1:
        raise ValueError(f"upsample factor must be >= 1, got {factor}")
    if factor == 1:
        return maps.copy()
    return np.repeat(np.repeat(maps, factor, axis=-2), factor, axis=-1)


def to_canonical(maps: np.ndarray) -> np.ndarray:
    """Bring maps ``(..., h, w)`` at a pooled resolution back to 256 x 256 by nearest upsampling."""
    height, width = maps.shape[-2:]
    if height != width:
        raise ValueError(f"maps must be square, got {height} x {width}")
    return upsample_nearest(maps, pool_factor(height))
