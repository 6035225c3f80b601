"""ROS bags in and out, through the ``rosbags`` library (ROS 1 ``.bag`` files and ROS 2 bag
folders alike).

**In** (:func:`read_bag_frames`): colour frames from a ``sensor_msgs/Image`` topic, each
with the depth image (``sensor_msgs/Image``, ``16UC1`` in millimetres or ``32FC1`` in
metres) and the pose (``nav_msgs/Odometry``, or a ``tf2_msgs/TFMessage`` transform whose
child frame is the camera's) nearest in time within 20 ms, and the intrinsics of the first
``sensor_msgs/CameraInfo``. A pose is the camera's optical frame (x right, y down, z
forward) in the world, or with ``pose_convention="body"`` a REP 103 body frame (x
forward, y left, z up) at the camera, turned to the optical frame.

**Out** (:func:`write_occupancy_bag`): a ROS 1 ``.bag`` file (one file, which ROS 1 tools
play and ``rosbags`` and ROS 2's bag converter read) of ``nav_msgs/OccupancyGrid``
messages, one per completion of a fused map (values -1 unknown, 0..100 the probability of
being occupied), stamped with its frame's time.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from flatlands.errors import FlatLandsDataError
from flatlands.fusion.trajectory import nearest_within

DEFAULT_TOPICS = {"image": "/camera/color/image_raw", "depth": "/camera/depth/image_raw",
                  "camera_info": "/camera/color/camera_info", "pose": "/odom"}
"""Topic defaults (a RealSense-style driver and a robot's odometry)."""

BODY_TO_OPTICAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""Rows: the optical frame's x (right = -body y), y (down = -body z) and z (forward =
body x) in body coordinates; ``R_world_optical = R_world_body @ BODY_TO_OPTICAL.T``."""


@dataclass(frozen=True, eq=False)
class BagFrame:
    """One frame read from a bag.

    Attributes:
        timestamp: the colour image's header time, seconds.
        rgb: uint8 ``(H, W, 3)``.
        depth: float32 ``(H, W)`` metres (0 = no measurement), or None (no depth within
            20 ms).
        camera_to_world: float64 ``(4, 4)`` or None (no pose within 20 ms).
        intrinsics: ``(fx, fy, cx, cy)`` pixels.
    """

    timestamp: float
    rgb: np.ndarray
    depth: np.ndarray | None
    camera_to_world: np.ndarray | None
    intrinsics: tuple[float, float, float, float]


def _stamp(message) -> float:
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def decode_image(message, where: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` as an array: ``rgb8``/``bgr8``/``rgba8``/``bgra8`` -> uint8
    ``(H, W, 3)`` RGB, ``mono8`` -> grey as RGB, ``16UC1``/``mono16`` -> uint16 ``(H, W)``,
    ``32FC1`` -> float32 ``(H, W)``."""
    encoding = message.encoding.lower()
    kinds = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "rgba8": (np.uint8, 4),
             "bgra8": (np.uint8, 4), "mono8": (np.uint8, 1), "16uc1": (np.uint16, 1),
             "mono16": (np.uint16, 1), "32fc1": (np.float32, 1)}
    if encoding not in kinds:
        raise FlatLandsDataError(where, f"image encoding {message.encoding!r} is not one of "
                                 f"{', '.join(kinds)}")
    dtype, channels = kinds[encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if message.is_bigendian else "<")
    row = message.width * channels * dtype.itemsize
    data = np.frombuffer(bytes(message.data), dtype=np.uint8)
    if message.step < row or len(data) < message.step * message.height:
        raise FlatLandsDataError(where, f"image data of {len(data)} bytes does not hold "
                                 f"{message.height} rows of {row} bytes")
    rows = data[:message.step * message.height].reshape(message.height, message.step)[:, :row]
    pixels = np.ascontiguousarray(rows).view(dtype).reshape(message.height, message.width,
                                                            channels).astype(dtype.newbyteorder("="))
    if channels == 1:
        return pixels[..., 0] if encoding != "mono8" else np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        pixels = pixels[..., [2, 1, 0]]
    return np.ascontiguousarray(pixels[..., :3])


def _pose_matrix(translation, rotation, convention: str) -> np.ndarray:
    matrix = Rotation.from_quat([rotation.x, rotation.y, rotation.z, rotation.w]).as_matrix()
    if convention == "body":
        matrix = matrix @ BODY_TO_OPTICAL.T
    transform = np.eye(4)
    transform[:3, :3] = matrix
    transform[:3, 3] = (translation.x, translation.y, translation.z)
    return transform


def read_bag_frames(path: str | Path, topics: dict[str, str] | None = None,
                    depth_scale: float = 1000.0, pose_convention: str = "optical",
                    camera_frame: str | None = None) -> Iterator[BagFrame]:
    """The frames of a ROS 1 or ROS 2 bag (module doc), in time order.

    Args:
        path: a ``.bag`` file or a ROS 2 bag folder.
        topics: ``image``, ``depth``, ``camera_info`` and ``pose`` topics (defaults:
            :data:`DEFAULT_TOPICS`); the pose topic holds ``nav_msgs/Odometry`` or
            ``tf2_msgs/TFMessage`` (then the transform whose child is ``camera_frame``).
        depth_scale: ``16UC1`` units per metre.
        pose_convention: ``optical`` or ``body`` (module doc).

    Raises:
        FlatLandsDataError: an unreadable bag, a missing topic, no camera info, a bad image.
    """
    from rosbags.highlevel import AnyReader

    topics = {**DEFAULT_TOPICS, **(topics or {})}
    if pose_convention not in ("optical", "body"):
        raise ValueError(f"pose_convention must be optical or body, got {pose_convention!r}")
    path = Path(path)
    where = str(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as error:  # rosbags raises its own types for every damaged bag
        raise FlatLandsDataError(where, f"not a readable ROS bag: {error}") from error
    try:
        available = {connection.topic: connection.msgtype for connection in reader.connections}
        for role, topic in topics.items():
            if topic not in available:
                raise FlatLandsDataError(where, f"no {role} topic {topic!r} (the bag has "
                                         f"{', '.join(sorted(available)) or 'none'})")
        messages: dict[str, list[tuple[float, object]]] = {role: [] for role in topics}
        role_of = {topic: role for role, topic in topics.items()}
        wanted = [c for c in reader.connections if c.topic in role_of]
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            role = role_of[connection.topic]
            if role == "pose" and connection.msgtype.endswith("TFMessage"):
                for transform in message.transforms:
                    if camera_frame is None or transform.child_frame_id == camera_frame:
                        messages[role].append((_stamp(transform), _pose_matrix(
                            transform.transform.translation, transform.transform.rotation,
                            pose_convention)))
            elif role == "pose":
                pose = message.pose.pose
                messages[role].append((_stamp(message), _pose_matrix(
                    pose.position, pose.orientation, pose_convention)))
            else:
                messages[role].append((_stamp(message), message))
    finally:
        reader.close()
    if not messages["camera_info"]:
        raise FlatLandsDataError(where, f"no message on {topics['camera_info']!r}")
    info = messages["camera_info"][0][1]
    k = getattr(info, "k", None)  # ROS 2 spells the matrix k, ROS 1 K
    matrix = [float(value) for value in (info.K if k is None else k)]
    intrinsics = (matrix[0], matrix[4], matrix[2], matrix[5])
    for role in ("depth", "pose"):
        messages[role].sort(key=lambda item: item[0])
    depth_times = [stamp for stamp, _ in messages["depth"]]
    pose_times = [stamp for stamp, _ in messages["pose"]]
    for stamp, message in sorted(messages["image"], key=lambda item: item[0]):
        rgb = decode_image(message, f"{where} {topics['image']} at {stamp:.6f}")
        depth_index = nearest_within(depth_times, stamp)
        depth = None
        if depth_index is not None:
            depth_message = messages["depth"][depth_index][1]
            raw = decode_image(depth_message, f"{where} {topics['depth']} at "
                                              f"{depth_times[depth_index]:.6f}")
            depth = (raw.astype(np.float32) / depth_scale if raw.dtype == np.uint16
                     else np.nan_to_num(raw.astype(np.float32), nan=0.0, posinf=0.0))
        pose_index = nearest_within(pose_times, stamp)
        pose = None if pose_index is None else messages["pose"][pose_index][1]
        yield BagFrame(stamp, rgb, depth, pose, intrinsics)


def occupancy_values(probability: np.ndarray) -> np.ndarray:
    """int8 nav_msgs/OccupancyGrid values of a floor probability (NaN = unknown): -1
    unknown, else ``round(100 (1 - P))``, the chance of being occupied in percent."""
    values = np.full(probability.shape, -1, dtype=np.int8)
    known = ~np.isnan(probability)
    values[known] = np.round(100 * (1 - probability[known])).astype(np.int8)
    return values


def write_occupancy_bag(path: str | Path, grids: Sequence[tuple[float, np.ndarray,
                                                                tuple[float, float]]],
                        resolution: float, topic: str = "/map", frame_id: str = "map") -> Path:
    """Write a ROS 1 bag file ``path`` with one ``nav_msgs/OccupancyGrid`` per
    ``(timestamp_s, probability (H, W) image rows top-down, origin (x, y) metres)``.

    The grid's data is row-major from the map's lower-left corner (``nav_msgs`` order), so
    image row ``H - 1`` comes first.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    msgtype = "nav_msgs/msg/OccupancyGrid"
    path = Path(path)
    with Writer(path) as writer:
        connection = writer.add_connection(topic, msgtype, typestore=store, latching=1)
        for sequence, (stamp, probability, (origin_x, origin_y)) in enumerate(grids):
            height, width = probability.shape
            seconds = int(stamp)
            time = types["builtin_interfaces/msg/Time"](sec=seconds,
                                                        nanosec=int((stamp - seconds) * 1e9))
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=origin_x, y=origin_y, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            info = types["nav_msgs/msg/MapMetaData"](
                map_load_time=time, resolution=float(resolution), width=width, height=height,
                origin=pose)
            message = types[msgtype](
                header=types["std_msgs/msg/Header"](seq=sequence, stamp=time,
                                                    frame_id=frame_id),
                info=info, data=occupancy_values(probability[::-1]).reshape(-1))
            writer.write(connection, int(stamp * 1e9), store.serialize_ros1(message, msgtype))
    return path
