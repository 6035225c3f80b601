"""Reading the front end's inputs: metric depth maps and RGB images.

Depth maps are z-depth (distance along the optical axis, not along the ray) in metres,
float32 ``(H, W)``; 0 means "no measurement". Accepted files:

- ``.npy``: a 2-D float array in metres (an integer array needs ``depth_scale``);
- ``.png``: a 16-bit single-channel PNG (Pillow mode ``I;16`` or ``I``) of integer units,
  divided by ``depth_scale`` (units per metre, e.g. 1000 for millimetres; required).

When ``depth_scale`` is given it divides the stored values of either format.
Every bad input raises :class:`~flatlands.errors.FlatLandsDataError` naming the file and
the rule it breaks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image

from flatlands.errors import FlatLandsDataError

DEPTH_SUFFIXES: tuple[str, ...] = (".npy", ".png")
"""File suffixes :func:`load_depth` reads."""


def _read_npy(path: Path, depth_scale: float | None) -> np.ndarray:
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:  # EOFError: an empty file
        raise FlatLandsDataError(path, f"cannot read the depth map ({error})") from error
    if not isinstance(values, np.ndarray):
        raise FlatLandsDataError(path, "a .npy depth map must hold one array, not an archive")
    if values.dtype.kind not in "fiu":
        raise FlatLandsDataError(
            path, f"a .npy depth map must hold real numbers, got dtype {values.dtype}"
        )
    if values.dtype.kind in "iu" and depth_scale is None:
        raise FlatLandsDataError(
            path, f"an integer ({values.dtype}) .npy depth map needs --depth-scale "
            "(units per metre, e.g. 1000 for millimetres)"
        )
    return values


def _read_png(path: Path, depth_scale: float | None) -> np.ndarray:
    if depth_scale is None:
        raise FlatLandsDataError(
            path, "a PNG depth map needs --depth-scale (units per metre, e.g. 1000 for "
            "millimetres)"
        )
    try:
        with Image.open(path) as image:
            image.load()
            mode = image.mode
            if not (mode == "I" or mode.startswith("I;16")):
                raise FlatLandsDataError(
                    path, f"a PNG depth map must be 16-bit single-channel (mode I;16 or I), "
                    f"got mode {mode}"
                )
            values = np.array(image)
    except OSError as error:
        raise FlatLandsDataError(path, f"cannot read the depth map ({error})") from error
    return values


def load_depth(
    path: str | Path,
    depth_scale: float | None = None,
    expected_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Load a metric z-depth map.

    Args:
        path: ``.npy`` (metres) or 16-bit ``.png`` (integer units) file.
        depth_scale: stored units per metre (depth = stored / depth_scale); required for PNG
            and integer ``.npy``, optional (default: metres) for float ``.npy``.
        expected_shape: ``(H, W)`` the map must have, e.g. that of the RGB image.

    Returns:
        float32 ``(H, W)`` depth in metres, >= 0; non-finite values become 0 (no measurement).

    Raises:
        FlatLandsDataError: naming ``path``, when the file is missing or unreadable, of
            another format, not 2-D, of a size other than ``expected_shape``, holds negative
            values, or has no finite positive value.
    """
    path = Path(path)
    if depth_scale is not None and not (math.isfinite(depth_scale) and depth_scale > 0):
        raise FlatLandsDataError(path, f"depth scale must be a number > 0, got {depth_scale}")
    if not path.is_file():
        raise FlatLandsDataError(path, "depth file not found")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        values = _read_npy(path, depth_scale)
    elif suffix == ".png":
        values = _read_png(path, depth_scale)
    else:
        raise FlatLandsDataError(
            path, f"unsupported depth format '{path.suffix}' (use .npy in metres or a 16-bit "
            ".png with --depth-scale)"
        )
    if values.ndim != 2:
        raise FlatLandsDataError(
            path, f"depth must be a 2-D (H, W) array, got shape {values.shape}"
        )
    if expected_shape is not None and tuple(values.shape) != tuple(expected_shape):
        height, width = values.shape
        expected_height, expected_width = expected_shape
        raise FlatLandsDataError(
            path, f"depth is {width} x {height}, the image is {expected_width} x "
            f"{expected_height}"
        )
    depth = values.astype(np.float64)
    if depth_scale is not None:
        depth /= depth_scale
    depth = depth.astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    negative = depth < 0
    if negative.any():
        raise FlatLandsDataError(
            path, f"depth has {int(negative.sum())} negative values (min {depth.min():.3g})"
        )
    if not (depth > 0).any():
        raise FlatLandsDataError(path, "depth has no valid measurement (no finite value > 0)")
    return depth


def load_rgb(path: str | Path) -> np.ndarray:
    """Load an image as RGB.

    Returns:
        uint8 ``(H, W, 3)``; any Pillow-readable format, converted with ``convert("RGB")``.

    Raises:
        FlatLandsDataError: naming ``path``, when the file is missing or unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise FlatLandsDataError(path, "image file not found")
    try:
        with Image.open(path) as image:
            rgb = np.array(image.convert("RGB"), dtype=np.uint8)
    except OSError as error:
        raise FlatLandsDataError(path, f"cannot read the image ({error})") from error
    return rgb
