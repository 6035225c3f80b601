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

with ``res = 1 / 25.6 = 0.0390625`` m. Free cells (floor probability >= 0.5) are 254,
every other cell is occupied (0); ``negate 0``, ``occupied_thresh 0.65``,
``free_thresh 0.196`` (``map_saver``'s values).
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


def ros_map_origin() -> tuple[float, float, float]:
    """``(x, y, yaw)`` of the map image's lower-left pixel corner in the map frame
    (camera at the origin, x forward, y left), metres and radians."""
    camera_row, camera_col = CAMERA_CELL
    origin_x = -((GRID_SIZE - 1 - camera_row) + 0.5) * CELL_SIZE_M
    origin_y = -((GRID_SIZE - camera_col) - 0.5) * CELL_SIZE_M
    return origin_x, origin_y, 0.0


def ros_map_image(floor: np.ndarray) -> np.ndarray:
    """The ``map_server`` image of a canonical floor map.

    Args:
        floor: bool ``(256, 256)`` canonical floor map (row 0 = forward edge).

    Returns:
        uint8 ``(256, 256)``: 254 on floor, 0 elsewhere, rotated so that forward is the
        image's right (module doc).
    """
    floor = np.asarray(floor, dtype=bool)
    if floor.shape != (GRID_SIZE, GRID_SIZE):
        raise ValueError(f"floor map must be {GRID_SIZE} x {GRID_SIZE}, got {floor.shape}")
    levels = np.where(floor, FREE_VALUE, OCCUPIED_VALUE).astype(np.uint8)
    return np.ascontiguousarray(np.rot90(levels, k=-1))


def ros_map_yaml(image_name: str) -> str:
    """The map's YAML text, naming ``image_name`` (relative to the YAML file)."""
    origin_x, origin_y, yaw = ros_map_origin()
    return (
        f"image: {image_name}\n"
        f"resolution: {CELL_SIZE_M!r}\n"
        f"origin: [{origin_x!r}, {origin_y!r}, {yaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH!r}\n"
        f"free_thresh: {FREE_THRESH!r}\n"
        "mode: trinary\n"
    )


def write_ros_map(folder: str | Path, floor: np.ndarray, name: str = "completion"
                  ) -> tuple[Path, Path]:
    """Write ``folder/<name>.yaml`` and ``folder/<name>.pgm`` (8-bit binary PGM).

    Args:
        folder: an existing folder.
        floor: bool ``(256, 256)`` canonical floor map.
        name: file stem.

    Returns:
        ``(yaml_path, pgm_path)``.
    """
    folder = Path(folder)
    pgm_path = folder / f"{name}.pgm"
    yaml_path = folder / f"{name}.yaml"
    Image.fromarray(ros_map_image(floor)).save(pgm_path, format="PPM")
    yaml_path.write_text(ros_map_yaml(pgm_path.name), encoding="utf-8")
    return yaml_path, pgm_path
