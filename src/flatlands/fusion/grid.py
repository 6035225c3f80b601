"""The fused map: one growing grid at 25.6 cells/m holding every frame's evidence in
log-odds of floor, and the completions written back where nothing was observed.

Frames arrive as egocentric canonical maps (SPEC §1: the camera's floor position at the
centre of cell (192, 128), heading up the rows) with the camera's :class:`Pose2D` in the
fused map's floor frame (X right and Y forward of the first frame, metres). A fused cell
``(R, C)`` has its centre at ``X = (C - C0) / 25.6``, ``Y = (R0 - R) / 25.6`` for the
origin cell ``(R0, C0)``, which moves when the grid grows. Between the two grids the map is
rigid: with ``theta`` the heading (counter-clockwise from +Y),

    ego index = A (R, C) + b,   A = [[cos theta, sin theta], [-sin theta, cos theta]],

sampled with nearest-cell lookup (:func:`nearest_resample`), so a pose on the cell lattice
(whole cells, quarter turns) moves the maps exactly.

An observed-floor cell adds :data:`LOG_ODDS_HIT` to its cell's log-odds, an observed
non-floor cell subtracts it, both clipped to ``+-``:data:`LOG_ODDS_MAX`; unknown cells
(outside the frame's footprint O) leave the cell as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatlands.grid import CAMERA_CELL, CELLS_PER_METRE, GRID_SIZE

LOG_ODDS_HIT = math.log(0.8 / 0.2)
"""Evidence of one observation: P(floor) 0.8 for a floor cell, 0.2 for a non-floor one."""

LOG_ODDS_MAX = math.log(0.99 / 0.01)
"""Log-odds are clipped to +-logit(0.99), so later views can still overturn a cell."""

GROWTH_CELLS = 64
"""The grid grows by whole multiples of this on the side a frame runs off."""

UNKNOWN, FLOOR, NON_FLOOR = 0, 1, 2
"""A frame cell's evidence class."""


@dataclass(frozen=True)
class Pose2D:
    """The camera's floor position and heading in the fused map's floor frame.

    Attributes:
        x_m, y_m: the camera's foot point, metres (X right, Y forward of the first frame).
        yaw_rad: heading, radians counter-clockwise from +Y: the camera looks along
            ``(-sin yaw, cos yaw)``.
    """

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


def nearest_resample(source: np.ndarray, matrix: np.ndarray, offset: np.ndarray,
                     shape: tuple[int, int], fill: float) -> np.ndarray:
    """``out[o] = source[round(matrix @ o + offset)]``, ``fill`` where that cell is off
    ``source``: nearest-cell sampling of a 2D map under an affine index map.

    Rounding is ``floor(v + 0.5)`` after snapping to 1e-6 of a cell, so a pose on the cell
    lattice moves maps exactly even at the window's edges (where
    :func:`scipy.ndimage.affine_transform` drops cells a rounding error off the edge).
    """
    rows, cols = np.indices(shape, dtype=np.float64)
    coordinates = np.tensordot(matrix, np.stack([rows, cols]), axes=1) + offset[:, None, None]
    cells = np.floor(np.round(coordinates, 6) + 0.5).astype(np.int64)
    inside = ((cells[0] >= 0) & (cells[0] < source.shape[0])
              & (cells[1] >= 0) & (cells[1] < source.shape[1]))
    out = np.full(shape, fill, dtype=np.result_type(source.dtype, np.min_scalar_type(fill)))
    out[inside] = source[cells[0][inside], cells[1][inside]]
    return out


def evidence_classes(observed_floor: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """uint8 ``(256, 256)``: :data:`FLOOR` on F_obs, :data:`NON_FLOOR` on O & ~F_obs,
    :data:`UNKNOWN` elsewhere."""
    observed_floor = np.asarray(observed_floor, dtype=bool)
    footprint = np.asarray(footprint, dtype=bool)
    if observed_floor.shape != (GRID_SIZE, GRID_SIZE) or footprint.shape != observed_floor.shape:
        raise ValueError(f"evidence maps must be {GRID_SIZE} x {GRID_SIZE}, got "
                         f"{observed_floor.shape} and {footprint.shape}")
    if (observed_floor & ~footprint).any():
        raise ValueError("observed floor must lie inside the footprint O")
    classes = np.zeros(observed_floor.shape, dtype=np.uint8)
    classes[footprint] = NON_FLOOR
    classes[observed_floor] = FLOOR
    return classes


class FusedGrid:
    """A growing fused map (see the module doc).

    Attributes:
        log_odds: float32 ``(H, W)`` log-odds of floor of the observed cells (0 elsewhere).
        observations: uint16 ``(H, W)`` how many frames observed each cell (floor or not).
        completed: float32 ``(H, W)`` the latest completion's P(floor) on cells never
            observed, NaN where none.
        completed_variance: float32 ``(H, W)`` that completion's variance over its samples,
            NaN where none.
        completed_agree: float32 ``(H, W)`` 1 where every sample of that completion said
            floor, 0 where one did not, NaN where none or where it had one sample.
        origin: ``(R0, C0)``, the cell whose centre is the floor frame's origin.
    """

    def __init__(self) -> None:
        self.log_odds = np.zeros((GRID_SIZE, GRID_SIZE), dtype=np.float32)
        self.observations = np.zeros((GRID_SIZE, GRID_SIZE), dtype=np.uint16)
        self.completed = np.full((GRID_SIZE, GRID_SIZE), np.nan, dtype=np.float32)
        self.completed_variance = self.completed.copy()
        self.completed_agree = self.completed.copy()
        self.origin = (float(CAMERA_CELL[0]), float(CAMERA_CELL[1]))

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape

    def _affine(self, pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` with ego index = A @ fused index + b."""
        cos, sin = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        matrix = np.array([[cos, sin], [-sin, cos]])
        camera = np.array([self.origin[0] - CELLS_PER_METRE * pose.y_m,
                           self.origin[1] + CELLS_PER_METRE * pose.x_m])
        return matrix, np.array(CAMERA_CELL, dtype=np.float64) - matrix @ camera

    def _window_bounds(self, pose: Pose2D) -> tuple[int, int, int, int]:
        """Fused index bounds ``(row0, row1, col0, col1)`` (half-open) of the ego window."""
        matrix, offset = self._affine(pose)
        edge = GRID_SIZE - 0.5
        corners = np.array([[-0.5, -0.5], [-0.5, edge], [edge, -0.5], [edge, edge]])
        fused = (corners - offset) @ matrix  # A orthogonal: A^-1 x = A^T x
        # the cells whose centres (at integer indices) lie in the window's bounding box
        low, high = np.ceil(fused.min(axis=0) - 1e-9), np.ceil(fused.max(axis=0) - 1e-9)
        return int(low[0]), int(high[0]), int(low[1]), int(high[1])

    def _grow_to(self, row0: int, row1: int, col0: int, col1: int) -> None:
        height, width = self.shape

        def margin(need: int) -> int:
            return GROWTH_CELLS * math.ceil(need / GROWTH_CELLS) if need > 0 else 0

        top, left = margin(-row0), margin(-col0)
        bottom, right = margin(row1 - height), margin(col1 - width)
        if not (top or left or bottom or right):
            return
        pad = ((top, bottom), (left, right))
        self.log_odds = np.pad(self.log_odds, pad)
        self.observations = np.pad(self.observations, pad)
        self.completed = np.pad(self.completed, pad, constant_values=np.nan)
        self.completed_variance = np.pad(self.completed_variance, pad, constant_values=np.nan)
        self.completed_agree = np.pad(self.completed_agree, pad, constant_values=np.nan)
        self.origin = (self.origin[0] + top, self.origin[1] + left)

    def _to_fused(self, ego: np.ndarray, pose: Pose2D, fill: float
                  ) -> tuple[tuple[slice, slice], np.ndarray]:
        """An ego map resampled onto the fused cells its window covers (grown as needed):
        ``(region, values)``, ``values`` of the region's shape."""
        row0, row1, col0, col1 = self._window_bounds(pose)
        self._grow_to(row0, row1, col0, col1)
        row0, row1, col0, col1 = self._window_bounds(pose)  # the origin may have moved
        matrix, offset = self._affine(pose)
        values = nearest_resample(
            ego, matrix, offset + matrix @ np.array([row0, col0], dtype=np.float64),
            (row1 - row0, col1 - col0), fill)
        return (slice(row0, row1), slice(col0, col1)), values

    def _to_ego(self, fused: np.ndarray, pose: Pose2D, fill: float) -> np.ndarray:
        """A fused map resampled onto the ego window at ``pose`` (``fill`` off the grid)."""
        matrix, offset = self._affine(pose)
        return nearest_resample(fused, matrix.T, -matrix.T @ offset, (GRID_SIZE, GRID_SIZE),
                                fill)

    def insert(self, observed_floor: np.ndarray, footprint: np.ndarray, pose: Pose2D) -> int:
        """Add one frame's evidence (F_obs and O, bool ``(256, 256)`` egocentric) seen from
        ``pose``; the grid grows to hold it. Returns the fused cells it observed."""
        classes = evidence_classes(observed_floor, footprint)
        region, values = self._to_fused(classes, pose, UNKNOWN)
        hit = np.float32(LOG_ODDS_HIT)  # float32 throughout, so a hit and a miss cancel
        change = np.where(values == FLOOR, hit,
                          np.where(values == NON_FLOOR, -hit, np.float32(0)))
        self.log_odds[region] = np.clip(self.log_odds[region] + change,
                                        np.float32(-LOG_ODDS_MAX), np.float32(LOG_ODDS_MAX))
        seen = values != UNKNOWN
        self.observations[region] += seen.astype(np.uint16)
        return int(seen.sum())

    def window_cells(self, pose: Pose2D) -> np.ndarray:
        """bool ``(H, W)``: the cells the 256 x 256 window at ``pose`` covers (the grid grows
        to hold it)."""
        region, values = self._to_fused(np.ones((GRID_SIZE, GRID_SIZE), dtype=np.uint8),
                                        pose, 0)
        covered = np.zeros(self.shape, dtype=bool)
        covered[region] = values.astype(bool)
        return covered

    def observed(self) -> np.ndarray:
        """bool ``(H, W)``: cells some frame observed."""
        return self.observations > 0

    def observed_floor(self) -> np.ndarray:
        """bool ``(H, W)``: observed cells whose log-odds favour floor."""
        return self.observed() & (self.log_odds > 0)

    def window(self, pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
        """The egocentric evidence at ``pose`` for a completion method: ``(F_obs, U)``, bool
        ``(256, 256)``; U is every cell never observed (the open conditioning)."""
        observations = self._to_ego(self.observations.astype(np.float32), pose, 0.0)
        log_odds = self._to_ego(self.log_odds, pose, 0.0)
        observed = observations > 0
        return observed & (log_odds > 0), ~observed

    def write_completion(self, probability: np.ndarray, pose: Pose2D,
                         variance: np.ndarray | None = None,
                         agree: np.ndarray | None = None) -> int:
        """Write an egocentric floor probability (float ``(256, 256)`` in [0, 1]) completed
        at ``pose``, and optionally its variance over the samples and whether they all said
        floor (bool ``(256, 256)``; None for one sample), onto the fused cells never
        observed; returns how many were written."""
        one_sample = np.full((GRID_SIZE, GRID_SIZE), np.nan, dtype=np.float32)
        layers = {"completed": probability,
                  "completed_variance": one_sample if variance is None else variance,
                  "completed_agree": one_sample if agree is None else agree}
        target = None
        for name, ego in layers.items():
            ego = np.asarray(ego, dtype=np.float32)
            if ego.shape != (GRID_SIZE, GRID_SIZE):
                raise ValueError(f"probability, variance and agreement must be {GRID_SIZE} x "
                                 f"{GRID_SIZE}, got {ego.shape}")
            region, values = self._to_fused(ego, pose, np.nan)  # may grow the grid
            if target is None:  # the cells the probability reaches take every layer
                target = ~np.isnan(values) & (self.observations[region] == 0)
            layer = getattr(self, name)
            layer[region] = np.where(target, values, layer[region])
        return int(target.sum())

    def floor_probability(self) -> np.ndarray:
        """float32 ``(H, W)``: P(floor) of observed cells (the sigmoid of the log-odds),
        else the completion's, NaN where neither."""
        observed = self.sigmoid_observed()
        return np.where(self.observed(), observed, self.completed).astype(np.float32)

    def sigmoid_observed(self) -> np.ndarray:
        """float32 ``(H, W)``: the sigmoid of the log-odds (0.5 where unobserved)."""
        return (1.0 / (1.0 + np.exp(-self.log_odds.astype(np.float64)))).astype(np.float32)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """The fused cell ``(row, col)`` holding the floor point ``(x_m, y_m)``."""
        return (math.floor(self.origin[0] + 0.5 - CELLS_PER_METRE * y_m),
                math.floor(self.origin[1] + 0.5 + CELLS_PER_METRE * x_m))
