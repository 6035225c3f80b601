"""Image pre-processing for the front end's networks, written with torch alone.

The transformers image processors of Depth Pro need torchvision; these few transforms
replace them (and the processor classes) so the front end runs on a plain torch install.
Images are float32 ``(B, C, H, W)`` tensors; sizes are ``(height, width)``.

Also here: the checks on a local model folder and the reading of its
``preprocessor_config.json``, shared by the Depth Pro and SegFormer wrappers.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from flatlands.errors import FlatLandsDataError

WEIGHT_FILES: tuple[str, ...] = (
    "model.safetensors",
    "model.safetensors.index.json",
    "pytorch_model.bin",
    "pytorch_model.bin.index.json",
)
"""File names ``from_pretrained`` reads weights from (single file or sharded index)."""

_SMOOTH_MODES = ("bilinear", "bicubic")  # modes with align_corners and antialias


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """uint8 ``(H, W, 3)`` RGB image -> float32 ``(1, 3, H, W)`` in ``[0, 1]`` (value / 255)."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(
            f"expected a uint8 (H, W, 3) RGB image, got dtype {rgb.dtype} shape {rgb.shape}"
        )
    image = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).unsqueeze(0)
    return image.to(torch.float32) / 255.0


def normalize(
    x: torch.Tensor, mean: Sequence[float], std: Sequence[float]
) -> torch.Tensor:
    """Per-channel ``(x - mean[c]) / std[c]`` of a float ``(B, C, H, W)`` tensor."""
    mean_t = torch.as_tensor(mean, dtype=x.dtype, device=x.device).reshape(1, -1, 1, 1)
    std_t = torch.as_tensor(std, dtype=x.dtype, device=x.device).reshape(1, -1, 1, 1)
    if mean_t.shape[1] != x.shape[1] or std_t.shape[1] != x.shape[1]:
        raise ValueError(
            f"mean and std need one value per channel ({x.shape[1]}), got {list(mean)} and "
            f"{list(std)}"
        )
    return (x - mean_t) / std_t


def resize(
    x: torch.Tensor, size: tuple[int, int], mode: str = "bilinear", antialias: bool = True
) -> torch.Tensor:
    """Resize a float ``(B, C, h, w)`` tensor to ``(B, C, height, width)``.

    :func:`torch.nn.functional.interpolate` with ``align_corners=False`` (pixel-centre
    sampling, the convention of PIL, torchvision and the models' own code). ``antialias``
    low-pass filters when shrinking (as PIL does); it applies to bilinear and bicubic only.
    """
    height, width = (int(side) for side in size)
    if height < 1 or width < 1:
        raise ValueError(f"resize size must be >= 1 x 1, got {size}")
    if mode in _SMOOTH_MODES:
        return F.interpolate(x, size=(height, width), mode=mode, align_corners=False,
                             antialias=antialias)
    return F.interpolate(x, size=(height, width), mode=mode)


def resize_logits(logits: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Upsample float ``(B, classes, h, w)`` logits to ``(B, classes, height, width)``:
    bilinear, ``align_corners=False``, no antialiasing (as transformers'
    ``post_process_semantic_segmentation``)."""
    return resize(logits, size, mode="bilinear", antialias=False)


def model_folder(folder: str | Path, model_name: str) -> Path:
    """Check that ``folder`` is a local model folder: ``config.json`` + a weight file.

    Raises:
        FlatLandsDataError: naming the folder, when it is missing or lacks those files.
    """
    path = Path(folder)
    missing = f"no {model_name} model (config.json + model.safetensors)"
    if not path.is_dir():
        raise FlatLandsDataError(path, f"{missing}: the folder does not exist")
    if not (path / "config.json").is_file():
        raise FlatLandsDataError(path, f"{missing}: config.json not found")
    if not any((path / name).is_file() for name in WEIGHT_FILES):
        raise FlatLandsDataError(
            path, f"{missing}: no weight file (one of {', '.join(WEIGHT_FILES)})"
        )
    return path



HUB_ID = re.compile(r"[A-Za-z0-9][\w.-]*/[\w.-]+")
"""A Hugging Face hub model id, ``owner/name``."""

HUB_FILES: tuple[str, ...] = ("config.json", "preprocessor_config.json", "*.safetensors",
                              "*.safetensors.index.json")
"""What is fetched of a hub model (no PyTorch pickles)."""

DEFAULT_DEPTH_MODEL = "apple/DepthPro-hf"
"""The documented hub id of Depth Pro (``--depth-model``)."""

DEFAULT_SEG_MODEL = "nvidia/segformer-b5-finetuned-ade-640-640"
"""The documented hub id of SegFormer-B5 trained on ADE20K (``--seg-model``)."""


def is_hub_id(source: str | Path) -> bool:
    """Whether ``source`` names a hub model rather than a local folder: it is no existing
    path and reads ``owner/name``."""
    return not Path(source).exists() and HUB_ID.fullmatch(str(source)) is not None


def resolve_model_source(source: str | Path, model_name: str) -> Path:
    """The local model folder of ``source``: the folder itself, or for a hub id the
    snapshot ``huggingface_hub`` downloads (or finds in its cache) of its config,
    preprocessor config and safetensors weights.

    Raises:
        FlatLandsDataError: naming the folder or the id: a folder without the model files,
            or a hub model that cannot be fetched (offline, unknown id), with how to get
            the folder on a machine that is online.
    """
    if not is_hub_id(source):
        return model_folder(source, model_name)
    try:
        from huggingface_hub import snapshot_download
        from huggingface_hub.errors import HfHubHTTPError
    except ImportError as error:
        raise FlatLandsDataError(f"hub model {source}", f"{model_name} from the hub needs "
                                 "huggingface_hub: pip install 'flatlands[frontend]'") from error
    offline = os.environ.get("HF_HUB_OFFLINE", "").lower() not in ("", "0", "false", "no")
    try:  # the environment is read now: huggingface_hub reads it once, when imported
        folder = snapshot_download(repo_id=str(source), allow_patterns=list(HUB_FILES),
                                   local_files_only=offline)
    except (OSError, ValueError, HfHubHTTPError) as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise FlatLandsDataError(
            f"hub model {source}", f"cannot get the {model_name} model ({type(error).__name__}"
            f"{': ' + reason if reason else ''}); offline, download it on a machine that is "
            f"online with `huggingface-cli download {source} --local-dir DIR` and pass DIR"
        ) from error
    return model_folder(folder, model_name)

@dataclass(frozen=True)
class Preprocessing:
    """How a network wants its input: resize to ``size``, then normalise.

    Attributes:
        size: ``(height, width)`` in pixels.
        mean, std: per-channel normalisation of the ``[0, 1]`` image.
    """

    size: tuple[int, int]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]


def _three(value: object, name: str, where: Path) -> tuple[float, float, float]:
    values = [value] * 3 if isinstance(value, int | float) else value
    if not (
        isinstance(values, list | tuple) and len(values) == 3
        and all(isinstance(item, int | float) and math.isfinite(item) for item in values)
    ):
        raise FlatLandsDataError(where, f"{name} must be 3 numbers (one per channel), got {value}")
    if name == "image_std" and not all(item > 0 for item in values):
        raise FlatLandsDataError(where, f"image_std must be > 0, got {value}")
    first, second, third = (float(item) for item in values)
    return first, second, third


def _size(value: object, where: Path) -> tuple[int, int]:
    if isinstance(value, int):
        height = width = value
    elif isinstance(value, dict) and {"height", "width"} <= value.keys():
        height, width = value["height"], value["width"]
    else:
        raise FlatLandsDataError(
            where, f"size must be an integer or {{'height': h, 'width': w}}, got {value}"
        )
    if not all(isinstance(side, int) and side >= 1 for side in (height, width)):
        raise FlatLandsDataError(where, f"size must be positive integers, got {value}")
    return height, width


def read_preprocessing(folder: Path, default: Preprocessing) -> Preprocessing:
    """``default``, with the ``size``, ``image_mean`` and ``image_std`` of the folder's
    ``preprocessor_config.json`` (when it exists) taking precedence.

    Raises:
        FlatLandsDataError: naming the file, when it is not valid JSON or a value is malformed.
    """
    path = Path(folder) / "preprocessor_config.json"
    if not path.is_file():
        return default
    try:
        settings = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise FlatLandsDataError(path, f"cannot read the preprocessor config ({error})") from error
    if not isinstance(settings, dict):
        raise FlatLandsDataError(path, "the preprocessor config must be a JSON object")
    return Preprocessing(
        size=_size(settings["size"], path) if "size" in settings else default.size,
        mean=_three(settings["image_mean"], "image_mean", path)
        if "image_mean" in settings else default.mean,
        std=_three(settings["image_std"], "image_std", path)
        if "image_std" in settings else default.std,
    )


def _transformers(model_name: str):
    try:
        import transformers
    except ImportError as error:
        raise ImportError(
            f"{model_name} needs transformers: pip install 'flatlands[frontend]'"
        ) from error
    return transformers


def read_model_config(path: Path, model_type: str, model_name: str):
    """The ``transformers`` config in ``path`` (local files only), which must be of
    ``model_type``.

    Raises:
        FlatLandsDataError: naming the folder, when the config is unreadable or of another
            model type.
    """
    transformers = _transformers(model_name)
    try:
        config = transformers.AutoConfig.from_pretrained(path, local_files_only=True)
    except (OSError, ValueError) as error:
        raise FlatLandsDataError(path, f"cannot read the model config ({error})") from error
    if config.model_type != model_type:
        raise FlatLandsDataError(
            path, f"no {model_name} model (config.json + model.safetensors): config.json is "
            f"for a '{config.model_type}' model"
        )
    return config


def load_pretrained(path: Path, class_name: str, config, model_name: str):
    """``transformers.<class_name>.from_pretrained(path)`` offline, in eval mode.

    Raises:
        FlatLandsDataError: naming the folder, when the weights cannot be loaded.
    """
    model_class = getattr(_transformers(model_name), class_name)
    try:
        model = model_class.from_pretrained(path, config=config, local_files_only=True)
    except (OSError, ValueError, RuntimeError) as error:
        raise FlatLandsDataError(path, f"cannot load the {model_name} model ({error})") from error
    return model.eval()
