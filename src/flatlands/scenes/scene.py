"""The metric BEV scene: what every scene source produces and observation synthesis reads.

World frame (every source is brought into it): metres, ``x`` to the right and ``y`` up
in the plan view, ``z`` up from the floor; headings are degrees counter-clockwise from
+x (the ROS convention). A scene is a raster of square cells of side ``resolution_m``:
row 0 is the top (largest y), column 0 the left (smallest x), and ``origin_m`` is the
world ``(x, y)`` of the raster's bottom-left corner. The centre of cell ``(row, col)`` is::

    x = origin_x + (col + 0.5) * resolution
    y = origin_y + (rows - row - 0.5) * resolution

Layers (all ``(rows, cols)``):

- ``floor`` bool: traversable floor;
- ``height`` float32: obstacle height above the floor in metres, in ``[0, 1.25]``
  (geometry above the 1.25 m robot ceiling is removed); 0 on floor and invalid cells;
- ``valid`` bool: the scene defines a label here (floor or non-floor). Invalid cells
  (outside the scanned or mapped extent) never occlude.

A valid non-floor cell with height 0 is non-traversable but does not occlude (a hole,
a step down). 2D sources give every obstacle the full 1.25 m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.grid import CAMERA_HEIGHT_M

ROBOT_CEILING_M: float = CAMERA_HEIGHT_M
"""Geometry above floor + 1.25 m is removed; obstacle heights are capped here."""


@dataclass
class SceneMetadata:
    """Facts about a scene recorded in every observation's ``scene`` section.

    Attributes:
        source: source data set name (e.g. ``ZInD``, ``Procedural``, a user's own name).
        scene_id: identifier, unique within the source (used for the split by scene).
        source_path: the file the scene came from (``None`` for generated scenes).
        floor_height_m: height of the floor in the source's own frame (0 for 2D sources).
        axis_transform: name of the axis transform applied (``identity``, ``swap_yz``,
            ``flip_z``).
        extra: further source-specific facts (JSON-serialisable).
    """

    source: str
    scene_id: str
    source_path: str | None = None
    floor_height_m: float = 0.0
    axis_transform: str = "identity"
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class BEVScene:
    """One metric bird's-eye-view scene (see the module doc for the frame and layers).

    Attributes:
        floor: bool ``(rows, cols)``.
        height: float32 ``(rows, cols)`` metres above the floor, in ``[0, 1.25]``.
        valid: bool ``(rows, cols)``.
        resolution_m: side of one cell in metres.
        origin_m: world ``(x, y)`` of the raster's bottom-left corner, metres.
        metadata: source, id, path, floor height, transform.
        camera_candidates: optional ``(M, 2)`` float world ``(x, y)`` positions a source
            proposes for cameras (e.g. ZInD panorama centres); ``None`` to sample a grid.
    """

    floor: np.ndarray
    height: np.ndarray
    valid: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float]
    metadata: SceneMetadata
    camera_candidates: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.floor.shape  # type: ignore[return-value]

    @property
    def floor_area_m2(self) -> float:
        """Area of the floor layer in square metres."""
        return float(self.floor.sum()) * self.resolution_m**2

    @property
    def obstacles(self) -> np.ndarray:
        """Valid cells with an occluding obstacle (height > 0), bool ``(rows, cols)``."""
        return self.valid & (self.height > 0)

    def check(self) -> None:
        """Raise :class:`FlatLandsDataError` naming the scene and the rule when a layer is
        malformed, inconsistent, or the scene has no floor."""
        where = f"{self.metadata.source}/{self.metadata.scene_id}"
        if self.metadata.source_path:
            where += f" ({self.metadata.source_path})"
        shape = self.floor.shape
        for name, layer, dtype in (("floor", self.floor, np.bool_),
                                   ("valid", self.valid, np.bool_),
                                   ("height", self.height, np.float32)):
            if not isinstance(layer, np.ndarray) or layer.ndim != 2 or layer.shape != shape:
                raise FlatLandsDataError(where, f"layer {name} must be a 2-D array of {shape}")
            if layer.dtype != dtype:
                raise FlatLandsDataError(where, f"layer {name} must be {np.dtype(dtype)}, "
                                                f"got {layer.dtype}")
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise FlatLandsDataError(where, f"resolution {self.resolution_m} m is not positive")
        if not np.isfinite(self.height).all():
            raise FlatLandsDataError(where, "height has non-finite values")
        if self.height.min(initial=0.0) < 0 or self.height.max(initial=0.0) > ROBOT_CEILING_M:
            raise FlatLandsDataError(where, "height outside [0, 1.25] m")
        if (self.floor & ~self.valid).any():
            raise FlatLandsDataError(where, "floor outside the valid mask")
        if (self.height[self.floor | ~self.valid] != 0).any():
            raise FlatLandsDataError(where, "obstacle height on a floor or invalid cell")
        if not self.floor.any():
            raise FlatLandsDataError(where, "empty floor: the scene has no floor cell")
        if self.camera_candidates is not None and (
            self.camera_candidates.ndim != 2 or self.camera_candidates.shape[1] != 2
        ):
            raise FlatLandsDataError(where, "camera_candidates must be (M, 2) world x, y")

    def cell_centre(self, row: np.ndarray | int, col: np.ndarray | int
                    ) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` of cell centres, metres."""
        rows = self.floor.shape[0]
        x = self.origin_m[0] + (np.asarray(col) + 0.5) * self.resolution_m
        y = self.origin_m[1] + (rows - np.asarray(row) - 0.5) * self.resolution_m
        return x, y

    def cell_of(self, x: np.ndarray | float, y: np.ndarray | float
                ) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(row, col)`` of the cells holding world points (may lie outside)."""
        rows = self.floor.shape[0]
        col = np.floor((np.asarray(x) - self.origin_m[0]) / self.resolution_m).astype(np.int64)
        row = rows - 1 - np.floor(
            (np.asarray(y) - self.origin_m[1]) / self.resolution_m).astype(np.int64)
        return row, col

    def lookup(self, x: np.ndarray, y: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest-cell sample of the layers at world points ``(x, y)`` (any equal shapes).

        Returns:
            ``(floor, height, valid)`` arrays of the points' shape; points outside the
            raster are invalid, non-floor, height 0.
        """
        row, col = self.cell_of(x, y)
        rows, cols = self.floor.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        row, col = np.where(inside, row, 0), np.where(inside, col, 0)
        floor = self.floor[row, col] & inside
        valid = self.valid[row, col] & inside
        height = np.where(inside, self.height[row, col], np.float32(0))
        return floor, height, valid
