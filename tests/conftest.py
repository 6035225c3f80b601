"""Suite-wide settings and shared fixtures."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """One intra-op thread: the tests' tiny workloads only lose time to OpenMP threads
    spinning on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def empty_zoo(tmp_path, monkeypatch):
    """An empty model zoo in place of the shipped one: nothing ships."""
    from flatlands import zoo

    folder = tmp_path / "zoo"
    folder.mkdir()
    monkeypatch.setattr(zoo, "ZOO_DIR", folder)
    return folder


@pytest.fixture(scope="session")
def sampler_runs(tmp_path_factory):
    """RUNS/flow_matching/best: a tiny random flow-matching model (32 x 32), a training-run
    folder as `flatlands train` writes one."""
    from flatlands.training.checkpoint import save_model
    from flatlands.training.objectives.generative import FlowMatchingObjective

    torch.manual_seed(0)
    objective = FlowMatchingObjective.from_saved(dict(
        base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1, norm_groups=4,
        attention_heads=2, encoder_channels=8))
    modules = objective.build_modules()
    with torch.no_grad():  # zero-initialised output layers would give one sample for all seeds
        for name, parameter in modules["generator"].named_parameters():
            if name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                torch.nn.init.normal_(parameter, std=0.2)
    runs = tmp_path_factory.mktemp("runs")
    save_model(runs / "flow_matching" / "best", objective, modules, resolution=32)
    return runs


@pytest.fixture(scope="session")
def write_ros2_bag():
    """``write(path, frames, intrinsics, ...)``: a ROS 2 bag written with rosbags, as a
    camera driver and odometry would record it. ``frames``: ``(stamp_s, rgb uint8 (H, W,
    3), depth uint16 (H, W) millimetres or None, camera_to_world (4, 4))``; the colour goes
    out as ``bgr8``, the depth (``16UC1``) ``depth_delay`` seconds after its frame, the
    pose (``nav_msgs/Odometry``) 10 ms before it."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    rosbags = pytest.importorskip("rosbags")  # noqa: F841  (the ros extra)
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    stores = {False: get_typestore(Stores.ROS2_HUMBLE), True: get_typestore(Stores.ROS1_NOETIC)}
    ros1 = False  # the bag being written (set by write)
    store = stores[ros1]
    types = store.types

    def header(stamp, frame="camera"):
        seconds = int(stamp)
        time = types["builtin_interfaces/msg/Time"](sec=seconds,
                                                    nanosec=round((stamp - seconds) * 1e9))
        if ros1:  # ROS 1's header counts its messages
            return types["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame)
        return types["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def image(stamp, pixels, encoding):
        height = pixels.shape[0]
        data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
        return types["sensor_msgs/msg/Image"](header=header(stamp), height=height,
                                              width=pixels.shape[1], encoding=encoding,
                                              is_bigendian=0, step=len(data) // height,
                                              data=data)

    def vector(kind, values):
        return types[f"geometry_msgs/msg/{kind}"](**dict(zip("xyzw", values, strict=False)))

    def odometry(stamp, pose):
        quaternion = Rotation.from_matrix(pose[:3, :3]).as_quat()
        covariance = np.zeros(36)
        return types["nav_msgs/msg/Odometry"](
            header=header(stamp, "odom"), child_frame_id="camera",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=types["geometry_msgs/msg/Pose"](position=vector("Point", pose[:3, 3]),
                                                     orientation=vector("Quaternion",
                                                                        quaternion)),
                covariance=covariance),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](linear=vector("Vector3", (0, 0, 0)),
                                                       angular=vector("Vector3", (0, 0, 0))),
                covariance=covariance))

    def camera_info(stamp, intrinsics, width, height):
        fx, fy, cx, cy = intrinsics
        matrices = {"d": np.zeros(5), "k": np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1.0]),
                    "r": np.eye(3).ravel(), "p": np.zeros(12)}
        return types["sensor_msgs/msg/CameraInfo"](  # ROS 1 spells D, K, R, P in capitals
            header=header(stamp), height=height, width=width, distortion_model="plumb_bob",
            **{name.upper() if ros1 else name: value for name, value in matrices.items()},
            binning_x=0, binning_y=0,
            roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                          width=0, do_rectify=False))

    def write(path, frames, intrinsics, depth_delay=0.005, late=(), ros1_bag=False):
        """A ROS 2 bag folder at ``path``, or with ``ros1_bag`` a ROS 1 ``.bag`` file."""
        nonlocal ros1, store, types
        ros1, store = ros1_bag, stores[ros1_bag]
        types = store.types
        writer_context = Writer1(path) if ros1 else Writer2(path, version=8)
        with writer_context as writer:
            connections = {
                name: writer.add_connection(topic, msgtype, typestore=store)
                for name, topic, msgtype in (
                    ("image", "/camera/color/image_raw", "sensor_msgs/msg/Image"),
                    ("depth", "/camera/depth/image_raw", "sensor_msgs/msg/Image"),
                    ("info", "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
                    ("odom", "/odom", "nav_msgs/msg/Odometry"))}

            def put(name, stamp, message):
                serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
                writer.write(connections[name], round(stamp * 1e9),
                             serialize(message, message.__msgtype__))

            height, width = frames[0][1].shape[:2]
            put("info", 0.0, camera_info(0.0, intrinsics, width, height))
            for index, (stamp, rgb, depth, pose) in enumerate(frames):
                put("image", stamp, image(stamp, rgb[..., ::-1], "bgr8"))
                if depth is not None:
                    delay = 0.05 if index in late else depth_delay
                    put("depth", stamp + delay, image(stamp + delay, depth, "16UC1"))
                put("odom", stamp - 0.01, odometry(stamp - 0.01, pose))
        return path

    return write


@pytest.fixture(scope="session")
def block_evidence():
    """``make(count=3, seed=0) -> (F_obs, U)``: bool ``(count, 256, 256)`` evidence with a
    160 x 128 block of U at a seeded place and random floor elsewhere."""
    import numpy as np

    def make(count: int = 3, seed: int = 0):
        rng = np.random.default_rng(seed)
        unobserved = np.zeros((count, 256, 256), dtype=bool)
        for index in range(count):
            row, col = rng.integers(0, 96, 2)
            unobserved[index, row:row + 160, col:col + 128] = True
        observed_floor = (rng.random((count, 256, 256)) > 0.4) & ~unobserved
        return observed_floor, unobserved

    return make
