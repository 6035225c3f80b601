"""Configuration of observation synthesis (SPEC §1 grid, §3 camera and placement).

Frozen dataclasses whose defaults are the FlatLands values; a build saves
:meth:`SynthesisConfig.to_dict` next to its output so that it can be repeated.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from flatlands.grid import (
    CAMERA_CELL,
    CAMERA_HEIGHT_M,
    CELLS_PER_METRE,
    GRID_SIZE,
    HFOV_DEG,
    IMAGE_SIZE,
    SUPERSAMPLING,
)
from flatlands.quantities import RELEASE_MIN_R_COND


@dataclass(frozen=True)
class CameraConfig:
    """The virtual pinhole camera (SPEC §3).

    Attributes:
        height_m: optical centre above the floor, metres.
        hfov_deg: horizontal field of view, degrees.
        image_width, image_height: image size in pixels (square pixels, centred principal
            point); with the horizontal FOV they fix the vertical FOV.
        pitch_deg: tilt of the optical axis, degrees; positive looks up, negative down
            (0 = level, the default).
    """

    height_m: float = CAMERA_HEIGHT_M
    hfov_deg: float = HFOV_DEG
    image_width: int = IMAGE_SIZE[0]
    image_height: int = IMAGE_SIZE[1]
    pitch_deg: float = 0.0

    @property
    def tan_half_hfov(self) -> float:
        """tan(hfov / 2)."""
        return math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def tan_half_vfov(self) -> float:
        """tan(vfov / 2) = tan(hfov / 2) * height / width (square pixels)."""
        return self.tan_half_hfov * self.image_height / self.image_width

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view, degrees (73.74 for the defaults)."""
        return math.degrees(2.0 * math.atan(self.tan_half_vfov))

    @property
    def nearest_floor_m(self) -> float:
        """At pitch 0, floor closer than this (horizontal metres) is below the image."""
        return self.height_m / self.tan_half_vfov


@dataclass(frozen=True)
class SynthesisConfig:
    """Everything that decides which observations a scene yields.

    Attributes:
        camera: the virtual camera.
        grid_size: canonical map side in cells (256).
        cells_per_metre: canonical resolution (25.6, so the map covers 10 m).
        camera_cell: canonical ``(row, col)`` whose centre is the camera (forward = -row).
        supersampling: rasterisation factor ``s``; the egocentric canvas is
            ``s * grid_size`` cells a side and is pooled ``s x s`` to the canonical grid.
        candidate_spacing_m: spacing of the grid of candidate camera positions, metres.
        headings: number of equally spaced headings (36 = every 10 degrees).
        per_scene: accepted observations wanted per scene.
        max_attempts: poses tried per scene at most.
        centre_bias: strength ``b`` of the pull toward the scene's centre. A candidate at
            distance ``d`` from the centroid of all candidates has weight
            ``exp(-b d^2 / (2 rho^2))``, where ``rho`` is the candidates' RMS distance to
            that centroid: ``b = 1`` is a Gaussian as wide as the floor itself (a candidate
            at the RMS distance weighs 0.61 of one at the centre), ``b = 0`` is uniform.
        min_valid_fraction: acceptance: V must cover at least this fraction of the canvas.
        min_floor_cells: acceptance: |F*| at least this many canonical cells.
        min_observed_floor_cells: acceptance: |F_obs| at least this many canonical cells.
        min_r_cond: canonical release filter, r_cond >= this.
        count_after_filters: what ``per_scene`` counts. ``False`` (SPEC §3, as in the
            paper: 24 accepted candidates per scene, 64 % of which survive the filter):
            poses that pass acceptance; curation and the r_cond filter then drop some of
            them. ``True``: only observations that pass every stage, so each scene gives
            ``per_scene`` releasable observations when ``max_attempts`` allows.
        extra_views: multi-view evidence: this many earlier camera poses per observation
            (behind the camera, :func:`flatlands.synthesis.multiview.earlier_poses`) whose
            views are united with its own into O (0: one view, the paper's data).
    """

    camera: CameraConfig = field(default_factory=CameraConfig)
    grid_size: int = GRID_SIZE
    cells_per_metre: float = CELLS_PER_METRE
    camera_cell: tuple[int, int] = CAMERA_CELL
    supersampling: int = SUPERSAMPLING
    candidate_spacing_m: float = 0.4
    headings: int = 36
    per_scene: int = 24
    max_attempts: int = 500
    centre_bias: float = 1.0
    min_valid_fraction: float = 0.10
    min_floor_cells: int = 100
    min_observed_floor_cells: int = 50
    min_r_cond: float = RELEASE_MIN_R_COND
    count_after_filters: bool = False
    extra_views: int = 0

    def __post_init__(self) -> None:
        # a JSON round trip gives a list; keep the field hashable and comparable
        object.__setattr__(self, "camera_cell", tuple(int(v) for v in self.camera_cell))
        if isinstance(self.camera, dict):
            object.__setattr__(self, "camera", CameraConfig(**self.camera))
        if self.extra_views < 0:
            raise ValueError(f"extra_views must be >= 0, got {self.extra_views}")
        if self.supersampling < 1 or self.grid_size < 1 or self.headings < 1:
            raise ValueError("supersampling, grid_size and headings must be >= 1")
        if not (self.cells_per_metre > 0 and self.candidate_spacing_m > 0):
            raise ValueError("cells_per_metre and candidate_spacing_m must be positive")
        row, col = self.camera_cell
        if not (0 <= row < self.grid_size and 0 <= col < self.grid_size):
            raise ValueError(f"camera cell {self.camera_cell} outside the {self.grid_size} grid")

    @property
    def canvas_size(self) -> int:
        """Side of the supersampled canvas in cells (1024 by default)."""
        return self.grid_size * self.supersampling

    @property
    def canvas_cell_m(self) -> float:
        """Side of one canvas cell in metres (0.009765625 by default)."""
        return 1.0 / (self.cells_per_metre * self.supersampling)

    @property
    def canvas_camera_rc(self) -> tuple[float, float]:
        """Continuous ``(row, col)`` of the camera on the canvas, in canvas cells (cell
        centres at ``i + 0.5``): the centre of the canonical camera cell."""
        s = self.supersampling
        return ((self.camera_cell[0] + 0.5) * s, (self.camera_cell[1] + 0.5) * s)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form; ``SynthesisConfig(**config.to_dict())`` rebuilds it.
        ``extra_views`` appears only when used, so one-view builds record what they always
        did (and resume)."""
        values = asdict(self)
        values["camera_cell"] = list(self.camera_cell)
        if not values["extra_views"]:
            del values["extra_views"]
        return values


__all__ = ["CameraConfig", "SynthesisConfig"]
