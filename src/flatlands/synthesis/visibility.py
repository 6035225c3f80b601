"""Visibility (SPEC §3): the observed footprint O of a camera on an egocentric canvas.

The canvas is a raster of square cells of side ``cell_size_m``; ``[row, col]`` with row
0 at the top, the camera looking towards row 0 ("forward" = -row, "right" = +col), cell
centres at ``(i + 0.5, j + 0.5)`` in cell units. A cell c is observed iff

1. it is valid;
2. the point at height ``z(c)`` above its centre lies inside the pinhole frustum (the
   horizontal FOV wedge and the vertical FOV, pitch included; at pitch 0 the floor
   closer than ``h / tan(vfov / 2)`` = 1.667 m is below the image);
3. along the ray from the camera, its elevation angle ``(z(c) - h) / D(c)`` is strictly
   greater than that of every cell before it (``h`` = optical centre height, ``D``
   horizontal distance to the cell centre). Invalid cells never occlude; floor never
   occludes anything (its elevation angle only rises along a ray).

:func:`viewshed` is a polar sweep, linear in the number of canvas cells. A fan of rays
at a constant angular step (neighbouring rays at most ``arc_spacing`` cells apart at
the farthest cell) leaves the camera over the azimuths the frustum spans; each ray lists
the cells it crosses, in order, by exact grid traversal (Amanatides & Woo), so no cell a
ray touches is skipped, however short the crossing. A crossed cell occludes with its
steepest elevation angle along the ray, ``(z - h) / t_exit`` at the distance where the
ray leaves it. A running maximum along every ray (one numpy operation per traversal
step, across all rays at once) gives the horizon; a cell is compared with the horizon
of its nearest ray just before that ray enters it. With ``arc_spacing <= 1`` the nearest
ray passes within half a cell of the cell centre, so it always crosses the cell.

The traversal depends only on the canvas geometry and the camera, so it is computed
once and cached; per call the work is one gather over the traversed cells, the running
maximum, and one gather per candidate cell. Rays are dropped from the sweep once a
full-height wall closes them, so indoors most cells behind walls are never read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flatlands.scenes.scene import ROBOT_CEILING_M
from flatlands.synthesis.config import CameraConfig

DEFAULT_ARC_SPACING: float = 1.0
"""Largest gap between neighbouring rays at the farthest candidate cell, in cells."""

_MIN_DISTANCE_CELLS: float = 1e-9


@dataclass(frozen=True)
class SweepGeometry:
    """The cached traversal of :func:`viewshed` for one canvas and camera.

    ``J`` rays at a constant angular step; ray ``j`` crosses cells ``crossed[:, j]`` in
    order (``L`` = the longest traversal; shorter ones are padded). The angular step is
    constant, not growing toward the camera, because a near occluder's shadow edge is only
    as sharp as the directions of the rays that graze it.

    Attributes:
        shape: canvas ``(H, W)``.
        crossed: int32 ``(L, J)``: flat canvas index of the ``l``-th cell ray ``j``
            crosses; ``H * W`` (never occludes) after the ray has left the canvas or the
            farthest candidate cell.
        inv_exit_distance: float32 ``(L, J)``: 1 / (horizontal distance at which the ray
            leaves that cell), 1/m.
        region: int32 ``(N,)``: flat indices of the cells the frustum can contain (some
            height in ``[0, 1.25]`` m inside it).
        region_prior: int32 ``(N,)``: flat index ``l * J + j`` of the crossing just before
            each region cell on its nearest ray, ``L * J`` when there is none.
        region_inv_distance: float32 ``(N,)``: 1 / (distance to the cell centre), 1/m.
        region_z_low, region_z_high: float32 ``(N,)``: the heights above the cell
            (metres) whose point lies inside the frustum.
    """

    shape: tuple[int, int]
    crossed: np.ndarray
    inv_exit_distance: np.ndarray
    region: np.ndarray
    region_prior: np.ndarray
    region_inv_distance: np.ndarray
    region_z_low: np.ndarray
    region_z_high: np.ndarray


def frustum_height_interval(forward_m: np.ndarray, right_m: np.ndarray,
                            camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Heights above the floor whose point lies inside the camera frustum.

    The point at horizontal offset ``(forward, right)`` from the camera and height ``z``
    is inside iff in camera coordinates (depth ``zc = f cos p + u sin p``, image-up
    ``yc = -f sin p + u cos p``, right ``xc = r``, with ``u = z - h`` and pitch ``p``)
    ``zc > 0``, ``|xc| <= zc tan(hfov/2)`` and ``|yc| <= zc tan(vfov/2)``. Each is linear
    in ``z``, so the set is an interval.

    Args:
        forward_m, right_m: float arrays of one shape, metres.

    Returns:
        ``(z_low, z_high)`` float64 arrays of that shape; empty where ``z_low > z_high``.
    """
    pitch = math.radians(camera.pitch_deg)
    cos_p, sin_p = math.cos(pitch), math.sin(pitch)
    th, tv = camera.tan_half_hfov, camera.tan_half_vfov
    f = np.asarray(forward_m, dtype=np.float64)
    r = np.asarray(right_m, dtype=np.float64)
    # constraints a * u + b >= 0 (u = z - h)
    constraints = (
        (th * sin_p, th * f * cos_p - r),
        (th * sin_p, th * f * cos_p + r),
        (tv * sin_p - cos_p, tv * f * cos_p + f * sin_p),
        (tv * sin_p + cos_p, tv * f * cos_p - f * sin_p),
        (sin_p, f * cos_p - 1e-12),  # zc > 0
    )
    low = np.full(f.shape, -np.inf)
    high = np.full(f.shape, np.inf)
    for a, b in constraints:
        b = np.broadcast_to(b, f.shape)
        if a > 0:
            low = np.maximum(low, -b / a)
        elif a < 0:
            high = np.minimum(high, -b / a)
        else:
            infeasible = b < 0
            low = np.where(infeasible, np.inf, low)
            high = np.where(infeasible, -np.inf, high)
    return low + camera.height_m, high + camera.height_m


def _traverse(cam_row: float, cam_col: float, azimuths: np.ndarray, shape: tuple[int, int],
              reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells crossed by rays from ``(cam_row, cam_col)`` (Amanatides & Woo), all rays at once.

    Returns:
        ``(crossed, exit_distance)``: int64 and float64 ``(L, J)``; flat cell index (``H * W``
        once a ray has left the canvas or passed ``reach``) and the distance in cells at
        which the ray leaves the cell (``inf`` for padding).
    """
    rows, cols = shape
    size = rows * cols
    d_row, d_col = -np.cos(azimuths), np.sin(azimuths)
    # the first cell is the one the ray is in just after leaving the camera (which matters
    # when the camera sits on a cell edge or corner, as on the synthesis canvas)
    row = np.floor(cam_row + 1e-9 * np.sign(d_row)).astype(np.int64)
    col = np.floor(cam_col + 1e-9 * np.sign(d_col)).astype(np.int64)
    step_row = np.where(d_row > 0, 1, -1)
    step_col = np.where(d_col > 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        next_row = np.where(d_row > 0, (row + 1 - cam_row) / d_row,
                            np.where(d_row < 0, (row - cam_row) / d_row, np.inf))
        next_col = np.where(d_col > 0, (col + 1 - cam_col) / d_col,
                            np.where(d_col < 0, (col - cam_col) / d_col, np.inf))
        delta_row = np.where(d_row != 0, 1.0 / np.abs(d_row), np.inf)
        delta_col = np.where(d_col != 0, 1.0 / np.abs(d_col), np.inf)
    alive = np.ones(azimuths.shape, dtype=bool)
    crossed, exits = [], []
    while alive.any():
        alive &= (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        by_row = next_row < next_col
        leave = np.where(by_row, next_row, next_col)
        crossed.append(np.where(alive, row * cols + col, size))
        exits.append(np.where(alive, leave, np.inf))
        alive &= leave < reach
        row = np.where(by_row, row + step_row, row)
        next_row = np.where(by_row, next_row + delta_row, next_row)
        col = np.where(by_row, col, col + step_col)
        next_col = np.where(by_row, next_col, next_col + delta_col)
    return np.array(crossed[:-1] or crossed), np.array(exits[:-1] or exits)


@lru_cache(maxsize=4)
def sweep_geometry(shape: tuple[int, int], cell_size_m: float,
                   camera_rc: tuple[float, float], camera: CameraConfig,
                   arc_spacing: float = DEFAULT_ARC_SPACING) -> SweepGeometry:
    """Build (and cache) the ray traversal of :func:`viewshed`.

    Args:
        shape: canvas ``(H, W)``.
        cell_size_m: canvas cell side, metres.
        camera_rc: camera's continuous ``(row, col)`` in cell units.
        camera: the camera.
        arc_spacing: largest ray gap at the farthest region cell, cells (<= 1 keeps every
            cell on its nearest ray).
    """
    rows, cols = shape
    cam_row, cam_col = camera_rc
    size = rows * cols
    centre_row = np.arange(rows, dtype=np.float64)[:, None] + 0.5
    centre_col = np.arange(cols, dtype=np.float64)[None, :] + 0.5
    forward = np.broadcast_to((cam_row - centre_row) * cell_size_m, shape)
    right = np.broadcast_to((centre_col - cam_col) * cell_size_m, shape)
    z_low, z_high = frustum_height_interval(forward, right, camera)
    possible = (np.maximum(z_low, 0.0) <= np.minimum(z_high, ROBOT_CEILING_M))
    region = np.flatnonzero(possible)
    forward_c = forward.ravel()[region]
    right_c = right.ravel()[region]
    distance_c = np.hypot(forward_c, right_c) / cell_size_m  # cells
    azimuth_c = np.arctan2(right_c, forward_c)               # 0 = forward, + = right

    if len(region):
        reach = float(distance_c.max()) + 1.0
        azimuth_low, azimuth_high = float(azimuth_c.min()), float(azimuth_c.max())
    else:
        reach, azimuth_low, azimuth_high = 1.0, 0.0, 0.0
    angle_step = arc_spacing / reach
    n_rays = math.ceil((azimuth_high - azimuth_low) / angle_step) + 1
    azimuths = azimuth_low + angle_step * np.arange(n_rays)
    crossed, exit_distance = _traverse(cam_row, cam_col, azimuths, shape, reach)
    n_steps = crossed.shape[0]

    # where each region cell sits on its nearest ray: look (ray, cell) up among the
    # crossings; a cell the ray misses (only if arc_spacing > 1) takes the last crossing
    # that ends before its centre's distance
    ray_c = np.clip(np.rint((azimuth_c - azimuth_low) / angle_step), 0, n_rays - 1
                    ).astype(np.int64)
    keys = (np.arange(n_rays)[None, :] * (size + 1) + crossed).ravel()
    order = np.argsort(keys, kind="stable")
    wanted = ray_c * (size + 1) + region
    found = np.minimum(np.searchsorted(keys, wanted, sorter=order), keys.size - 1)
    hit = keys[order[found]] == wanted
    step_c = np.where(hit, order[found] // n_rays, 0)
    if not hit.all():
        ends = np.where(np.isfinite(exit_distance), exit_distance, reach + 1.0)
        ray_major = (np.arange(n_rays)[:, None] * (reach + 2.0) + ends.T).ravel()
        miss = ~hit
        position = np.searchsorted(ray_major, ray_c[miss] * (reach + 2.0) + distance_c[miss],
                                   side="right")
        step_c[miss] = position - ray_c[miss] * n_steps       # first crossing beyond it
    region_prior = np.where(step_c >= 1, (step_c - 1) * n_rays + ray_c, n_steps * n_rays)

    inv_distance_c = 1.0 / (np.maximum(distance_c, _MIN_DISTANCE_CELLS) * cell_size_m)
    with np.errstate(divide="ignore"):
        inv_exit = 1.0 / (np.maximum(exit_distance, _MIN_DISTANCE_CELLS) * cell_size_m)
    return SweepGeometry(
        shape=(rows, cols),
        crossed=crossed.astype(np.int32),
        inv_exit_distance=inv_exit.astype(np.float32),
        region=region.astype(np.int32),
        region_prior=region_prior.astype(np.int32),
        region_inv_distance=inv_distance_c.astype(np.float32),
        region_z_low=z_low.ravel()[region].astype(np.float32),
        region_z_high=z_high.ravel()[region].astype(np.float32),
    )


_BLOCK_STEPS: int = 32
"""Traversal steps processed between two compactions of the rays still open."""


def _horizon(geometry: SweepGeometry, occluder: np.ndarray, camera_height_m: float
             ) -> np.ndarray:
    """Running maximum of occluder elevation angles along every ray.

    Rays are processed ``_BLOCK_STEPS`` traversal steps at a time. When the camera is at
    or above the robot ceiling (the default: both 1.25 m) no cell has a positive elevation
    angle, so after each block a ray whose horizon reached 0 (it crossed a full-height
    obstacle) hides everything farther and is dropped: indoors most of the traversal
    behind walls is never read. Dropped rays keep horizon 0, which hides every later cell
    exactly as the full computation would.

    Args:
        geometry: the traversal.
        occluder: float32 ``(H * W + 1,)`` obstacle height of every cell, 0 where invalid
            and in the last (padding) entry.
        camera_height_m: optical centre height.

    Returns:
        float32 ``(L * J + 1,)``: the horizon after each crossing, ``-inf`` last.
    """
    n_steps, n_rays = geometry.crossed.shape
    horizon_flat = np.zeros(n_steps * n_rays + 1, dtype=np.float32)
    horizon_flat[-1] = -np.inf                                # "nothing before"
    horizon = horizon_flat[:-1].reshape(n_steps, n_rays)
    can_close = camera_height_m >= ROBOT_CEILING_M           # no top above the camera
    open_rays = np.arange(n_rays)
    before = np.full(n_rays, -np.inf, dtype=np.float32)
    for start in range(0, n_steps, _BLOCK_STEPS):
        stop = min(n_steps, start + _BLOCK_STEPS)
        every = len(open_rays) == n_rays
        crossed = geometry.crossed[start:stop] if every else \
            geometry.crossed[start:stop, open_rays]
        inv_exit = geometry.inv_exit_distance[start:stop] if every else \
            geometry.inv_exit_distance[start:stop, open_rays]
        elevation = occluder.take(crossed)
        elevation -= np.float32(camera_height_m)
        elevation *= inv_exit
        block = np.empty_like(elevation)
        np.maximum(before, elevation[0], out=block[0])
        for k in range(1, stop - start):  # one vector op per step, across all open rays
            np.maximum(block[k - 1], elevation[k], out=block[k])
        if every:
            horizon[start:stop] = block
        else:
            horizon[start:stop, open_rays] = block
        if not can_close:
            before = block[-1]
            continue
        still_open = block[-1] < 0
        open_rays, before = open_rays[still_open], block[-1][still_open]
        if len(open_rays) == 0:
            break
    return horizon_flat


def viewshed(height: np.ndarray, valid: np.ndarray, cell_size_m: float,
             camera_rc: tuple[float, float], camera: CameraConfig, *,
             arc_spacing: float = DEFAULT_ARC_SPACING) -> np.ndarray:
    """Observed footprint O of the camera on an egocentric canvas (see the module doc).

    Args:
        height: float ``(H, W)`` obstacle height above the floor, metres, in ``[0, 1.25]``
            (0 on floor).
        valid: bool ``(H, W)`` cells with a label; invalid cells are never observed and
            never occlude.
        cell_size_m: canvas cell side, metres.
        camera_rc: camera's continuous ``(row, col)`` on the canvas, in cells (cell
            centres at ``i + 0.5``); the camera looks towards row 0.
        camera: the camera (optical centre height, FOV, image size, pitch).
        arc_spacing: ray gap at the farthest candidate cell (see :func:`sweep_geometry`).

    Returns:
        bool ``(H, W)``: True where the camera sees the cell.

    Raises:
        ValueError: mismatched shapes, or heights outside ``[0, 1.25]`` m.
    """
    height = np.asarray(height)
    valid = np.asarray(valid, dtype=bool)
    if height.ndim != 2 or height.shape != valid.shape:
        raise ValueError(f"height {height.shape} and valid {valid.shape} must be one 2-D shape")
    height = height.astype(np.float32, copy=False)
    if height.size and (height.min() < 0 or height.max() > ROBOT_CEILING_M):
        raise ValueError("obstacle heights must lie in [0, 1.25] m")
    geometry = sweep_geometry(height.shape, float(cell_size_m),
                              (float(camera_rc[0]), float(camera_rc[1])), camera,
                              float(arc_spacing))
    occluder = np.zeros(height.size + 1, dtype=np.float32)   # last entry: no cell
    np.multiply(height.ravel(), valid.ravel(), out=occluder[:-1])

    horizon_flat = _horizon(geometry, occluder, camera.height_m)

    z = height.ravel().take(geometry.region)
    seen = valid.ravel().take(geometry.region)
    seen &= z >= geometry.region_z_low
    seen &= z <= geometry.region_z_high
    own_elevation = (z - np.float32(camera.height_m)) * geometry.region_inv_distance
    seen &= own_elevation > horizon_flat.take(geometry.region_prior)
    observed = np.zeros(height.size, dtype=bool)
    observed[geometry.region] = seen
    return observed.reshape(height.shape)


__all__ = ["SweepGeometry", "frustum_height_interval", "sweep_geometry", "viewshed"]
