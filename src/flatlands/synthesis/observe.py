"""Observation synthesis (SPEC §2, §3): scene + camera pose -> FlatLands observation.

For one pose: the scene is rasterised on an egocentric canvas at supersampling ``s``
(:func:`egocentric_layers`), the viewshed gives the observed footprint O
(:func:`~flatlands.synthesis.visibility.viewshed`), the fine maps are pooled to the
canonical grid in the SPEC §2 order, and the result must pass, in this order:

1. acceptance (SPEC §3): V covers >= 10 % of the canvas, |F*| >= 100 and
   |F_obs| >= 50 canonical cells;
2. curation: M_eval = U & V is not empty, the SPEC §2 invariants hold, and the pose is
   not degenerate: the camera's own canonical cell is floor (a camera stands on floor;
   a pose within a fraction of a cell of the floor's edge is dropped);
3. the canonical release filter r_cond >= 0.10.

A pose that fails gets a :class:`Rejection` naming the stage and the rule. The first two
acceptance rules depend only on V and F*, so they are decided before the viewshed.

Per scene (:func:`observe_scene`), poses are tried until ``per_scene`` (24) have passed
acceptance, at most ``max_attempts`` (500); curation and the r_cond filter then remove
some of those, as in the paper (24 synthesised per scene, 64 % kept by the filter).
``SynthesisConfig.count_after_filters`` makes the 24 count kept observations instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatlands.errors import InvariantError
from flatlands.io.release import SPLIT_FOLDERS, SPLITS, build_metadata, canonical_source
from flatlands.observation import Observation, check_invariants
from flatlands.quantities import r_cond
from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.camera import CameraPose, sample_poses
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.multiview import earlier_poses, extra_observed
from flatlands.synthesis.visibility import viewshed

REJECTION_RULES: dict[str, tuple[str, ...]] = {
    "acceptance": ("valid_coverage", "floor_cells", "observed_floor_cells"),
    "curation": ("empty_eval_region", "invariants", "camera_off_floor"),
    "r_cond": ("below_min_r_cond",),
}
"""Every way a pose can be rejected: stage -> rules, in the order they are tested."""


@dataclass(frozen=True)
class Rejection:
    """Why a pose gave no observation: ``stage`` and ``rule`` from :data:`REJECTION_RULES`."""

    stage: str
    rule: str

    @property
    def key(self) -> str:
        """The counter this rejection increments, ``rejected.<stage>.<rule>``."""
        return f"rejected.{self.stage}.{self.rule}"


def empty_counts() -> dict[str, int]:
    """Zeroed counters of :func:`observe_scene`: ``attempts``, ``accepted`` (passed
    acceptance), ``kept`` (passed every stage), ``rejected.<stage>`` and
    ``rejected.<stage>.<rule>`` for every rule. ``attempts = accepted +
    rejected.acceptance`` and ``accepted = kept + rejected.curation + rejected.r_cond``."""
    counts = {"attempts": 0, "accepted": 0, "kept": 0}
    for stage, rules in REJECTION_RULES.items():
        counts[f"rejected.{stage}"] = 0
        counts.update({f"rejected.{stage}.{rule}": 0 for rule in rules})
    return counts


def pool_binary(values: np.ndarray, factor: int) -> np.ndarray:
    """:func:`~flatlands.grid.area_pool_binary` of one bool ``(n, n)`` map, by counting.

    A block is True iff at least half of its ``factor^2`` cells are (the same >= 0.5 rule
    on the block mean); strided sums of small integers are ~10x faster than the float mean.

    Returns:
        bool ``(n / factor, n / factor)``.
    """
    if factor == 1:
        return np.asarray(values, dtype=bool).copy()
    rows, cols = values.shape
    blocks = np.asarray(values, dtype=bool).view(np.uint8).reshape(rows, cols // factor, factor)
    across = blocks[:, :, 0].astype(np.uint16)
    for offset in range(1, factor):
        across += blocks[:, :, offset]
    across = across.reshape(rows // factor, factor, cols // factor)
    count = across[:, 0].copy()
    for offset in range(1, factor):
        count += across[:, offset]
    return 2 * count >= factor * factor


def egocentric_layers(scene: BEVScene, pose: CameraPose, config: SynthesisConfig
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rasterise the scene around the camera on the supersampled egocentric canvas.

    The canvas has ``n = s * grid_size`` (1024) cells a side of ``1 / (cells_per_metre * s)``
    metres; the camera's floor position is the centre of canonical cell ``camera_cell``
    (canvas point ``(192.5 s, 128.5 s)``), forward (the heading) is -row and right is
    +col. Each canvas cell takes the scene cell holding its centre (nearest cell, the
    rule of :meth:`BEVScene.lookup`); cells outside the scene raster are invalid.

    Returns:
        ``(floor, height, valid)``: bool, float32 metres, bool, each ``(n, n)``.
    """
    n = config.canvas_size
    cell = config.canvas_cell_m
    cam_row, cam_col = config.canvas_camera_rc
    theta = math.radians(pose.heading_deg)
    forward_x, forward_y = math.cos(theta), math.sin(theta)
    res = scene.resolution_m
    rows, cols = scene.shape
    forward = (cam_row - 0.5 - np.arange(n)) * cell           # metres ahead, per canvas row
    right = (np.arange(n) + 0.5 - cam_col) * cell             # metres right, per canvas col
    # world x = px + forward * fx + right * fy, y = py + forward * fy - right * fx; in scene
    # cell units, column = (x - ox) / res and "up" = (y - oy) / res (row = rows - 1 - up)
    col_row_part = (pose.x_m - scene.origin_m[0] + forward * forward_x) / res
    col_col_part = right * forward_y / res
    up_row_part = (pose.y_m - scene.origin_m[1] + forward * forward_y) / res
    up_col_part = -right * forward_x / res
    # shift both coordinates so that every canvas cell maps to a positive value; then the
    # fast truncating cast is floor()
    corners_col = col_row_part[[0, -1]][:, None] + col_col_part[[0, -1]][None, :]
    corners_up = up_row_part[[0, -1]][:, None] + up_col_part[[0, -1]][None, :]
    shift_col = 0 if corners_col.min() >= 0 else math.ceil(-corners_col.min()) + 1
    shift_up = 0 if corners_up.min() >= 0 else math.ceil(-corners_up.min()) + 1
    col = np.add.outer(col_row_part + shift_col, col_col_part).astype(np.int64)
    up = np.add.outer(up_row_part + shift_up, up_col_part).astype(np.int64)
    fully_inside = (shift_col == 0 and shift_up == 0 and corners_col.max() < cols
                    and corners_up.max() < rows)
    if not fully_inside:
        inside = (col >= shift_col) & (col < shift_col + cols)
        inside &= (up >= shift_up) & (up < shift_up + rows)
    # flat index (rows - 1 - up) * cols + col, with the shifts undone
    up *= -cols
    up += col
    index = up
    index += (rows - 1 + shift_up) * cols - shift_col
    floor = scene.floor.ravel().take(index, mode="clip")
    valid = scene.valid.ravel().take(index, mode="clip")
    height = scene.height.ravel().take(index, mode="clip")
    if not fully_inside:
        floor &= inside
        valid &= inside
        height *= inside
    return floor, height.astype(np.float32, copy=False), valid


def _metadata(scene: BEVScene, pose: CameraPose, config: SynthesisConfig, obs_id: str,
              original_obs_id: str | None, maps: dict[str, np.ndarray]) -> dict[str, Any]:
    """The SPEC §6 metadata of an accepted observation (split left to the build)."""
    camera = config.camera
    s, n = config.supersampling, config.canvas_size
    cam_row, cam_col = config.camera_cell
    cell_m = 1.0 / config.cells_per_metre
    meta = scene.metadata
    return build_metadata(
        maps["floor"], maps["valid"], maps["observed_floor"], maps["unobserved"],
        source=meta.source, scene_id=meta.scene_id, global_id=obs_id,
        heading_deg=pose.heading_deg, camera_floor_position_m=(pose.x_m, pose.y_m),
        original_obs_id=original_obs_id, scene_area_m2=scene.floor_area_m2,
        floor_height_m=meta.floor_height_m, axis_transform=meta.axis_transform,
        source_path=meta.source_path, camera_cell=config.camera_cell,
        hfov_deg=camera.hfov_deg, image_size=(camera.image_width, camera.image_height),
        metres_per_cell=cell_m,
        extra_observation={
            "camera_height_m": camera.height_m,
            "pitch_deg": camera.pitch_deg,
            "image_size": [camera.image_width, camera.image_height],
        },
        extra_scene={
            "scene_resolution_m": scene.resolution_m,
            "scene_shape": list(scene.shape),
            "source_extra": dict(meta.extra),
        },
        crop={
            "canvas_size": n,
            "supersampling": s,
            "canvas_cell_m": config.canvas_cell_m,
            "forward_m": (cam_row + 0.5) * cell_m,
            "behind_m": (config.grid_size - cam_row - 0.5) * cell_m,
            "left_m": (cam_col + 0.5) * cell_m,
            "right_m": (config.grid_size - cam_col - 0.5) * cell_m,
        },
    )


def synthesize(scene: BEVScene, pose: CameraPose, config: SynthesisConfig, *, obs_id: str,
               original_obs_id: str | None = None,
               extra_poses: Sequence[CameraPose] = ()) -> Observation | Rejection:
    """Make the observation of ``scene`` from ``pose``, or say why there is none.

    Args:
        scene: a checked scene (see :meth:`BEVScene.check`).
        pose: camera floor position (world metres) and heading (degrees CCW from +x).
        config: synthesis configuration.
        obs_id: the observation's id (its release folder name without ``obs_``).
        original_obs_id: the observation's name within its scene (``obs_003``).
        extra_poses: earlier camera poses whose views join this one's in O (multi-view
            evidence, :mod:`flatlands.synthesis.multiview`); recorded in the metadata.

    Returns:
        an :class:`Observation` with canonical ``(grid_size, grid_size)`` bool maps, full
        metadata (split ``None``, to be assigned by the build) and
        ``source = canonical_source(scene.metadata.source)``; or a :class:`Rejection`.
    """
    s = config.supersampling
    floor_fine, height_fine, valid_fine = egocentric_layers(scene, pose, config)
    valid = pool_binary(valid_fine, s)
    floor = pool_binary(floor_fine, s) & valid
    if valid.mean() < config.min_valid_fraction:
        return Rejection("acceptance", "valid_coverage")
    if np.count_nonzero(floor) < config.min_floor_cells:
        return Rejection("acceptance", "floor_cells")

    observed_fine = viewshed(height_fine, valid_fine, config.canvas_cell_m,
                             config.canvas_camera_rc, config.camera)
    if extra_poses:
        observed_fine |= extra_observed(scene, pose, extra_poses, config)
    # SPEC §2 order (as Observation.pooled): V, F*, O pooled; F* &= V; O &= V; ...
    observed = pool_binary(observed_fine, s) & valid
    observed_floor = floor & observed
    unobserved = valid & ~observed
    observed_floor_cells = np.count_nonzero(observed_floor)
    if observed_floor_cells < config.min_observed_floor_cells:
        return Rejection("acceptance", "observed_floor_cells")

    if not unobserved.any():
        return Rejection("curation", "empty_eval_region")
    try:
        check_invariants(floor, valid, observed_floor, unobserved, name=obs_id)
    except InvariantError:
        return Rejection("curation", "invariants")
    if not floor[config.camera_cell]:
        return Rejection("curation", "camera_off_floor")

    if float(r_cond(observed_floor, floor)) < config.min_r_cond:
        return Rejection("r_cond", "below_min_r_cond")

    maps = {"floor": floor, "valid": valid, "observed_floor": observed_floor,
            "unobserved": unobserved}
    metadata = _metadata(scene, pose, config, obs_id, original_obs_id, maps)
    if extra_poses:
        metadata.setdefault("observation", {})["extra_views"] = [
            {"camera_floor_position_m": [other.x_m, other.y_m],
             "heading_deg": other.heading_deg} for other in extra_poses]
    return Observation(
        obs_id=obs_id, **maps,
        metadata=metadata,
        split=None, source=canonical_source(scene.metadata.source),
    )


def observe_scene(scene: BEVScene, config: SynthesisConfig, seed: int, *,
                  make_id: Callable[[int], str]) -> tuple[list[Observation], dict[str, int]]:
    """The observations of ``scene`` from the seeded pose stream :func:`sample_poses`.

    Poses are tried until ``config.per_scene`` of them pass acceptance (or, with
    ``config.count_after_filters``, until that many pass every stage), at most
    ``config.max_attempts``. Deterministic: the same scene, config and seed give the same
    observations.

    Args:
        scene: the scene (checked here).
        config: synthesis configuration.
        seed: seed of the pose stream.
        make_id: ``k -> obs_id`` of the ``k``-th kept observation (0-based); its name
            within the scene (``provenance.original_obs_id``) is ``obs_{k:03d}``.

    Returns:
        ``(observations, counts)``: the kept observations, in the order made, and the
        counters of :func:`empty_counts` (``attempts``; ``accepted`` = passed acceptance;
        ``rejected.<stage>[.<rule>]``; ``kept`` = returned).

    Raises:
        FlatLandsDataError: the scene is malformed or has no camera candidate.
    """
    scene.check()
    counts = empty_counts()
    observations: list[Observation] = []
    target = "kept" if config.count_after_filters else "accepted"
    poses = sample_poses(scene, config, np.random.default_rng(seed))
    # the earlier poses of multi-view evidence come from a stream of their own, so a
    # one-view build draws exactly the poses it always drew
    earlier = np.random.default_rng([seed, 1])
    while counts["attempts"] < config.max_attempts and counts[target] < config.per_scene:
        pose = next(poses)
        counts["attempts"] += 1
        index = len(observations)
        extra = (earlier_poses(scene, pose, config.extra_views, earlier)
                 if config.extra_views else [])
        result = synthesize(scene, pose, config, obs_id=make_id(index),
                            original_obs_id=f"obs_{index:03d}", extra_poses=extra)
        if isinstance(result, Rejection):
            counts[f"rejected.{result.stage}"] += 1
            counts[result.key] += 1
            if result.stage != "acceptance":
                counts["accepted"] += 1
        else:
            observations.append(result)
            counts["accepted"] += 1
            counts["kept"] += 1
    return observations, counts


def assign_split(observation: Observation, split: str) -> Observation:
    """Set the split of a synthesised observation and the provenance that records it:
    ``provenance.original_split`` and ``provenance.original_path``
    (``<split folder>/<source>/<scene id>/observations/<original obs id>``). In place;
    returns the observation."""
    if split not in SPLITS:
        raise ValueError(f"split {split!r} is not one of {SPLITS}")
    metadata = dict(observation.metadata)
    provenance = dict(metadata.get("provenance") or {})
    scene = metadata.get("scene") or {}
    name = provenance.get("original_obs_id") or observation.obs_id
    provenance["original_split"] = split
    provenance["original_path"] = (f"{SPLIT_FOLDERS[split]}/{observation.source}/"
                                   f"{scene.get('scene_id')}/observations/{name}")
    metadata["provenance"] = provenance
    observation.metadata = metadata
    observation.split = split
    return observation


__all__ = [
    "REJECTION_RULES",
    "Rejection",
    "assign_split",
    "egocentric_layers",
    "empty_counts",
    "observe_scene",
    "synthesize",
]
