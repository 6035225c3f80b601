"""Writing a canonical floor map as a ROS ``map_server`` occupancy map (YAML + PGM).

Map frame (REP 103): the camera's floor position is the origin, x forward (the optical
axis on the floor), y left. ``map_server`` draws image column ``j`` along +x and image
row 0 at the top (largest y), so the canonical grid (forward = -row, right = +col) is
rotated 90 deg clockwise: forward points to the image's right and left to its top::

    image[i, j] = canonical[255 - j, i]        (np.rot90(canonical, k=-1))

Canonical cell ``(row, col)`` is image pixel ``(i, j) = (col, 255 - row)``. The camera
cell ``(192, 128)`` is pixel ``(128, 63)``; its centre must be the map origin, so with
``map_server``'s rule (pixel ``(i, j)`` has centre ``x = origin_x + (j + 0.5) res``,
``y = origin_y + (H - i - 0.5) res``)::

    origin_x = -(255 - 192 + 0.5) res = -63.5 res  = -2.48046875 m
    origin_y = -(256 - 128 - 0.5) res = -127.5 res = -4.98046875 m,  yaw 0

with ``res = 1 / 25.6 = 0.0390625`` m.

Two maps, both from the floor probability P of every cell:

- ``<name>.pgm`` + ``.yaml``, ``mode: trinary`` (``map_saver``'s levels and thresholds):
  an observed cell is free (254) on F_obs and occupied (0) elsewhere; a completed cell (in
  U) is free where P >= the free threshold and, for K > 1, every sample says floor,
  occupied where P <= the occupied threshold, unknown (205) otherwise; cells outside V are
  unknown (:func:`trinary_levels`);
- ``<name>_scale.png`` + ``.yaml``, ``mode: scale``: grey level ``round(255 P)`` (white =
  free, so map_server's occupancy ``(255 - grey) / 255`` is ``1 - P``), thresholds 0 and 1 so
  that Nav2 passes ``round(100 (1 - P))`` through; alpha 0 marks the unknown cells (outside
  V), the only way the scale mode has to say unknown.

:func:`occupancy_grid` gives the same as nav_msgs/OccupancyGrid values (``-1`` unknown,
``0..100``, rows from the map's bottom) with its info.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from flatlands.grid import CAMERA_CELL, CELL_SIZE_M, GRID_SIZE

FREE_VALUE: int = 254
"""PGM level of a free (floor) cell, as ``map_saver`` writes it."""

OCCUPIED_VALUE: int = 0
"""PGM level of an occupied (non-floor) cell."""

OCCUPIED_THRESH: float = 0.65
FREE_THRESH: float = 0.196

UNKNOWN_VALUE: int = 205
"""PGM level of an unknown cell in the trinary map (``map_saver``'s)."""

DEFAULT_FREE_THRESHOLD: float = 0.8
"""A completed cell is free from this floor probability on (and, K > 1, with every sample
saying floor)."""

DEFAULT_OCCUPIED_THRESHOLD: float = 0.2
"""A completed cell is occupied up to this floor probability."""


def ros_map_origin() -> tuple[float, float, float]:
    """``(x, y, yaw)`` of the map image's lower-left pixel corner in the map frame
    (camera at the origin, x forward, y left), metres and radians."""
    camera_row, camera_col = CAMERA_CELL
    origin_x = -((GRID_SIZE - 1 - camera_row) + 0.5) * CELL_SIZE_M
    origin_y = -((GRID_SIZE - camera_col) - 0.5) * CELL_SIZE_M
    return origin_x, origin_y, 0.0


def trinary_levels(observed_floor: np.ndarray, unobserved: np.ndarray, valid: np.ndarray,
                   probability: np.ndarray, samples_agree: np.ndarray | None = None,
                   free_threshold: float = DEFAULT_FREE_THRESHOLD,
                   occupied_threshold: float = DEFAULT_OCCUPIED_THRESHOLD) -> np.ndarray:
    """uint8 ``(256, 256)`` canonical trinary levels (module doc).

    Args:
        observed_floor, unobserved, valid: F_obs, U, V, bool ``(256, 256)``.
        probability: float P(floor) ``(256, 256)``.
        samples_agree: bool ``(256, 256)``, every sample says floor (None: no condition).
        free_threshold, occupied_threshold: ``0 <= occupied < free <= 1``.
    """
    if not 0.0 <= occupied_threshold < free_threshold <= 1.0:
        raise ValueError(f"need 0 <= occupied threshold < free threshold <= 1, got "
                         f"{occupied_threshold} and {free_threshold}")
    observed_floor, unobserved, valid = (np.asarray(m, dtype=bool) for m in
                                         (observed_floor, unobserved, valid))
    probability = np.asarray(probability, dtype=np.float64)
    free = probability >= free_threshold
    if samples_agree is not None:
        free &= np.asarray(samples_agree, dtype=bool)
    levels = np.full(probability.shape, UNKNOWN_VALUE, dtype=np.uint8)
    levels[unobserved & free] = FREE_VALUE
    levels[unobserved & (probability <= occupied_threshold)] = OCCUPIED_VALUE
    observed = valid & ~unobserved
    levels[observed] = np.where(observed_floor[observed], FREE_VALUE, OCCUPIED_VALUE)
    levels[~valid] = UNKNOWN_VALUE
    return levels


def ros_map_image(levels: np.ndarray) -> np.ndarray:
    """The ``map_server`` image of a canonical map.

    Args:
        levels: bool ``(256, 256)`` floor map (254 on floor, 0 elsewhere) or uint8 levels,
            canonical (row 0 = forward edge).

    Returns:
        uint8 ``(256, 256)``, rotated so that forward is the image's right (module doc).
    """
    levels = np.asarray(levels)
    if levels.shape != (GRID_SIZE, GRID_SIZE):
        raise ValueError(f"map must be {GRID_SIZE} x {GRID_SIZE}, got {levels.shape}")
    if levels.dtype == np.bool_:
        levels = np.where(levels, FREE_VALUE, OCCUPIED_VALUE)
    return np.ascontiguousarray(np.rot90(levels.astype(np.uint8), k=-1))


def ros_map_yaml(image_name: str, mode: str = "trinary", free_thresh: float = FREE_THRESH,
                 occupied_thresh: float = OCCUPIED_THRESH) -> str:
    """The map's YAML text, naming ``image_name`` (relative to the YAML file)."""
    origin_x, origin_y, yaw = ros_map_origin()
    return (
        f"image: {image_name}\n"
        f"resolution: {CELL_SIZE_M!r}\n"
        f"origin: [{origin_x!r}, {origin_y!r}, {yaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {occupied_thresh!r}\n"
        f"free_thresh: {free_thresh!r}\n"
        f"mode: {mode}\n"
    )


def occupancy_grid(probability: np.ndarray, known: np.ndarray) -> dict[str, np.ndarray]:
    """nav_msgs/OccupancyGrid of a canonical floor probability: ``data`` int8 ``(H, W)``
    (row 0 = the map's bottom, as the message's row-major data), ``round(100 (1 - P))`` on
    ``known`` cells and -1 elsewhere, and the info (``resolution``, ``width``, ``height``,
    ``origin`` as ``x, y, z, qx, qy, qz, qw``)."""
    occupancy = np.where(np.asarray(known, dtype=bool),
                         np.round(100 * (1 - np.asarray(probability, dtype=np.float64))), -1)
    image = ros_map_image(occupancy.astype(np.int16).astype(np.uint8)).view(np.int8)
    origin_x, origin_y, _ = ros_map_origin()
    return {"data": np.ascontiguousarray(image[::-1]),
            "resolution": np.float64(CELL_SIZE_M), "width": np.int64(GRID_SIZE),
            "height": np.int64(GRID_SIZE),
            "origin": np.array([origin_x, origin_y, 0.0, 0.0, 0.0, 0.0, 1.0])}


def write_ros_map(folder: str | Path, floor: np.ndarray, name: str = "completion",
                  probability: np.ndarray | None = None, known: np.ndarray | None = None
                  ) -> tuple[Path, Path]:
    """Write ``folder/<name>.yaml`` and ``folder/<name>.pgm`` (8-bit binary PGM, trinary),
    and with ``probability`` also ``<name>_scale.png`` + ``.yaml`` and
    ``occupancy_grid.npz`` (module doc).

    Args:
        folder: an existing folder.
        floor: bool ``(256, 256)`` floor map, or uint8 trinary levels
            (:func:`trinary_levels`).
        name: file stem.
        probability: float ``(256, 256)`` P(floor), canonical.
        known: bool ``(256, 256)``, the cells with a probability (default: all).

    Returns:
        ``(yaml_path, pgm_path)`` of the trinary map.
    """
    folder = Path(folder)
    pgm_path = folder / f"{name}.pgm"
    yaml_path = folder / f"{name}.yaml"
    Image.fromarray(ros_map_image(floor)).save(pgm_path, format="PPM")
    yaml_path.write_text(ros_map_yaml(pgm_path.name), encoding="utf-8")
    if probability is not None:
        known = np.ones(np.shape(probability), dtype=bool) if known is None else known
        grey = np.round(255 * np.clip(probability, 0.0, 1.0)).astype(np.uint8)
        alpha = np.where(known, 255, 0).astype(np.uint8)
        pixels = np.stack([ros_map_image(grey), ros_map_image(alpha)], axis=-1)
        scale_path = folder / f"{name}_scale.png"
        Image.fromarray(pixels, mode="LA").save(scale_path)
        (folder / f"{name}_scale.yaml").write_text(
            ros_map_yaml(scale_path.name, mode="scale", free_thresh=0.0, occupied_thresh=1.0),
            encoding="utf-8")
        np.savez(folder / "occupancy_grid.npz", **occupancy_grid(probability, known))
    return yaml_path, pgm_path
