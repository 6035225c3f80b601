"""One RGB(-D) frame to FlatLands evidence maps: depth, floor mask, geometry, BEV.

Stages (each timed, see :attr:`FrameObservation.timings`):

1. ``depth``: the given metric z-depth, else a depth model's estimate (whose intrinsics
   are then used);
2. ``backprojection``: every valid pixel to a camera-frame point, once (then split into
   the floor and obstacle points);
3. ``segmentation``: the floor mask, from the depth alone (``floor="geometric"``: the
   dominant roughly-horizontal plane below the camera) or from the image (``"segformer"``),
   restricted to pixels with a valid depth;
4. ``downsampling`` (voxel grid), ``outliers`` (statistical removal): the floor points
   become a clean camera-frame point cloud;
5. ``plane``: RANSAC floor plane (normal within ``max_normal_angle_deg`` of the image's
   up), the validity filter, and the camera-to-floor frame;
6. ``rasterisation``: the plane's inlier floor points and every other valid pixel (the
   obstacle points) in the floor frame, onto the canonical 256 x 256 grid.

A frame that cannot give a trustworthy observation (too little floor, a poor plane fit,
degenerate geometry) raises :class:`~flatlands.frontend.validity.FrontEndError` with the
reason.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from flatlands.frontend.bev import BEVConfig, rasterise
from flatlands.frontend.geometry import (
    IMAGE_UP,
    OUTLIER_RULES,
    RANSAC_PROBABILITY,
    Plane,
    align_to_floor,
    backproject,
    fit_plane_ransac,
    remove_statistical_outliers,
    voxel_downsample,
)
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.threads import single_threaded_blas
from flatlands.frontend.validity import FrameChecks, FrontEndError, check_frame

FLOOR_MODES: tuple[str, ...] = ("segformer", "geometric")
"""Ways to find the floor pixels: a SegFormer segmenter on the image, or the depth's
dominant roughly-horizontal plane."""

STAGES: tuple[str, ...] = ("depth", "backprojection", "segmentation", "downsampling",
                           "outliers", "plane", "rasterisation")
"""The timed stages of :func:`observe_frame`, in order."""


@dataclass(frozen=True)
class FrontEndConfig:
    """Settings of the front end (defaults: the paper's supplementary material).

    Attributes:
        voxel_m: voxel side of the floor and obstacle point clouds, metres.
        outlier_neighbours, outlier_std_ratio: statistical outlier removal of the floor
            points (``k`` neighbours, threshold in standard deviations).
        outlier_rule: ``paper`` (Open3D's rule) or ``depth`` (distances relative to the
            point's depth; keeps the sparse far floor), see
            :func:`~flatlands.frontend.geometry.remove_statistical_outliers`.
        ransac_trials, ransac_threshold_m: RANSAC floor plane (3-point samples at most,
            inlier distance in metres).
        ransac_probability: confidence of RANSAC's early stop (Open3D's default; 1 runs
            every trial), see :func:`~flatlands.frontend.geometry.fit_plane_ransac`.
        max_normal_angle_deg: a floor normal must lie within this angle of the image's up
            ``(0, -1, 0)`` in the camera frame.
        geometric_voxel_m: voxel side of the geometric floor segmenter's plane search (it
            labels pixels; the floor points are then refitted at ``voxel_m``).
        checks: the frame validity filter.
        bev: rasterisation settings (height band, range, hole closing).
        seed: seeds RANSAC (the geometric segmenter's and the plane fit's).
    """

    voxel_m: float = 0.015
    outlier_neighbours: int = 30
    outlier_std_ratio: float = 1.5
    outlier_rule: str = "paper"
    ransac_trials: int = 1000
    ransac_threshold_m: float = 0.05
    ransac_probability: float = RANSAC_PROBABILITY
    max_normal_angle_deg: float = 30.0
    geometric_voxel_m: float = 0.05
    checks: FrameChecks = field(default_factory=FrameChecks)
    bev: BEVConfig = field(default_factory=BEVConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("voxel_m", "outlier_std_ratio", "ransac_threshold_m", "geometric_voxel_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a number > 0, got {value}")
        for name in ("outlier_neighbours", "ransac_trials"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.ransac_probability <= 1.0:
            raise ValueError(f"ransac_probability must be in (0, 1], got "
                             f"{self.ransac_probability}")
        if self.outlier_rule not in OUTLIER_RULES:
            raise ValueError(f"outlier_rule must be one of {', '.join(OUTLIER_RULES)}, got "
                             f"{self.outlier_rule!r}")
        if not 0.0 < self.max_normal_angle_deg < 90.0:
            raise ValueError(
                f"max_normal_angle_deg must be in (0, 90), got {self.max_normal_angle_deg}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Every setting, nested configs included (JSON-ready)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class FrameObservation:
    """The front end's result for one frame.

    Attributes:
        observed_floor, unobserved, footprint, valid: F_obs, U, O, V, bool ``(256, 256)``
            on the canonical grid (SPEC §1-2).
        floor_mask: bool ``(H, W)`` floor pixels with a valid depth.
        depth_m: float32 ``(H, W)`` z-depth used, metres (0 = no measurement).
        intrinsics: the intrinsics used (given, or the depth model's).
        plane_normal_camera: float64 ``(3,)`` floor normal in the camera frame, pointing up.
        camera_height_m: optical centre above the fitted floor plane, metres.
        pitch_deg, roll_deg: camera pose relative to the floor
            (:class:`~flatlands.frontend.geometry.FloorFrame`).
        inlier_ratio: RANSAC inliers / fitted floor points.
        floor_coverage: floor pixels / all pixels.
        floor_pixels: number of floor pixels with a valid depth.
        observed_floor_cells: ``observed_floor.sum()``.
        timings: seconds per stage (:data:`STAGES`).
        counts: the rasteriser's point and cell counts.
    """

    observed_floor: np.ndarray
    unobserved: np.ndarray
    footprint: np.ndarray
    valid: np.ndarray
    floor_mask: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    plane_normal_camera: np.ndarray
    camera_height_m: float
    pitch_deg: float
    roll_deg: float
    inlier_ratio: float
    floor_coverage: float
    floor_pixels: int
    observed_floor_cells: int
    timings: dict[str, float]
    counts: dict[str, int] = field(default_factory=dict)

    def to_summary(self) -> dict[str, Any]:
        """The frame's scalar facts (no maps), JSON-ready."""
        return {
            "intrinsics": self.intrinsics.to_dict(),
            "plane_normal_camera": [float(value) for value in self.plane_normal_camera],
            "camera_height_m": float(self.camera_height_m),
            "pitch_deg": float(self.pitch_deg),
            "roll_deg": float(self.roll_deg),
            "inlier_ratio": float(self.inlier_ratio),
            "floor_coverage": float(self.floor_coverage),
            "floor_pixels": int(self.floor_pixels),
            "observed_floor_cells": int(self.observed_floor_cells),
            "unobserved_cells": int(self.unobserved.sum()),
            "valid_cells": int(self.valid.sum()),
            "counts": {key: int(value) for key, value in self.counts.items()},
            "timings": {key: float(value) for key, value in self.timings.items()},
        }


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Pixels with a measurement: finite and > 0. bool ``(H, W)``."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def segment_floor(
    rgb: np.ndarray | None,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: str = "geometric",
    segmenter: Any = None,
    config: FrontEndConfig | None = None,
    cloud: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """The floor mask of a frame, before it is restricted to valid depth.

    Args:
        rgb: uint8 ``(H, W, 3)`` (used by ``"segformer"``).
        depth: float ``(H, W)`` z-depth in metres (used by ``"geometric"``).
        intrinsics: of the ``W x H`` image.
        floor: ``"geometric"`` (the depth's dominant roughly-horizontal plane below the
            camera, :func:`flatlands.frontend.segmentation.geometric_floor_mask`) or
            ``"segformer"`` (``segmenter.segment(rgb)``).
        segmenter: a :class:`~flatlands.frontend.segmentation.SegFormerFloorSegmenter`
            (``"segformer"`` only).
        config: RANSAC settings and seed of the geometric segmenter.
        cloud: the valid pixels back-projected with their pixels
            (``backproject(depth, intrinsics, return_pixels=True)``), which the geometric
            segmenter then does not compute again.

    Returns:
        bool ``(H, W)``.
    """
    config = FrontEndConfig() if config is None else config
    if floor == "geometric":
        # imported here: the segmenters' module is only needed when a frame is observed
        from flatlands.frontend.segmentation import GeometricFloorConfig, geometric_floor_mask

        geometric = GeometricFloorConfig(
            voxel_m=config.geometric_voxel_m, ransac_trials=config.ransac_trials,
            threshold_m=config.ransac_threshold_m, probability=config.ransac_probability,
            max_normal_angle_deg=config.max_normal_angle_deg,
        )
        with single_threaded_blas():
            mask, _ = geometric_floor_mask(depth, intrinsics, geometric,
                                           rng=np.random.default_rng(config.seed), cloud=cloud)
        return np.asarray(mask, dtype=bool)
    if floor == "segformer":
        if segmenter is None:
            raise ValueError("floor='segformer' needs a segmenter (--seg-model)")
        if rgb is None:
            raise ValueError("floor='segformer' needs the RGB image")
        return np.asarray(segmenter.segment(rgb), dtype=bool)
    raise ValueError(f"floor must be one of {FLOOR_MODES}, got {floor!r}")


def observe_frame(
    rgb: np.ndarray | None,
    depth: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
    floor: str = "geometric",
    depth_model: Any = None,
    segmenter: Any = None,
    config: FrontEndConfig | None = None,
    plane: Plane | None = None,
) -> FrameObservation:
    """Turn one camera frame into the evidence maps F_obs, U (and O, V).

    Args:
        rgb: uint8 ``(H, W, 3)`` image (``None`` is allowed with a given depth and the
            geometric floor).
        depth: float ``(H, W)`` metric z-depth (0 or non-finite = no measurement); ``None``
            estimates it with ``depth_model``.
        intrinsics: of the ``W x H`` image; required with a given depth unless
            ``depth_model`` is there to estimate them.
        floor: ``"geometric"`` or ``"segformer"`` (:func:`segment_floor`).
        depth_model: a :class:`~flatlands.frontend.depth_model.DepthProEstimator`.
        segmenter: a :class:`~flatlands.frontend.segmentation.SegFormerFloorSegmenter`.
        config: default :class:`FrontEndConfig`.
        plane: a known floor plane in camera coordinates (normal up, offset the camera's
            height): no RANSAC fit, the floor points within the RANSAC threshold of it are
            its inliers (a fused sequence levels every frame to the first frame's floor).

    Returns:
        :class:`FrameObservation`.

    Raises:
        FrontEndError: the frame is rejected (the validity filter, or degenerate geometry:
            no valid depth, too few floor points, no plane below the camera, no observed
            floor cell on the map, nothing left unobserved).
        ValueError: inconsistent inputs (shapes, missing intrinsics or models).
    """
    config = FrontEndConfig() if config is None else config
    if floor not in FLOOR_MODES:
        raise ValueError(f"floor must be one of {FLOOR_MODES}, got {floor!r}")
    timings = dict.fromkeys(STAGES, 0.0)
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] += now - clock
        clock = now

    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must have shape (H, W, 3), got {rgb.shape}")
    if depth is None:
        if depth_model is None:
            raise ValueError("observe_frame needs a depth map or a depth model")
        if rgb is None:
            raise ValueError("a depth model needs the RGB image")
        estimate = depth_model.estimate(rgb, intrinsics)
        depth, intrinsics = estimate.depth_m, estimate.intrinsics
    elif intrinsics is None:
        if depth_model is None or rgb is None:
            raise ValueError("a given depth map needs --intrinsics (fx fy cx cy), or a depth "
                             "model to estimate them")
        intrinsics = depth_model.estimate(rgb).intrinsics
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must have shape (H, W), got {depth.shape}")
    height, width = depth.shape
    if rgb is not None and rgb.shape[:2] != depth.shape:
        raise ValueError(f"depth is {width} x {height}, the image is {rgb.shape[1]} x "
                         f"{rgb.shape[0]}")
    if (intrinsics.width, intrinsics.height) != (width, height):
        raise ValueError(f"intrinsics are for {intrinsics.width} x {intrinsics.height}, the "
                         f"depth is {width} x {height}")
    valid = valid_depth(depth)
    lap("depth")
    if not valid.any():
        raise FrontEndError("the depth map has no valid measurement")

    # every valid pixel once: the geometric segmenter's input, then floor and obstacles
    cloud = backproject(depth, intrinsics, return_pixels=True)
    lap("backprojection")
    mask = segment_floor(rgb, depth, intrinsics, floor, segmenter, config, cloud)
    if mask.shape != depth.shape:
        raise ValueError(f"floor mask has shape {mask.shape}, expected {depth.shape}")
    mask = mask & valid
    lap("segmentation")
    floor_pixels = int(mask.sum())
    total_pixels = height * width
    # pixel count and coverage first: no plane is fitted to a handful of pixels
    check_frame(floor_pixels, total_pixels, 1.0, config.checks)

    with single_threaded_blas():  # small products: see flatlands.frontend.threads
        points, (rows, cols) = cloud
        on_floor = mask[rows, cols]
        # compress: 4x faster than boolean row indexing, the same rows in the same order
        floor_points = np.compress(on_floor, points, axis=0)
        obstacle_points = np.compress(~on_floor, points, axis=0)
        lap("backprojection")
        floor_points = voxel_downsample(floor_points, config.voxel_m)
        obstacle_points = voxel_downsample(obstacle_points, config.voxel_m)
        lap("downsampling")
        floor_points = floor_points[remove_statistical_outliers(
            floor_points, config.outlier_neighbours, config.outlier_std_ratio,
            config.outlier_rule)]
        lap("outliers")
        if plane is None:
            plane, inliers = fit_plane_ransac(
                floor_points, trials=config.ransac_trials, threshold_m=config.ransac_threshold_m,
                rng=config.seed, normal_prior=IMAGE_UP, max_angle_deg=config.max_normal_angle_deg,
                probability=config.ransac_probability,
            )
        else:
            inliers = np.abs(plane.signed_distance(floor_points)) <= config.ransac_threshold_m
            if not inliers.any():
                raise FrontEndError("no floor point lies on the given floor plane")
        inlier_ratio = float(inliers.mean())
        check_frame(floor_pixels, total_pixels, inlier_ratio, config.checks)
        frame = align_to_floor(plane)
        lap("plane")

        bev = rasterise(frame.to_floor(floor_points[inliers]), frame.to_floor(obstacle_points),
                        config.bev)
        lap("rasterisation")
    if not bev.observed_floor.any():
        raise FrontEndError("no observed floor cell on the 10 m x 10 m map")
    if not bev.unobserved.any():
        raise FrontEndError("no unobserved cell: nothing to complete")

    return FrameObservation(
        observed_floor=bev.observed_floor,
        unobserved=bev.unobserved,
        footprint=bev.footprint,
        valid=bev.valid,
        floor_mask=mask,
        depth_m=depth,
        intrinsics=intrinsics,
        plane_normal_camera=frame.normal_camera.copy(),
        camera_height_m=float(frame.camera_height_m),
        pitch_deg=frame.pitch_deg,
        roll_deg=frame.roll_deg,
        inlier_ratio=inlier_ratio,
        floor_coverage=floor_pixels / total_pixels,
        floor_pixels=floor_pixels,
        observed_floor_cells=int(bev.observed_floor.sum()),
        timings=timings,
        counts=dict(bev.counts),
    )
