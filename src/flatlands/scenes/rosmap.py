"""ROS occupancy maps (``map_server`` format) as BEV scenes.

A map is a YAML file naming an image (PNG/PGM/..., relative to the YAML) and::

    resolution: 0.05            # metres per pixel (required)
    origin: [x, y, yaw]         # pose of the lower-left corner of the lower-left pixel
    negate: 0                   # 1: white is occupied
    occupied_thresh: 0.65       # p > this -> occupied
    free_thresh: 0.196          # p < this -> free
    mode: trinary               # optional: trinary (default), scale or raw

Each pixel's value ``v`` is the mean of its colour channels (alpha excluded, as
``map_server`` does) and its occupancy probability is ``p = (255 - v) / 255``, or
``p = v / 255`` when ``negate``. Classes, as in ``map_server``'s trinary mode:

- ``p > occupied_thresh``: occupied -> valid, non-floor, full-height obstacle (1.25 m);
- ``p < free_thresh``: free -> floor;
- otherwise unknown -> invalid (outside the mapped extent).

Modes: ``scale`` classifies free and occupied identically; its graded in-between
occupancies (and transparent pixels) cannot be represented by a binary floor map and
are treated as unknown. ``raw`` takes ``v`` (after ``negate``) as an occupancy percentage,
``p = v / 100`` for ``v <= 100``, and ``v > 100`` (``map_server``'s -1) as unknown.

World frame: the ROS one, which is the :class:`BEVScene` frame: x along the image
columns, y up along the image rows from the bottom; image row 0 is the map's top edge
and becomes raster row 0, and ``origin`` (x, y) is the raster's bottom-left corner. A
non-zero ``yaw`` (a map rotated in its world) is rejected: resampling a rotated raster
would blur its walls, and ``map_server`` users almost always save maps with yaw 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

MODES: tuple[str, ...] = ("trinary", "scale", "raw")


@dataclass
class RosMapConfig:
    """How ROS occupancy maps become scenes.

    Attributes:
        source: source name recorded in the scene metadata (e.g. ``KTH``).
        obstacle_height_m: height given to every occupied cell (2D maps have no heights;
            the default is the full 1.25 m robot ceiling).
        default_occupied_thresh: used when the YAML has no ``occupied_thresh``
            (``map_saver``'s 0.65).
        default_free_thresh: used when the YAML has no ``free_thresh`` (0.196).
    """

    source: str = "rosmap"
    obstacle_height_m: float = ROBOT_CEILING_M
    default_occupied_thresh: float = 0.65
    default_free_thresh: float = 0.196


def _number(meta: dict[str, Any], key: str, where: Path, default: float | None = None
            ) -> float:
    value = meta.get(key, default)
    if value is None:
        raise FlatLandsDataError(where, f"map has no {key!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FlatLandsDataError(where, f"{key!r} must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise FlatLandsDataError(where, f"{key!r} must be finite, got {value!r}")
    return float(value)


def read_map_yaml(yaml_path: str | Path) -> dict[str, Any]:
    """Parse a ``map_server`` YAML file into a mapping (no checks on its fields).

    Raises:
        FlatLandsDataError: missing or unreadable file, invalid YAML, not a mapping.
    """
    path = Path(yaml_path)
    if not path.is_file():
        raise FlatLandsDataError(path, "map file not found")
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.MarkedYAMLError as error:  # one line: where and what, not the parser's dump
        mark = error.problem_mark
        where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
        raise FlatLandsDataError(path, f"not a readable YAML map file{where}: "
                                 f"{error.problem}") from error
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise FlatLandsDataError(path, f"not a readable YAML map file: {error}") from error
    if not isinstance(meta, dict):
        raise FlatLandsDataError(path, "map file is not a YAML mapping")
    return meta


def _grey_levels(image_path: Path, where: Path) -> tuple[np.ndarray, np.ndarray]:
    """The image's per-pixel channel mean ``v`` (float64 ``(H, W)`` in ``[0, 255]``) and
    its alpha (float64, 255 when the image has none)."""
    if not image_path.is_file():
        raise FlatLandsDataError(where, f"map image {image_path} not found")
    try:
        with Image.open(image_path) as image:
            image.load()
            mode = image.mode
            if mode == "P":
                image = image.convert("RGBA" if "transparency" in image.info else "RGB")
                mode = image.mode
            if mode == "1":
                image = image.convert("L")
                mode = "L"
            if mode not in ("L", "LA", "RGB", "RGBA"):
                # e.g. 16-bit PGM: map_server reads 8-bit levels only.
                raise FlatLandsDataError(where, f"map image mode {mode} is not supported "
                                                "(need 8-bit grey, grey+alpha, RGB or RGBA)")
            pixels = np.asarray(image, dtype=np.float64)
    except FlatLandsDataError:
        raise
    except (OSError, UnidentifiedImageError, ValueError) as error:
        raise FlatLandsDataError(where, f"map image {image_path} unreadable: {error}"
                                 ) from error
    if pixels.ndim == 2:
        return pixels, np.full(pixels.shape, 255.0)
    has_alpha = mode in ("LA", "RGBA")
    colour = pixels[..., :-1] if has_alpha else pixels
    alpha = pixels[..., -1] if has_alpha else np.full(pixels.shape[:2], 255.0)
    return colour.mean(axis=-1), alpha


def occupancy_classes(grey: np.ndarray, alpha: np.ndarray, *, negate: bool,
                      occupied_thresh: float, free_thresh: float, mode: str = "trinary"
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Free and occupied masks of a map image, as ``map_server`` classifies it.

    Args:
        grey: float ``(H, W)`` channel mean in ``[0, 255]``.
        alpha: float ``(H, W)`` alpha in ``[0, 255]`` (255 = opaque).
        negate, occupied_thresh, free_thresh, mode: the YAML fields (module doc).

    Returns:
        ``(free, occupied)`` bool ``(H, W)``; pixels in neither are unknown.
    """
    value = 255.0 - grey if negate else grey
    if mode == "raw":
        known = value <= 100.0
        p = value / 100.0
    else:
        known = np.ones(value.shape, dtype=bool)
        p = (255.0 - value) / 255.0
    if mode == "scale":
        known &= alpha >= 255.0  # map_server: a transparent pixel is unknown in scale mode
    free = known & (p < free_thresh)
    occupied = known & (p > occupied_thresh)
    return free, occupied


def load_rosmap_scene(yaml_path: str | Path, config: RosMapConfig | None = None) -> BEVScene:
    """Load one ``map_server`` map as a :class:`BEVScene` (see the module doc).

    Args:
        yaml_path: the map's YAML file.
        config: source name and obstacle height.

    Returns:
        The scene: ``(H, W)`` layers of the image, ``resolution_m`` from the YAML,
        ``origin_m = (origin[0], origin[1])``, ``scene_id`` the YAML file's stem.

    Raises:
        FlatLandsDataError: naming the YAML file and the rule: missing file, no
            ``image``/``resolution``/``origin``, non-positive resolution, non-zero yaw,
            thresholds outside ``[0, 1]`` or not ``free < occupied``, unknown mode,
            unreadable image, no free cell.
    """
    config = config or RosMapConfig()
    path = Path(yaml_path)
    meta = read_map_yaml(path)
    image_name = meta.get("image")
    if not isinstance(image_name, str) or not image_name.strip():
        raise FlatLandsDataError(path, "map has no 'image'")
    resolution = _number(meta, "resolution", path)
    if resolution <= 0:
        raise FlatLandsDataError(path, f"resolution {resolution} m/px is not positive")
    origin = meta.get("origin")
    if origin is None:
        raise FlatLandsDataError(path, "map has no 'origin'")
    if (not isinstance(origin, list | tuple) or len(origin) not in (2, 3)
            or not all(isinstance(o, int | float) and not isinstance(o, bool)
                       and math.isfinite(o) for o in origin)):
        raise FlatLandsDataError(path, f"origin must be [x, y, yaw] numbers, got {origin!r}")
    yaw = float(origin[2]) if len(origin) == 3 else 0.0
    if abs(yaw) > 1e-9:
        raise FlatLandsDataError(path, f"origin yaw {yaw} rad is not supported (only 0)")
    negate_raw = meta.get("negate", 0)
    if negate_raw not in (0, 1, True, False):
        raise FlatLandsDataError(path, f"negate must be 0 or 1, got {negate_raw!r}")
    negate = bool(negate_raw)
    occupied_thresh = _number(meta, "occupied_thresh", path, config.default_occupied_thresh)
    free_thresh = _number(meta, "free_thresh", path, config.default_free_thresh)
    if not (0.0 <= free_thresh <= 1.0 and 0.0 <= occupied_thresh <= 1.0):
        raise FlatLandsDataError(path, "thresholds must lie in [0, 1]: free_thresh "
                                       f"{free_thresh}, occupied_thresh {occupied_thresh}")
    if not free_thresh < occupied_thresh:
        raise FlatLandsDataError(path, "thresholds out of order: need free_thresh "
                                       f"({free_thresh}) < occupied_thresh ({occupied_thresh})")
    mode = str(meta.get("mode", "trinary")).lower()
    if mode not in MODES:
        raise FlatLandsDataError(path, f"unknown mode {mode!r} (expected one of {MODES})")
    if not 0.0 < config.obstacle_height_m <= ROBOT_CEILING_M:
        raise FlatLandsDataError(path, f"obstacle height {config.obstacle_height_m} m "
                                       f"outside (0, {ROBOT_CEILING_M}]")

    image_path = Path(image_name)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    grey, alpha = _grey_levels(image_path, path)
    free, occupied = occupancy_classes(grey, alpha, negate=negate,
                                       occupied_thresh=occupied_thresh,
                                       free_thresh=free_thresh, mode=mode)
    if not free.any():
        raise FlatLandsDataError(path, "empty floor: the map has no free cell")

    height = np.where(occupied, np.float32(config.obstacle_height_m), np.float32(0.0))
    scene = BEVScene(
        floor=free,
        height=height.astype(np.float32),
        valid=free | occupied,
        resolution_m=resolution,
        origin_m=(float(origin[0]), float(origin[1])),
        metadata=SceneMetadata(
            source=config.source,
            scene_id=path.stem,
            source_path=str(path),
            floor_height_m=0.0,
            axis_transform="identity",
            extra={"image": str(image_path), "mode": mode, "negate": negate,
                   "occupied_thresh": occupied_thresh, "free_thresh": free_thresh,
                   "image_size_px": [int(free.shape[1]), int(free.shape[0])]},
        ),
    )
    scene.check()
    return scene


def find_rosmaps(folder: str | Path) -> list[Path]:
    """Every ``*.yaml`` map under ``folder`` (recursively), sorted.

    A YAML file is listed when it is a mapping with an ``image`` key, and also when it
    cannot be parsed at all, so that a broken map is reported by
    :func:`load_rosmap_scene` rather than silently left out. Hidden files are skipped.

    Raises:
        FlatLandsDataError: ``folder`` is not a folder.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FlatLandsDataError(root, "not a folder")
    maps = []
    for path in sorted(root.rglob("*.yaml")):
        if any(part.startswith(".") for part in path.relative_to(root).parts):
            continue
        try:
            meta = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            maps.append(path)
            continue
        if isinstance(meta, dict) and "image" in meta:
            maps.append(path)
    return maps
