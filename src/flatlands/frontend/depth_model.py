"""Metric depth from one RGB image with Apple's Depth Pro (transformers'
``DepthProForDepthEstimation``), loaded from a local folder.

Pre- and post-processing are written here (no processor class, so no torchvision):

- in: uint8 RGB -> ``[0, 1]`` -> ``(x - 0.5) / 0.5`` per channel -> bilinear resize to the
  network's square input (1536 x 1536 for the released model);
- out: the network predicts *canonical inverse depth*; with the focal length ``f_px`` of the
  original ``W``-pixel-wide image (given, or from the network's field-of-view estimate),
  ``inverse = predicted W / f_px``, resized bilinearly to ``(H, W)``, and
  ``depth = 1 / clamp(inverse, 1e-4, 1e4)`` metres. This is the rule of Apple's
  ``DepthPro.infer`` and of transformers' ``post_process_depth_estimation``.

transformers (the ``frontend`` extra) is imported on first load only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from flatlands.errors import FlatLandsDataError
from flatlands.frontend.image_ops import (
    Preprocessing,
    load_pretrained,
    normalize,
    read_model_config,
    read_preprocessing,
    resize,
    resolve_model_source,
    to_tensor,
)
from flatlands.frontend.intrinsics import Intrinsics

if TYPE_CHECKING:
    from transformers import DepthProConfig, DepthProForDepthEstimation

DEPTH_PRO_MEAN: tuple[float, float, float] = (0.5, 0.5, 0.5)
DEPTH_PRO_STD: tuple[float, float, float] = (0.5, 0.5, 0.5)
MIN_INVERSE_DEPTH: float = 1e-4
"""Inverse depth is clamped to ``[1e-4, 1e4]`` 1/m, so depth lies in ``[1e-4, 1e4]`` m."""
MAX_INVERSE_DEPTH: float = 1e4


def depth_pro_input_size(config: DepthProConfig) -> tuple[int, int]:
    """The ``(height, width)`` a Depth Pro network is built for.

    The patch encoder shrinks the input by each of ``scaled_images_ratios`` and tiles every
    scaled copy with ``patch_size``-pixel patches; the smallest copy is exactly one patch
    (and the encoder refuses anything smaller), so the input side is
    ``patch_size / min(scaled_images_ratios)``: 384 / 0.25 = 1536 for the released model.
    """
    patch = config.patch_size
    patch_height, patch_width = (patch, patch) if isinstance(patch, int) else patch
    ratio = min(config.scaled_images_ratios)
    return round(patch_height / ratio), round(patch_width / ratio)


@dataclass(frozen=True, eq=False)
class DepthEstimate:
    """One image's metric depth.

    Attributes:
        depth_m: float32 ``(H, W)`` z-depth in metres at the image's resolution, in
            ``[1e-4, 1e4]``.
        intrinsics: the intrinsics the metric scale rests on: those given, else
            :meth:`Intrinsics.from_fov` of the network's field of view (square pixels,
            principal point at ``(W / 2, H / 2)``).
        field_of_view_deg: the network's horizontal field-of-view estimate in degrees, or
            ``None`` when it has no field-of-view head.
        focal_px: the horizontal focal length (pixels of the ``W``-wide image) used to
            scale the canonical inverse depth.
    """

    depth_m: np.ndarray
    intrinsics: Intrinsics
    field_of_view_deg: float | None
    focal_px: float


class DepthProEstimator:
    """Depth Pro on one device; build with :meth:`from_folder`."""

    def __init__(
        self,
        model: DepthProForDepthEstimation,
        preprocessing: Preprocessing,
        folder: str | Path = "<in memory>",
        device: str | torch.device = "cpu",
    ) -> None:
        self.model = model.eval()
        self.preprocessing = preprocessing
        self.folder = Path(folder)
        self.device = torch.device(device)

    @classmethod
    def from_folder(
        cls, folder: str | Path, device: str | torch.device = "cpu"
    ) -> DepthProEstimator:
        """Load a saved ``DepthProForDepthEstimation`` (``config.json`` + weights) from a
        local folder, or from a hub id (e.g. :data:`DEFAULT_DEPTH_MODEL`) fetched by
        ``huggingface_hub`` (:func:`resolve_model_source`).

        The input size is :func:`depth_pro_input_size` of the config, normalisation mean
        and std 0.5; a ``preprocessor_config.json`` in the folder overrides all three.

        Raises:
            FlatLandsDataError: naming the folder, when it lacks the files, holds another
                kind of model, or cannot be loaded.
        """
        path = resolve_model_source(folder, "Depth Pro")
        config = read_model_config(path, "depth_pro", "Depth Pro")
        model = load_pretrained(path, "DepthProForDepthEstimation", config, "Depth Pro")
        default = Preprocessing(depth_pro_input_size(config), DEPTH_PRO_MEAN, DEPTH_PRO_STD)
        return cls(model.to(device), read_preprocessing(path, default), path, device)

    @property
    def input_size(self) -> tuple[int, int]:
        """``(height, width)`` of the network input."""
        return self.preprocessing.size

    @property
    def has_fov_head(self) -> bool:
        """Whether the network estimates the field of view (else intrinsics are needed)."""
        return self.model.fov_model is not None

    def preprocess(self, rgb: np.ndarray) -> torch.Tensor:
        """uint8 ``(H, W, 3)`` -> float32 ``(1, 3, h, w)`` network input at
        :attr:`input_size` (normalised, then resized bilinearly without antialiasing, as
        transformers' ``DepthProImageProcessor`` and Apple's code do)."""
        image = normalize(to_tensor(rgb), self.preprocessing.mean, self.preprocessing.std)
        return resize(image, self.input_size, mode="bilinear", antialias=False)

    def estimate(self, rgb: np.ndarray, intrinsics: Intrinsics | None = None) -> DepthEstimate:
        """Metric depth of a uint8 ``(H, W, 3)`` RGB image.

        Args:
            rgb: the image.
            intrinsics: the camera's, for a ``W x H`` image; ``None`` = use the network's
                field of view.

        Raises:
            FlatLandsDataError: intrinsics for another image size; no intrinsics and no
                field-of-view head; a field-of-view estimate outside ``(0, 180)`` deg.
        """
        pixel_values = self.preprocess(rgb)
        height, width = np.asarray(rgb).shape[:2]
        if intrinsics is not None and (intrinsics.width, intrinsics.height) != (width, height):
            raise FlatLandsDataError(
                "intrinsics", f"intrinsics are for a {intrinsics.width} x {intrinsics.height} "
                f"image, the image is {width} x {height}"
            )
        if intrinsics is None and not self.has_fov_head:
            raise FlatLandsDataError(
                self.folder, "needs --intrinsics: the model has no field-of-view head"
            )
        parameter = next(self.model.parameters())
        with torch.inference_mode():
            outputs = self.model(
                pixel_values=pixel_values.to(device=self.device, dtype=parameter.dtype)
            )
        canonical = outputs.predicted_depth.float()  # (1, h', w') canonical inverse depth
        fov = None if outputs.field_of_view is None else float(outputs.field_of_view[0])
        if intrinsics is None:
            if not (fov is not None and 0.0 < fov < 180.0):
                raise FlatLandsDataError(
                    self.folder, f"the model's field of view ({fov} deg) is not in (0, 180); "
                    "pass --intrinsics"
                )
            intrinsics = Intrinsics.from_fov(width, height, fov)  # fx = 0.5 W / tan(fov / 2)
        focal_px = float(intrinsics.fx)
        inverse = resize(canonical.unsqueeze(1) * (width / focal_px), (height, width),
                         mode="bilinear", antialias=False)
        depth = 1.0 / inverse.clamp(MIN_INVERSE_DEPTH, MAX_INVERSE_DEPTH)
        return DepthEstimate(
            depth_m=depth[0, 0].cpu().numpy().astype(np.float32),
            intrinsics=intrinsics,
            field_of_view_deg=fov,
            focal_px=focal_px,
        )
