"""Camera trajectories: the TUM RGB-D and the Redwood / Open3D ``.log`` formats, and the
association of frames to poses by timestamp.

- **TUM RGB-D** (``groundtruth.txt``): one pose per line, ``timestamp tx ty tz qx qy qz qw``
  (seconds; metres; a unit quaternion, scalar last), the colour camera's optical centre and
  orientation in the world; ``#`` starts a comment.
- **Redwood / Open3D ``.log``**: per frame a line of three integers (the frame index comes
  first) and four lines of a 4 x 4 camera-to-world matrix, in frame order.

Both give camera-to-world transforms of a camera with x right, y down and z along the
optical axis, the convention of :mod:`flatlands.frontend.geometry`. A malformed line stops
the reading with a :class:`~flatlands.errors.FlatLandsDataError` naming the file, the line
and the rule.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from flatlands.errors import FlatLandsDataError

MAX_TIME_DIFFERENCE_S = 0.02
"""Frames and poses are associated when their timestamps differ by at most this (the TUM
tools' default)."""

QUATERNION_TOLERANCE = 1e-3
"""A TUM quaternion's norm must lie within this of 1 (it is then normalised)."""

RIGID_TOLERANCE = 1e-3
"""A ``.log`` matrix's rotation must be orthonormal with determinant 1 within this, and its
last row ``0 0 0 1``."""


@dataclass(frozen=True, eq=False)
class Pose:
    """One camera pose of a trajectory.

    Attributes:
        index: the frame index (``.log``) or the line's position among the poses (TUM).
        timestamp: seconds (TUM), or None (``.log``).
        camera_to_world: float64 ``(4, 4)`` rigid transform, metres.
    """

    index: int
    timestamp: float | None
    camera_to_world: np.ndarray


def _numbers(path: Path, number: int, line: str, count: int, what: str) -> list[float]:
    fields = line.split()
    if len(fields) != count:
        raise FlatLandsDataError(f"{path}:{number}", f"expected {count} numbers ({what}), "
                                 f"got {len(fields)}")
    try:
        values = [float(field) for field in fields]
    except ValueError as error:
        raise FlatLandsDataError(f"{path}:{number}", f"not a number ({what}): {error}") from error
    if not all(np.isfinite(values)):
        raise FlatLandsDataError(f"{path}:{number}", f"non-finite value ({what})")
    return values


def _text(path: Path) -> str:
    """The trajectory file's text (UTF-8)."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise FlatLandsDataError(str(path), f"not a text file (byte {error.start} is not "
                                 "UTF-8): a trajectory is TUM text or a Redwood .log") from error


def read_tum_trajectory(path: str | Path) -> list[Pose]:
    """Read a TUM RGB-D trajectory file.

    Raises:
        FlatLandsDataError: a line without 8 numbers, a quaternion whose norm is not 1
            (within :data:`QUATERNION_TOLERANCE`), timestamps out of order, or no pose.
    """
    path = Path(path)
    poses: list[Pose] = []
    for number, raw in enumerate(_text(path).splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        stamp, tx, ty, tz, qx, qy, qz, qw = _numbers(
            path, number, line, 8, "timestamp tx ty tz qx qy qz qw")
        quaternion = np.array([qx, qy, qz, qw])
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise FlatLandsDataError(f"{path}:{number}", f"quaternion norm {norm:.6f} is not 1")
        if poses and stamp <= poses[-1].timestamp:
            raise FlatLandsDataError(f"{path}:{number}", "timestamps must increase")
        transform = np.eye(4)
        transform[:3, :3] = Rotation.from_quat(quaternion / norm).as_matrix()
        transform[:3, 3] = (tx, ty, tz)
        poses.append(Pose(len(poses), stamp, transform))
    if not poses:
        raise FlatLandsDataError(str(path), "no pose in the trajectory")
    return poses


def read_redwood_log(path: str | Path) -> list[Pose]:
    """Read a Redwood / Open3D ``.log`` trajectory (five lines per frame).

    Raises:
        FlatLandsDataError: a header without three integers, a matrix row without four
            numbers, a matrix that is not rigid (:data:`RIGID_TOLERANCE`), a truncated
            record, or no pose.
    """
    path = Path(path)
    lines = [(number, raw.strip()) for number, raw in
             enumerate(_text(path).splitlines(), start=1) if raw.strip()]
    if len(lines) % 5:
        number = lines[-1][0] if lines else 1
        raise FlatLandsDataError(f"{path}:{number}", "truncated record: each frame is a "
                                 "'frame frame frame' line and 4 matrix rows")
    poses: list[Pose] = []
    for start in range(0, len(lines), 5):
        number, header = lines[start]
        fields = header.split()
        if len(fields) != 3 or not all(field.lstrip("-").isdigit() for field in fields):
            raise FlatLandsDataError(f"{path}:{number}",
                                     "expected a header of three integers 'frame frame frame'")
        rows = [_numbers(path, row_number, row, 4, "a matrix row")
                for row_number, row in lines[start + 1:start + 5]]
        transform = np.array(rows)
        rotation = transform[:3, :3]
        rigid = (np.allclose(rotation @ rotation.T, np.eye(3), atol=RIGID_TOLERANCE)
                 and abs(np.linalg.det(rotation) - 1) < RIGID_TOLERANCE
                 and np.allclose(transform[3], (0, 0, 0, 1), atol=RIGID_TOLERANCE))
        if not rigid:
            raise FlatLandsDataError(f"{path}:{lines[start + 1][0]}",
                                     "not a rigid camera-to-world matrix")
        poses.append(Pose(int(fields[0]), None, transform))
    if not poses:
        raise FlatLandsDataError(str(path), "no pose in the trajectory")
    return poses


def read_trajectory(path: str | Path) -> list[Pose]:
    """A ``.log`` file as Redwood / Open3D, anything else as TUM RGB-D.

    Raises:
        FlatLandsDataError: a missing file, or a malformed one (see the readers).
    """
    path = Path(path)
    if path.is_dir():
        raise FlatLandsDataError(str(path), "is a folder: --trajectory takes the trajectory "
                                 "file (e.g. groundtruth.txt or a .log)")
    if not path.is_file():
        raise FlatLandsDataError(str(path), "trajectory file not found")
    return read_redwood_log(path) if path.suffix.lower() == ".log" else read_tum_trajectory(path)


def nearest_within(times: Sequence[float], stamp: float,
                   max_difference: float = MAX_TIME_DIFFERENCE_S) -> int | None:
    """The position in ``times`` (increasing, seconds) of the time nearest ``stamp``, or
    None when none lies within ``max_difference`` seconds."""
    right = bisect.bisect_left(times, stamp)
    best = min((i for i in (right - 1, right) if 0 <= i < len(times)),
               key=lambda i: abs(times[i] - stamp), default=None)
    if best is None or abs(times[best] - stamp) > max_difference:
        return None
    return best


def associate(timestamps: Sequence[float], poses: Sequence[Pose],
              max_difference: float = MAX_TIME_DIFFERENCE_S) -> list[int | None]:
    """For each frame timestamp, the position in ``poses`` of the pose nearest in time, or
    None when none lies within ``max_difference`` seconds.

    Args:
        timestamps: frame times, seconds (any order).
        poses: poses with timestamps, in increasing time (as :func:`read_tum_trajectory`
            returns them).
    """
    times = [pose.timestamp for pose in poses]
    if any(time is None for time in times):
        raise ValueError("association by time needs timestamped poses (a TUM trajectory)")
    return [nearest_within(times, stamp, max_difference) for stamp in timestamps]
