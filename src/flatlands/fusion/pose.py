"""From a camera's 3D pose to its place on the fused map.

The fused map lives in the floor frame of the first accepted frame
(:class:`~flatlands.frontend.geometry.FloorFrame`: x right, y forward, z up, the origin
below that camera). :func:`world_to_floor` gives the world -> floor transform from that
frame's pose and floor fit; for every later frame, :func:`frame_on_floor` gives its
:class:`~flatlands.fusion.grid.Pose2D` on the map and the common floor plane in its own
camera coordinates, so its points are levelled to the same plane rather than to a fit of
their own.
"""

from __future__ import annotations

import math

import numpy as np

from flatlands.frontend.geometry import FloorFrame, Plane
from flatlands.fusion.grid import Pose2D


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The 4 x 4 transform ``p -> rotation p + translation`` (float64)."""
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation
    return transform


def world_to_floor(camera_to_world: np.ndarray, floor_frame: FloorFrame) -> np.ndarray:
    """float64 ``(4, 4)``: world coordinates -> the floor frame of a camera with pose
    ``camera_to_world`` whose own floor fit is ``floor_frame``."""
    camera_to_floor = rigid(floor_frame.rotation, floor_frame.translation)
    return camera_to_floor @ np.linalg.inv(np.asarray(camera_to_world, dtype=np.float64))


def frame_on_floor(camera_to_world: np.ndarray, world_to_floor_transform: np.ndarray
                   ) -> tuple[Pose2D, Plane]:
    """A camera's place on the fused map and the map's floor plane in its coordinates.

    Args:
        camera_to_world: float ``(4, 4)`` the camera's pose.
        world_to_floor_transform: from :func:`world_to_floor`.

    Returns:
        ``(pose, plane)``: the camera's foot point and heading (its optical axis projected
        on the floor) on the map, and the floor as a :class:`Plane` in camera coordinates
        (normal up, offset = the camera's height above the floor; negative when the camera
        is below it, which the front end rejects).
    """
    camera_to_floor = world_to_floor_transform @ np.asarray(camera_to_world, dtype=np.float64)
    rotation, centre = camera_to_floor[:3, :3], camera_to_floor[:3, 3]
    forward = rotation @ np.array([0.0, 0.0, 1.0])
    pose = Pose2D(float(centre[0]), float(centre[1]), math.atan2(-forward[0], forward[1]))
    # floor height z = row 2 of the transform: z(p) = R[2] . p + t_z, zero on the floor
    plane = Plane(rotation[2].copy(), float(centre[2]))
    return pose, plane
