"""Rasterising floor-frame points onto the canonical BEV grid (SPEC §1, §2).

Input points are in the floor frame of :mod:`flatlands.frontend.geometry` (x right,
y forward, z up, metres; the camera above the origin). A point at forward ``y`` and right
``x`` falls in cell ``row = floor(192.5 - 25.6 y)``, ``col = floor(128.5 + 25.6 x)`` (the
camera's floor position is the centre of cell ``(192, 128)``); points off the 256 x 256
grid are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from flatlands.grid import CAMERA_CELL, CAMERA_HEIGHT_M, CELLS_PER_METRE, GRID_SIZE


@dataclass(frozen=True)
class BEVConfig:
    """How points become maps.

    Attributes:
        min_obstacle_height_m, max_obstacle_height_m: a non-floor point is an obstacle iff
            ``min < z <= max``. Lower ones (floor-level clutter, rugs, depth noise) and
            higher ones (above the robot ceiling, SPEC §3) are ignored altogether.
        range_m: ``None``: V is the whole canvas; else V is the disc of cells whose centre
            lies within ``range_m`` of the camera's floor position.
        close_holes: iterations of a 3 x 3 binary closing that fills the small gaps that
            sparse far-away points leave in O and F_obs (0 = none). The closing only adds
            cells; cells holding an obstacle point never become F_obs.
    """

    min_obstacle_height_m: float = 0.05
    max_obstacle_height_m: float = CAMERA_HEIGHT_M
    range_m: float | None = None
    close_holes: int = 1

    def __post_init__(self) -> None:
        if not self.min_obstacle_height_m < self.max_obstacle_height_m:
            raise ValueError(
                f"min_obstacle_height_m ({self.min_obstacle_height_m}) must be below "
                f"max_obstacle_height_m ({self.max_obstacle_height_m})"
            )
        if self.range_m is not None and not self.range_m > 0:
            raise ValueError(f"range_m must be > 0 or None, got {self.range_m}")
        if self.close_holes < 0:
            raise ValueError(f"close_holes must be >= 0, got {self.close_holes}")


@dataclass(frozen=True, eq=False)
class BEVObservation:
    """The front end's evidence maps, bool ``(256, 256)`` on the canonical grid.

    Invariants (SPEC §2): ``observed_floor <= footprint <= valid``,
    ``unobserved = valid & ~footprint``, so ``observed_floor & unobserved`` is empty.

    Attributes:
        observed_floor: F_obs, cells seen to be floor.
        footprint: O, cells the camera saw (floor or obstacle).
        valid: V.
        unobserved: U = V & ~O, the cells a completion method fills in.
        obstacle: cells holding an obstacle point (inside V); ``obstacle <= footprint``
            and ``obstacle & observed_floor`` is empty.
        counts: point counts ``floor_points``, ``obstacle_points`` (in the height band),
            ``ignored_points`` (non-floor points outside the band), ``off_grid_points``
            (floor or obstacle points off the canvas), and cell counts
            ``observed_floor_cells``, ``footprint_cells``, ``valid_cells``,
            ``unobserved_cells``.
    """

    observed_floor: np.ndarray
    footprint: np.ndarray
    valid: np.ndarray
    unobserved: np.ndarray
    obstacle: np.ndarray
    counts: dict[str, int]


def floor_frame_to_cells(points_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical cells of floor-frame positions.

    Args:
        points_xy: float ``(N, 2)`` (or ``(N, 3)``, z ignored) ``(x right, y forward)`` in
            metres.

    Returns:
        ``(rows, cols, inside)``: int64 ``(N,)`` cell indices by the grid rule (clipped to
        ``[-1, 256]``; meaningful where ``inside``) and bool ``(N,)`` whether the point is
        finite and on the canvas.
    """
    points_xy = np.asarray(points_xy, dtype=np.float64)
    if points_xy.ndim != 2 or points_xy.shape[1] not in (2, 3):
        raise ValueError(f"points_xy must have shape (N, 2) or (N, 3), got {points_xy.shape}")
    camera_row, camera_col = CAMERA_CELL
    rows = np.floor(camera_row + 0.5 - points_xy[:, 1] * CELLS_PER_METRE)
    cols = np.floor(camera_col + 0.5 + points_xy[:, 0] * CELLS_PER_METRE)
    inside = (rows >= 0) & (rows < GRID_SIZE) & (cols >= 0) & (cols < GRID_SIZE)  # NaN: False
    rows = np.clip(np.nan_to_num(rows, nan=-1.0), -1, GRID_SIZE).astype(np.int64)
    cols = np.clip(np.nan_to_num(cols, nan=-1.0), -1, GRID_SIZE).astype(np.int64)
    return rows, cols, inside


def valid_region(range_m: float | None = None) -> np.ndarray:
    """V: the whole canvas, or the cells whose centre is within ``range_m`` metres of the
    camera cell's centre. bool ``(256, 256)``."""
    if range_m is None:
        return np.ones((GRID_SIZE, GRID_SIZE), dtype=bool)
    rows, cols = np.ogrid[:GRID_SIZE, :GRID_SIZE]
    camera_row, camera_col = CAMERA_CELL
    squared = (rows - camera_row) ** 2 + (cols - camera_col) ** 2
    return squared <= (range_m * CELLS_PER_METRE) ** 2


def _occupied(points: np.ndarray) -> tuple[np.ndarray, int]:
    """Cells holding at least one point, and the number of points off the canvas."""
    rows, cols, inside = floor_frame_to_cells(points[:, :2])
    cells = np.zeros((GRID_SIZE, GRID_SIZE), dtype=bool)
    cells[rows[inside], cols[inside]] = True
    return cells, int((~inside).sum())


def _close(cells: np.ndarray, iterations: int) -> np.ndarray:
    """Binary closing that only adds cells (scipy's erosion would trim the canvas edge)."""
    closed = ndimage.binary_closing(cells, structure=np.ones((3, 3), dtype=bool),
                                    iterations=iterations)
    return cells | closed


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.size == 0:
        points = points.reshape(0, 3)  # accept [] for "no points"
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError(f"{name} must be finite")
    return points


def rasterise(
    floor_points: np.ndarray,
    obstacle_points: np.ndarray,
    config: BEVConfig | None = None,
) -> BEVObservation:
    """Turn floor-frame points into the SPEC §2 evidence maps.

    F_obs = cells with a floor point and no obstacle point; O = cells with a floor point or
    an obstacle point; both closed by ``config.close_holes``; then restricted to V, and
    U = V & ~O.

    Args:
        floor_points: float ``(N, 3)`` floor-frame points labelled floor, used as given
            (the caller decides, e.g. floor-labelled plane inliers).
        obstacle_points: float ``(M, 3)`` floor-frame points labelled non-floor; only those
            in the config's height band count (see :class:`BEVConfig`).
        config: default :class:`BEVConfig`.

    Returns:
        :class:`BEVObservation` on the canonical 256 x 256 grid.
    """
    config = BEVConfig() if config is None else config
    floor_points = _as_points(floor_points, "floor_points")
    obstacle_points = _as_points(obstacle_points, "obstacle_points")
    heights = obstacle_points[:, 2]
    in_band = (heights > config.min_obstacle_height_m) & (
        heights <= config.max_obstacle_height_m
    )
    floor_cells, floor_off = _occupied(floor_points)
    obstacle_cells, obstacle_off = _occupied(obstacle_points[in_band])

    observed_floor = floor_cells & ~obstacle_cells
    footprint = floor_cells | obstacle_cells
    if config.close_holes > 0:
        footprint = _close(footprint, config.close_holes)
        observed_floor = _close(observed_floor, config.close_holes) & ~obstacle_cells

    valid = valid_region(config.range_m)
    footprint &= valid
    observed_floor &= footprint
    obstacle = obstacle_cells & valid
    unobserved = valid & ~footprint
    counts = {
        "floor_points": len(floor_points),
        "obstacle_points": int(in_band.sum()),
        "ignored_points": int((~in_band).sum()),
        "off_grid_points": floor_off + obstacle_off,
        "observed_floor_cells": int(observed_floor.sum()),
        "footprint_cells": int(footprint.sum()),
        "valid_cells": int(valid.sum()),
        "unobserved_cells": int(unobserved.sum()),
    }
    return BEVObservation(observed_floor=observed_floor, footprint=footprint, valid=valid,
                          unobserved=unobserved, obstacle=obstacle, counts=counts)
