"""ROS bags: a ROS 2 bag written here with rosbags is read back frame by frame, and the
OccupancyGrid bag the fusion writes reads back with rosbags."""

from __future__ import annotations

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError
from flatlands.fusion.bag import (
    BODY_TO_OPTICAL,
    occupancy_values,
    read_bag_frames,
    write_occupancy_bag,
)

rosbags = pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader  # noqa: E402


@pytest.fixture
def bag(tmp_path, write_ros2_bag):
    rng = np.random.default_rng(0)
    colours = [rng.integers(0, 256, (4, 6, 3), dtype=np.uint8) for _ in range(3)]
    depths = [rng.integers(500, 4000, (4, 6), dtype=np.uint16) for _ in range(3)]
    quarter = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    frames = []
    for index, stamp in enumerate((1.0, 1.5, 2.0)):
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = quarter, (index, 2.0, 1.25)
        frames.append((stamp, colours[index], depths[index], pose))
    # the last frame's depth comes 50 ms late: no depth for it
    path = write_ros2_bag(tmp_path / "sequence", frames, (50.0, 52.0, 3.0, 2.0), late=(2,))
    return path, colours, depths


def test_a_ros2_bag_reads_back_as_frames(bag):
    path, colours, depths = bag
    frames = list(read_bag_frames(path))
    assert [frame.timestamp for frame in frames] == pytest.approx([1.0, 1.5, 2.0])
    for index, frame in enumerate(frames):
        assert np.array_equal(frame.rgb, colours[index])
        assert frame.intrinsics == (50.0, 52.0, 3.0, 2.0)
        np.testing.assert_allclose(frame.camera_to_world[:3, 3], [index, 2.0, 1.25])
        np.testing.assert_allclose(frame.camera_to_world[:3, :3],
                                   [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    for index in (0, 1):
        np.testing.assert_allclose(frames[index].depth, depths[index] / 1000.0, rtol=1e-6)
    assert frames[2].depth is None  # 50 ms away
    # a body-frame pose: the optical axis is the body's x
    first = next(iter(read_bag_frames(path, pose_convention="body")))
    body = first.camera_to_world[:3, :3]
    np.testing.assert_allclose(body, np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
                               @ BODY_TO_OPTICAL.T, atol=1e-12)


def test_a_missing_topic_names_what_the_bag_has(bag):
    with pytest.raises(FlatLandsDataError, match=r"no pose topic '/tf' \(the bag has .*/odom\)"):
        list(read_bag_frames(bag[0], topics={"pose": "/tf"}))
    with pytest.raises(FlatLandsDataError, match="not a readable ROS bag"):
        list(read_bag_frames(bag[0].parent / "nothing"))


def test_the_occupancy_bag_reads_back_with_rosbags(tmp_path):
    probability = np.array([[1.0, 0.0, np.nan], [0.25, 0.5, 0.9]], dtype=np.float32)
    path = write_occupancy_bag(tmp_path / "map.bag", [(3.5, probability, (-1.0, 2.0))], 0.05)
    with AnyReader([path]) as reader:
        ((connection, stamp, raw),) = list(reader.messages())
        message = reader.deserialize(raw, connection.msgtype)
    assert stamp == 3_500_000_000 and connection.topic == "/map"
    assert (message.info.width, message.info.height) == (3, 2)
    assert message.info.resolution == pytest.approx(0.05)
    assert (message.info.origin.position.x, message.info.origin.position.y) == (-1.0, 2.0)
    # nav_msgs rows start at the bottom: the image's last row first
    assert message.data.tolist() == [75, 50, 10, 0, 100, -1]
    assert occupancy_values(probability).tolist() == [[0, 100, -1], [75, 50, 10]]
