"""Which pixels are floor: a SegFormer semantic segmenter, or geometry when depth is known.

- :class:`SegFormerFloorSegmenter`: transformers' ``SegformerForSemanticSegmentation``
  (e.g. the ADE20K checkpoints, floor = class 3) loaded from a local folder; the floor is
  every class whose label has the word "floor" (:func:`floor_class_ids`).
- :func:`geometric_floor_mask`: the pixels on the dominant roughly-horizontal plane below
  the camera, from a metric depth map alone.

transformers (the ``frontend`` extra) is imported on first load only.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from flatlands.errors import FlatLandsDataError
from flatlands.frontend.geometry import (
    IMAGE_UP,
    RANSAC_PROBABILITY,
    Plane,
    backproject,
    fit_plane_ransac,
    voxel_downsample,
)
from flatlands.frontend.image_ops import (
    Preprocessing,
    load_pretrained,
    normalize,
    read_model_config,
    read_preprocessing,
    resize,
    resize_logits,
    resolve_model_source,
    to_tensor,
)
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.validity import FrontEndError

if TYPE_CHECKING:
    from transformers import SegformerForSemanticSegmentation

SEGFORMER_PREPROCESSING = Preprocessing(
    size=(512, 512), mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225)
)
"""SegFormer's default input: 512 x 512, ImageNet mean and std (transformers' processor)."""

MAX_CEILING_REFITS: int = 3
"""Planes above the camera (ceilings) :func:`geometric_floor_mask` removes before giving up."""


def floor_class_ids(id2label: Mapping[int | str, str]) -> tuple[int, ...]:
    """The ids of the classes whose label has the word "floor".

    A label is lower-cased and split on non-letters (``"floor, flooring"`` ->
    ``floor``, ``flooring``), so "floor" matches but "flower" or "flooring" alone do not.

    Returns:
        The matching ids, ascending (ADE20K: ``(3,)``).

    Raises:
        ValueError: no label has the word; the message lists the labels searched.
    """
    ids = sorted(
        int(class_id) for class_id, label in id2label.items()
        if "floor" in re.split(r"[^a-z]+", str(label).lower())
    )
    if not ids:
        labels = ", ".join(f"{class_id}: {label!r}" for class_id, label in id2label.items())
        raise ValueError(f"no class label has the word 'floor' (labels: {labels})")
    return tuple(ids)


class SegFormerFloorSegmenter:
    """A SegFormer floor segmenter on one device; build with :meth:`from_folder`."""

    def __init__(
        self,
        model: SegformerForSemanticSegmentation,
        preprocessing: Preprocessing,
        floor_ids: tuple[int, ...],
        folder: str | Path = "<in memory>",
        device: str | torch.device = "cpu",
    ) -> None:
        self.model = model.eval()
        self.preprocessing = preprocessing
        self.floor_ids = tuple(floor_ids)
        self.folder = Path(folder)
        self.device = torch.device(device)

    @classmethod
    def from_folder(
        cls, folder: str | Path, device: str | torch.device = "cpu"
    ) -> SegFormerFloorSegmenter:
        """Load a saved ``SegformerForSemanticSegmentation`` (``config.json`` + weights)
        from a local folder, or from a hub id (e.g. :data:`DEFAULT_SEG_MODEL`) fetched by
        ``huggingface_hub`` (:func:`resolve_model_source`).

        Input 512 x 512 with ImageNet mean and std unless the folder's
        ``preprocessor_config.json`` says otherwise.

        Raises:
            FlatLandsDataError: naming the folder, when it lacks the files, holds another
                kind of model, cannot be loaded, or has no "floor" class (the message lists
                the labels).
        """
        path = resolve_model_source(folder, "SegFormer")
        config = read_model_config(path, "segformer", "SegFormer")
        try:
            floor_ids = floor_class_ids(config.id2label)
        except ValueError as error:
            raise FlatLandsDataError(path, str(error)) from error
        model = load_pretrained(path, "SegformerForSemanticSegmentation", config, "SegFormer")
        preprocessing = read_preprocessing(path, SEGFORMER_PREPROCESSING)
        return cls(model.to(device), preprocessing, floor_ids, path, device)

    @property
    def input_size(self) -> tuple[int, int]:
        """``(height, width)`` of the network input."""
        return self.preprocessing.size

    def preprocess(self, rgb: np.ndarray) -> torch.Tensor:
        """uint8 ``(H, W, 3)`` -> float32 ``(1, 3, h, w)``: ``[0, 1]``, antialiased bilinear
        resize to :attr:`input_size` (as the processor's PIL resize), then normalised."""
        image = resize(to_tensor(rgb), self.input_size, mode="bilinear", antialias=True)
        return normalize(image, self.preprocessing.mean, self.preprocessing.std)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """Floor mask of a uint8 ``(H, W, 3)`` RGB image.

        The logits (1/4 of the input resolution) are upsampled bilinearly to ``(H, W)``; a
        pixel is floor iff its arg-max class is one of :attr:`floor_ids`.

        Returns:
            bool ``(H, W)``.
        """
        pixel_values = self.preprocess(rgb)
        height, width = np.asarray(rgb).shape[:2]
        parameter = next(self.model.parameters())
        with torch.inference_mode():
            logits = self.model(
                pixel_values=pixel_values.to(device=self.device, dtype=parameter.dtype)
            ).logits
        labels = resize_logits(logits.float(), (height, width)).argmax(dim=1)[0]
        floor_ids = torch.as_tensor(self.floor_ids, device=labels.device)
        return torch.isin(labels, floor_ids).cpu().numpy()


@dataclass(frozen=True)
class GeometricFloorConfig:
    """Settings of :func:`geometric_floor_mask`.

    Attributes:
        voxel_m: voxel side (metres) of the down-sampling before the fit, so near and far
            surfaces weigh by area rather than by pixel count.
        ransac_trials: 3-point samples per RANSAC fit, at most.
        probability: confidence of RANSAC's early stop (1: every trial runs).
        threshold_m: inlier distance (metres), for the fit and for the mask.
        max_normal_angle_deg: largest angle between the plane normal and the image's up.
    """

    voxel_m: float = 0.05
    ransac_trials: int = 1000
    threshold_m: float = 0.05
    max_normal_angle_deg: float = 30.0
    probability: float = RANSAC_PROBABILITY

    def __post_init__(self) -> None:
        for name in ("voxel_m", "threshold_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.ransac_trials < 1:
            raise ValueError(f"ransac_trials must be >= 1, got {self.ransac_trials}")
        if not 0.0 < self.probability <= 1.0:
            raise ValueError(f"probability must be in (0, 1], got {self.probability}")
        if not 0 < self.max_normal_angle_deg < 90:
            raise ValueError(
                f"max_normal_angle_deg must be in (0, 90), got {self.max_normal_angle_deg}"
            )


def _below_camera(plane: Plane) -> bool:
    # fitted planes face the camera, so a floor's normal points up (towards the image's up)
    return plane.offset > 0 and float(plane.normal @ np.asarray(IMAGE_UP)) > 0


def geometric_floor_mask(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    config: GeometricFloorConfig | None = None,
    rng: np.random.Generator | int | None = None,
    cloud: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, Plane]:
    """The floor as the dominant roughly-horizontal plane below the camera.

    Every valid pixel is back-projected; the voxel-downsampled points are fitted by
    RANSAC restricted to normals within ``max_normal_angle_deg`` of the image's up
    ``(0, -1, 0)``. A plane above the camera (a ceiling) has its inliers removed and the
    rest refitted, up to :data:`MAX_CEILING_REFITS` times. The floor mask is the valid
    pixels within ``threshold_m`` of the plane.

    Args:
        depth: float ``(H, W)`` z-depth in metres; ``<= 0`` or non-finite = no measurement.
        intrinsics: of the ``W x H`` image.
        config: settings (default :class:`GeometricFloorConfig`).
        rng: generator or seed for RANSAC; ``None`` = seed 0.
        cloud: the valid pixels' points and pixels as ``backproject(depth, intrinsics,
            return_pixels=True)`` gives them, when the caller has them already.

    Returns:
        ``(mask, plane)``: bool ``(H, W)`` floor mask and the camera-frame floor
        :class:`Plane` (normal up, ``offset`` = camera height in metres).

    Raises:
        FrontEndError: too few points, no plane within the angle, or none below the camera.
    """
    config = GeometricFloorConfig() if config is None else config
    generator = np.random.default_rng(0 if rng is None else rng)
    if cloud is None:
        cloud = backproject(depth, intrinsics, return_pixels=True)
    points, (rows, cols) = cloud
    candidates = voxel_downsample(points, config.voxel_m)
    for attempt in range(1 + MAX_CEILING_REFITS):
        try:
            plane, inliers = fit_plane_ransac(
                candidates,
                trials=config.ransac_trials,
                threshold_m=config.threshold_m,
                rng=generator,
                normal_prior=IMAGE_UP,
                max_angle_deg=config.max_normal_angle_deg,
                probability=config.probability,
            )
        except FrontEndError:
            if attempt == 0:
                raise
            raise FrontEndError(
                "no floor plane below the camera (only planes above it, e.g. a ceiling)"
            ) from None
        if _below_camera(plane):
            break
        candidates = candidates[~inliers]
    else:
        raise FrontEndError(
            f"no floor plane below the camera (the {1 + MAX_CEILING_REFITS} dominant "
            "horizontal planes are all above it)"
        )
    mask = np.zeros((intrinsics.height, intrinsics.width), dtype=bool)
    on_plane = np.abs(plane.signed_distance(points)) < config.threshold_m
    mask[rows[on_plane], cols[on_plane]] = True
    return mask, plane
