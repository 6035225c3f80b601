"""A camera's 3D pose as its place on the fused map (hand-worked cameras)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.frontend.geometry import Plane, align_to_floor
from flatlands.fusion.pose import frame_on_floor, rigid, world_to_floor

# camera axes (x right, y down, z forward) in a world with z up: looking north (+y)
NORTH = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
# looking west (-x): right is north, forward is west
WEST = np.array([[0.0, 0, -1], [1, 0, 0], [0, -1, 0]])


def test_the_first_camera_defines_the_map_and_a_later_one_lands_where_it_stands():
    first = rigid(NORTH, [0.0, 0.0, 1.25])
    floor = align_to_floor(Plane(np.array([0.0, -1.0, 0.0]), 1.25))  # its own floor fit
    to_floor = world_to_floor(first, floor)
    pose, plane = frame_on_floor(first, to_floor)
    assert (pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx((0, 0, 0), abs=1e-12)
    np.testing.assert_allclose(plane.normal, [0, -1, 0], atol=1e-12)
    assert plane.offset == pytest.approx(1.25)
    # one metre east and two north, looking west, 10 cm higher (a different robot mount)
    later = rigid(WEST, [1.0, 2.0, 1.35])
    pose, plane = frame_on_floor(later, to_floor)
    assert (pose.x_m, pose.y_m) == pytest.approx((1.0, 2.0), abs=1e-12)
    assert pose.yaw_rad == pytest.approx(math.pi / 2)  # forward (-sin, cos) = (-1, 0)
    np.testing.assert_allclose(plane.normal, [0, -1, 0], atol=1e-12)
    assert plane.offset == pytest.approx(1.35)
    # the plane levels the later camera's points onto the same floor: a floor point at
    # world (0, 2, 0) lies 1 m ahead of it, on the plane
    point_camera = np.linalg.inv(later) @ np.array([0.0, 2.0, 0.0, 1.0])
    assert plane.signed_distance(point_camera[None, :3])[0] == pytest.approx(0, abs=1e-12)
    frame = align_to_floor(plane)
    np.testing.assert_allclose(frame.to_floor(point_camera[None, :3])[0], [0, 1, 0],
                               atol=1e-12)


def test_a_camera_below_the_floor_gets_a_negative_offset():
    first = rigid(NORTH, [0.0, 0.0, 1.25])
    to_floor = world_to_floor(first, align_to_floor(Plane(np.array([0.0, -1.0, 0.0]), 1.25)))
    _, plane = frame_on_floor(rigid(NORTH, [0.0, 0.0, -0.5]), to_floor)
    assert plane.offset == pytest.approx(-0.5)
