"""Axis transforms that bring a 3D source's frame into the BEV scene's world frame.

The world frame (see :mod:`flatlands.scenes.scene`) is right-handed and z-up: ``x`` to the
right and ``y`` up in the plan view, ``z`` up from the floor. Every transform here is a
proper rotation (determinant +1), so a right-handed source stays right-handed and the
plan view is never mirrored:

- ``identity``: ``(x, y, z) -> (x, y, z)``, for sources that are already z-up
  (ScanNet, 3RScan, Matterport3D, ARKitScenes meshes).
- ``swap_yz``: ``(x, y, z) -> (x, -z, y)``, a +90 deg rotation about ``x``, for y-up
  sources (glTF / OpenGL / many OBJ exporters, where ``-z`` points forward). The source's
  up axis ``y`` becomes world ``z``; its forward axis ``-z`` becomes world ``+y``.
- ``flip_z``: ``(x, y, z) -> (x, -y, -z)``, a 180 deg rotation about ``x``, for z-down
  sources (upside-down scans, x-forward/y-right/z-down robot frames). Negating ``z``
  alone would mirror the plan view, so ``y`` is negated with it.
"""

from __future__ import annotations

import numpy as np

AXIS_TRANSFORMS: dict[str, np.ndarray] = {
    "identity": np.eye(3),
    "swap_yz": np.array([[1.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0],
                         [0.0, 1.0, 0.0]]),
    "flip_z": np.array([[1.0, 0.0, 0.0],
                        [0.0, -1.0, 0.0],
                        [0.0, 0.0, -1.0]]),
}
"""Name -> 3 x 3 rotation matrix ``R`` with ``world = R @ source`` (column vectors)."""


def axis_transform_matrix(name: str) -> np.ndarray:
    """Return the 3 x 3 float64 rotation of transform ``name`` (a copy).

    Raises:
        ValueError: for a name not in :data:`AXIS_TRANSFORMS`.
    """
    if name not in AXIS_TRANSFORMS:
        raise ValueError(f"unknown axis_transform {name!r}; "
                         f"choose one of {sorted(AXIS_TRANSFORMS)}")
    return AXIS_TRANSFORMS[name].copy()


def apply_axis_transform(points: np.ndarray, name: str) -> np.ndarray:
    """Map source points into the z-up world frame.

    Args:
        points: ``(..., 3)`` coordinates in the source frame, metres.
        name: one of :data:`AXIS_TRANSFORMS`.

    Returns:
        ``(..., 3)`` float64 world coordinates, metres.
    """
    rotation = axis_transform_matrix(name)
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 3:
        raise ValueError(f"points must have a last axis of 3, got shape {points.shape}")
    if name == "identity":
        return points.copy()
    return points @ rotation.T


def invert_axis_transform(points: np.ndarray, name: str) -> np.ndarray:
    """Map world points back into the source frame (inverse of :func:`apply_axis_transform`).

    Args:
        points: ``(..., 3)`` world coordinates, metres.
        name: one of :data:`AXIS_TRANSFORMS`.

    Returns:
        ``(..., 3)`` float64 source coordinates, metres.
    """
    rotation = axis_transform_matrix(name)
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 3:
        raise ValueError(f"points must have a last axis of 3, got shape {points.shape}")
    return points @ rotation  # R is orthogonal: R^-1 = R^T, and (R^T p)^T = p^T R
