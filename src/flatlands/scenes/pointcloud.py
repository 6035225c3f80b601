"""Point-cloud scene source: a PLY of points (optionally labelled) -> :class:`BEVScene`.

Steps (heights in metres, in the z-up world frame after the axis transform):

1. **Read** the points with trimesh (PLY: vertex coordinates and scalar vertex properties
   from trimesh's raw parse). A file with faces is accepted too: its vertices are used as
   the points and the faces are ignored (recorded in ``extra['n_faces_ignored']``).
2. **Floor points.** With a per-vertex label field (the first of ``label_fields``
   present): points whose label is a floor id; the floor height is their median height.
   Without labels: the floor height is the ``floor_percentile`` (15th) percentile of all
   point heights and the floor points are those within ``floor_tolerance_m`` of it.
3. **Obstacle points**: the other points with height above the floor in
   ``(floor_tolerance_m, ceiling_m]``; points above the robot ceiling are dropped.
4. **Splat** both sets into cells aligned to multiples of ``resolution_m``. Sampling leaves
   empty cells, so each set is closed morphologically with a disc of radius
   ``closing_radius_m``; a cell added by closing the obstacles takes the largest obstacle
   height within that disc. Obstacle cells are not floor.
5. **Validity**: the closed union of the splatted floor and obstacle cells, holes filled.

Bad input raises :class:`FlatLandsDataError` naming the file and the rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.axes import apply_axis_transform
from flatlands.scenes.mesh import (
    MeshSourceConfig,
    RasterFrame,
    check_source_config,
    floor_label_ids,
    no_floor_label_rule,
    percentile_floor_height,
    read_scan,
    requested_labels,
)
from flatlands.scenes.scene import BEVScene, SceneMetadata


@dataclass(frozen=True)
class PointCloudSourceConfig(MeshSourceConfig):
    """How a point cloud becomes a BEV scene (see the module doc for the steps).

    Attributes:
        source: source data set name written to the scene metadata.
        scene_id: scene identifier; ``None`` for the file stem.
        axis_transform: ``identity``, ``swap_yz`` or ``flip_z`` (:mod:`flatlands.scenes.axes`).
        resolution_m: cell side of the scene raster, metres.
        floor_from: ``auto``, ``labels`` or ``height`` (see
            :data:`flatlands.scenes.mesh.FLOOR_FROM`).
        floor_labels: floor label ids (int) and names (str, resolved through ``label_names``).
        label_names: optional ``(id, name)`` table for the label field.
        label_fields: per-vertex property names to look for, in order (case-insensitive).
        floor_percentile: percentile of point heights taken as the floor without labels.
        floor_tolerance_m: half-width of the floor band without labels; also the lowest
            height that counts as an obstacle.
        ceiling_m: robot ceiling above the floor; points above are removed, in (0, 1.25].
        closing_radius_m: radius of the disc closing the splatted floor and obstacle cells;
            0 turns closing off. It should exceed the typical gap between points and stay
            well below a doorway's half-width.
        max_cells: largest raster allowed (rows x cols).
    """

    source: str = "PointCloud"
    closing_radius_m: float = 0.1

    def __post_init__(self) -> None:
        check_source_config(self)
        if not (math.isfinite(self.closing_radius_m) and self.closing_radius_m >= 0):
            raise ValueError(f"closing_radius_m must be >= 0, got {self.closing_radius_m}")


def disc(radius_cells: int) -> np.ndarray:
    """Bool ``(2r+1, 2r+1)`` disc: offsets ``(i, j)`` with ``i^2 + j^2 <= r^2``."""
    offsets = np.arange(-radius_cells, radius_cells + 1)
    return offsets[:, None] ** 2 + offsets[None, :] ** 2 <= radius_cells**2


def close_mask(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """Morphological closing by a disc, as if the raster were surrounded by empty cells
    (so nothing is eroded at the border). Bool ``(rows, cols)`` in and out."""
    if radius_cells <= 0:
        return mask.copy()
    pad = radius_cells + 1
    padded = np.pad(mask, pad)
    closed = ndimage.binary_closing(padded, structure=disc(radius_cells))
    return closed[pad:-pad, pad:-pad]


def splat_max(flat_index: np.ndarray, values: np.ndarray, frame: RasterFrame) -> np.ndarray:
    """Per-cell maximum of ``values`` at ``flat_index``; float64 ``(rows, cols)``, ``-inf``
    where no point falls."""
    best = np.full(frame.rows * frame.cols, -np.inf)
    np.maximum.at(best, flat_index, values)
    return best.reshape(frame.shape)


def load_pointcloud_scene(path: str | Path,
                          config: PointCloudSourceConfig | None = None) -> BEVScene:
    """Build the BEV scene of a point-cloud file (see the module doc for the steps).

    Args:
        path: a PLY (or other trimesh-readable) file whose vertices are the points, metres.
        config: source settings; defaults to ``PointCloudSourceConfig()``.

    Returns:
        A checked :class:`BEVScene` at ``config.resolution_m``.

    Raises:
        FlatLandsDataError: unreadable or corrupt file, no points, labels requested but
            missing, no floor found, or an implausibly large extent.
    """
    config = config or PointCloudSourceConfig()
    path = Path(path)
    geometry = read_scan(path)
    points = apply_axis_transform(geometry.vertices, config.axis_transform)
    z = points[:, 2]

    labels = requested_labels(geometry, config, path, elements=("vertex",),
                              what="per-point fields")
    if labels is not None:
        floor_ids = floor_label_ids(config.floor_labels, config.label_names)
        is_floor = np.isin(labels.values, list(floor_ids))
        if not is_floor.any():
            raise FlatLandsDataError(path, no_floor_label_rule(labels, floor_ids))
        floor_height = float(np.median(z[is_floor]))
        facts = {"label_source": f"vertex:{labels.name}", "floor_label_ids": sorted(floor_ids)}
    else:
        floor_height = percentile_floor_height(z, config.floor_percentile)
        is_floor = np.abs(z - floor_height) <= config.floor_tolerance_m
        if not is_floor.any():
            raise FlatLandsDataError(path, "no floor found: no point lies within "
                                           f"{config.floor_tolerance_m} m of the floor height")
        facts = {"label_source": "height_percentile",
                 "floor_percentile": config.floor_percentile,
                 "floor_tolerance_m": config.floor_tolerance_m}

    height_above = z - floor_height
    is_obstacle = (~is_floor & (height_above > config.floor_tolerance_m)
                   & (height_above <= config.ceiling_m))
    kept = is_floor | is_obstacle
    frame = RasterFrame.covering(points[kept, :2].min(axis=0), points[kept, :2].max(axis=0),
                                 config.resolution_m, config.max_cells, path)
    grid = frame.to_grid(points[:, :2])
    cell = frame.flat_index(grid[:, 0], grid[:, 1])

    floor_hits = np.zeros(frame.rows * frame.cols, dtype=bool)
    floor_hits[cell[is_floor]] = True
    floor_hits = floor_hits.reshape(frame.shape)
    obstacle_height = splat_max(cell[is_obstacle], height_above[is_obstacle], frame)
    obstacle_hits = np.isfinite(obstacle_height)

    radius = round(config.closing_radius_m / config.resolution_m)
    obstacle = close_mask(obstacle_hits, radius)
    filled_height = np.where(obstacle_hits, obstacle_height, 0.0)
    if radius > 0:  # cells added by closing take the tallest obstacle within the disc
        neighbourhood_max = ndimage.grey_dilation(filled_height, footprint=disc(radius),
                                                  mode="constant", cval=0.0)
        filled_height = np.where(obstacle_hits, filled_height, neighbourhood_max)
    # obstacles support the floor's closing, so that a sampling gap in the last floor cells
    # before a wall is closed too (beyond the wall there is nothing to close against)
    floor = close_mask(floor_hits | obstacle, radius) & ~obstacle
    if not floor.any():
        raise FlatLandsDataError(path, "no floor found: no floor cell is left after "
                                       f"removing obstacle cells ({facts['label_source']})")
    height = np.where(obstacle, np.clip(filled_height, 0.0, config.ceiling_m), 0.0)
    # the closed union contains both closed sets (closing is increasing)
    valid = ndimage.binary_fill_holes(close_mask(floor_hits | obstacle_hits, radius))
    scene = BEVScene(
        floor=floor, height=height.astype(np.float32), valid=valid | floor | obstacle,
        resolution_m=config.resolution_m, origin_m=frame.origin_m,
        metadata=SceneMetadata(
            source=config.source, scene_id=config.scene_id or path.stem,
            source_path=str(path), floor_height_m=floor_height,
            axis_transform=config.axis_transform,
            extra={"file_format": geometry.file_format, "n_points": len(points),
                   "n_floor_points": int(is_floor.sum()),
                   "n_obstacle_points": int(is_obstacle.sum()),
                   "n_faces_ignored": len(geometry.faces),
                   "closing_radius_m": config.closing_radius_m,
                   "ceiling_m": config.ceiling_m, **facts}))
    scene.check()
    return scene
