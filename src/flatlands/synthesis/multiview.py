"""Multi-view evidence: what a robot saw from where it stood before, in this view's frame.

A robot's map holds several frames (``flatlands fuse``), so a model that completes a fused
window meets an observed footprint O made of several wedges. Training data of that shape
comes from :func:`earlier_poses` (positions behind the camera along its heading, as a robot
driving forward passed them, each turned a little) and :func:`extra_observed`: each extra
camera's viewshed on its own egocentric canvas, looked up at the centres of this
observation's canvas cells (nearest cell) and united with this view's. The SPEC pooling
then makes the canonical O from the union, exactly as for one view.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.camera import CameraPose
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.visibility import viewshed


def earlier_poses(scene: BEVScene, pose: CameraPose, count: int, rng: np.random.Generator,
                  distance_m: tuple[float, float] = (0.5, 2.0), turn_deg: float = 30.0,
                  tries: int = 20) -> list[CameraPose]:
    """Up to ``count`` poses the robot may have passed on its way to ``pose``.

    Each is ``distance ~ U(distance_m)`` metres behind the camera along a direction within
    ``turn_deg`` of its heading, heading within ``turn_deg`` of it, on a scene floor cell;
    a draw off the floor is redrawn, at most ``tries`` times per pose.

    Returns:
        the poses found (fewer than ``count`` where the floor behind the camera is small).
    """
    found: list[CameraPose] = []
    for _ in range(count):
        for _ in range(tries):
            distance = rng.uniform(*distance_m)
            back = math.radians(pose.heading_deg + rng.uniform(-turn_deg, turn_deg))
            x = pose.x_m - distance * math.cos(back)
            y = pose.y_m - distance * math.sin(back)
            floor, _, _ = scene.lookup(np.array([x]), np.array([y]))
            if floor[0]:
                found.append(CameraPose(x, y, pose.heading_deg + rng.uniform(-turn_deg,
                                                                             turn_deg)))
                break
    return found


def canvas_world(pose: CameraPose, config: SynthesisConfig) -> tuple[np.ndarray, np.ndarray]:
    """World ``(x, y)`` metres of the centres of ``pose``'s egocentric canvas cells, float64
    ``(n, n)`` each (the frame of :func:`flatlands.synthesis.observe.egocentric_layers`)."""
    n, cell = config.canvas_size, config.canvas_cell_m
    cam_row, cam_col = config.canvas_camera_rc
    theta = math.radians(pose.heading_deg)
    forward = ((cam_row - 0.5 - np.arange(n)) * cell)[:, None]
    right = ((np.arange(n) + 0.5 - cam_col) * cell)[None, :]
    x = pose.x_m + forward * math.cos(theta) + right * math.sin(theta)
    y = pose.y_m + forward * math.sin(theta) - right * math.cos(theta)
    return x, y


def world_to_canvas(x: np.ndarray, y: np.ndarray, pose: CameraPose, config: SynthesisConfig
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Integer canvas ``(row, col)`` of ``pose``'s cells holding the world points (the
    inverse of :func:`canvas_world`); may lie outside ``[0, n)``."""
    cell = config.canvas_cell_m
    cam_row, cam_col = config.canvas_camera_rc
    theta = math.radians(pose.heading_deg)
    dx, dy = x - pose.x_m, y - pose.y_m
    forward = dx * math.cos(theta) + dy * math.sin(theta)
    right = dx * math.sin(theta) - dy * math.cos(theta)
    return (np.floor(cam_row - forward / cell).astype(np.int64),
            np.floor(cam_col + right / cell).astype(np.int64))


def extra_observed(scene: BEVScene, pose: CameraPose, extra: Sequence[CameraPose],
                   config: SynthesisConfig) -> np.ndarray:
    """The cells of ``pose``'s canvas that a camera at any of ``extra`` sees: bool
    ``(n, n)`` (each extra viewshed on its own canvas, looked up at this canvas's cell
    centres)."""
    from flatlands.synthesis.observe import egocentric_layers  # observe imports this module

    n = config.canvas_size
    seen = np.zeros((n, n), dtype=bool)
    if not extra:
        return seen
    x, y = canvas_world(pose, config)
    for other in extra:
        _, height, valid = egocentric_layers(scene, other, config)
        observed = viewshed(height, valid, config.canvas_cell_m, config.canvas_camera_rc,
                            config.camera)
        row, col = world_to_canvas(x, y, other, config)
        inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
        seen[inside] |= observed[row[inside], col[inside]]
    return seen


__all__ = ["canvas_world", "earlier_poses", "extra_observed", "world_to_canvas"]
