"""Trajectory files: TUM RGB-D and Redwood ``.log`` on hand-written files, bad lines named,
and frames associated to poses by nearest timestamp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError
from flatlands.fusion.trajectory import associate, read_trajectory


def test_a_tum_file_gives_camera_to_world_transforms(tmp_path):
    path = tmp_path / "groundtruth.txt"
    half = math.sqrt(0.5)
    path.write_text("# timestamp tx ty tz qx qy qz qw\n"
                    "1305031102.1758 1.0 2.0 3.0 0 0 0 1\n"
                    "\n"
                    f"1305031102.2758 0.5 0 0 0 0 {half} {half}  # a quarter turn about z\n")
    first, second = read_trajectory(path)
    assert (first.index, second.index) == (0, 1)
    assert first.timestamp == pytest.approx(1305031102.1758)
    np.testing.assert_allclose(first.camera_to_world, [[1, 0, 0, 1], [0, 1, 0, 2],
                                                       [0, 0, 1, 3], [0, 0, 0, 1]])
    # 90 degrees about z: x -> y, y -> -x
    np.testing.assert_allclose(second.camera_to_world[:3, :3], [[0, -1, 0], [1, 0, 0],
                                                                [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(second.camera_to_world[:3, 3], [0.5, 0, 0])


@pytest.mark.parametrize("line,rule", [
    ("1.0 0 0 0 0 0 1", "expected 8 numbers"),
    ("1.0 0 0 0 0 0 0 x", "not a number"),
    ("1.0 0 0 0 0 0 0 2", "quaternion norm 2.000000 is not 1"),
    ("0.5 0 0 0 0 0 0 1", "timestamps must increase"),
])
def test_a_bad_tum_line_is_named_with_its_rule(tmp_path, line, rule):
    path = tmp_path / "trajectory.txt"
    path.write_text(f"1.0 0 0 0 0 0 0 1\n{line}\n")
    with pytest.raises(FlatLandsDataError, match=rule) as raised:
        read_trajectory(path)
    assert raised.value.where == f"{path}:2"


def test_a_redwood_log_gives_one_pose_per_record(tmp_path):
    path = tmp_path / "trajectory.log"
    path.write_text("0 0 1\n1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 1\n"
                    "1 1 2\n0 -1 0 0\n1 0 0 0\n0 0 1 0\n0 0 0 1\n")
    first, second = read_trajectory(path)
    assert (first.index, second.index) == (0, 1) and first.timestamp is None
    np.testing.assert_allclose(first.camera_to_world[:3, 3], [2, 3, 4])
    np.testing.assert_allclose(second.camera_to_world[:3, :3], [[0, -1, 0], [1, 0, 0],
                                                                [0, 0, 1]])


@pytest.mark.parametrize("text,line,rule", [
    ("0 0 1\n1 0 0 2\n0 1 0 3\n0 0 1 4\n", 4, "truncated record"),
    ("0 0\n1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 1\n", 1, "three integers"),
    ("0 0 1\n1 0 0 2\n0 1 0 3\n0 0 1\n0 0 0 1\n", 4, "expected 4 numbers"),
    ("0 0 1\n2 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 1\n", 2, "not a rigid"),
])
def test_a_bad_log_record_is_named_with_its_line(tmp_path, text, line, rule):
    path = tmp_path / "bad.log"
    path.write_text(text)
    with pytest.raises(FlatLandsDataError, match=rule) as raised:
        read_trajectory(path)
    assert raised.value.where == f"{path}:{line}"


def test_a_missing_or_empty_file_is_refused(tmp_path):
    with pytest.raises(FlatLandsDataError, match="not found"):
        read_trajectory(tmp_path / "none.txt")
    with pytest.raises(FlatLandsDataError, match="is a folder: --trajectory takes the "
                                                 "trajectory file"):
        read_trajectory(tmp_path)
    for name in ("frame.jpg", "random.log"):  # an image given by mistake, or noise
        (tmp_path / name).write_bytes(b"\xff\xd8\xff\xe0" + bytes(range(256)))
        with pytest.raises(FlatLandsDataError, match=f"{name}: not a text file"):
            read_trajectory(tmp_path / name)
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(FlatLandsDataError, match="no pose"):
        read_trajectory(tmp_path / "empty.txt")


def test_frames_take_the_nearest_pose_within_20_ms(tmp_path):
    path = tmp_path / "groundtruth.txt"
    path.write_text("".join(f"{t} 0 0 0 0 0 0 1\n" for t in (10.00, 10.03, 10.06, 10.20)))
    poses = read_trajectory(path)
    frames = [10.012, 10.044, 9.99, 10.12, 10.215, 10.5]
    assert associate(frames, poses) == [0, 1, 0, None, 3, None]
    assert associate([10.12], poses, max_difference=0.1) == [2]  # 60 ms before 80
