"""Point-cloud geometry of the RGB-D front end: back-projection, clean-up, floor plane,
floor frame.

Frames:

- camera frame (OpenCV): X right, Y down, Z forward along the optical axis, metres,
  optical centre at the origin;
- floor frame: x right, y forward, z up, metres, floor plane ``z = 0`` and the optical
  centre at ``(0, 0, h)``, ``h`` the camera height above the fitted floor. "Forward" is the
  optical axis projected onto the floor, "right" = forward x up (so camera +X points
  to +x for any roll below 90 deg). This matches the BEV grid of SPEC §1: forward = -row,
  right = +col.

All functions are vectorised NumPy; arrays of points are float64 ``(N, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pykdtree.kdtree import KDTree

from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.validity import FrontEndError

MAX_CAMERA_PITCH_DEG: float = 85.0
"""Steepest optical axis (degrees from the floor plane) :func:`align_to_floor` accepts;
closer to the floor normal, "forward" is undefined or swings with tiny normal errors."""

IMAGE_UP: tuple[float, float, float] = (0.0, -1.0, 0.0)
"""Camera-frame direction of the image's "up" (-Y): the default hint for which side of the
floor plane is up (right for any pitch and roll below 90 deg)."""

SCORE_POINTS = 8192
"""The most points a RANSAC candidate is scored on (:func:`fit_plane_ransac`)."""

_SCORE_BUDGET = 1 << 21  # point-plane distances per RANSAC batch (8 MiB of float32)

RANSAC_PROBABILITY = 0.99999999
"""Open3D's default confidence for :func:`fit_plane_ransac`'s early stop: sampling stops
once the chance that no trial drew three inliers of the best plane so far is below
``1 - RANSAC_PROBABILITY``."""

_FIRST_BATCH = 32  # trials before the first stopping test (a clean floor needs ~10)


def ransac_trials_needed(inlier_share: float, probability: float, sample: int = 3) -> float:
    """Trials after which RANSAC may stop (Open3D's ``segment_plane`` rule).

    ``log(1 - probability) / log(1 - w ** sample)`` for inlier share ``w``: the number of
    trials after which the chance that none drew ``sample`` inliers falls below
    ``1 - probability``.

    Args:
        inlier_share: ``w`` in ``[0, 1]``, the best candidate's share of inliers.
        probability: confidence in ``(0, 1]``; 1 never stops early.
        sample: points per trial.

    Returns:
        The number of trials (``inf`` for ``w = 0`` or ``probability = 1``; 0 for ``w = 1``).
    """
    drawn = inlier_share**sample
    if drawn >= 1.0:
        return 0.0
    if drawn <= 0.0 or probability >= 1.0:
        return math.inf
    return math.log(1.0 - probability) / math.log1p(-drawn)


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError(f"{name} must be finite")
    return points


def _unit(vector: np.ndarray | tuple[float, ...], name: str) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(vector))
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {vector}")
    return vector / length


def backproject(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    mask: np.ndarray | None = None,
    return_pixels: bool = False,
) -> np.ndarray | tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Lift the valid pixels of a z-depth map to camera-frame points.

    Pixel ``(u, v)`` (column, row) with depth ``Z`` gives
    ``X = (u - cx) Z / fx``, ``Y = (v - cy) Z / fy``.

    Args:
        depth: float ``(H, W)`` z-depth in metres; ``<= 0`` or non-finite = no measurement.
        intrinsics: of an ``W x H`` image.
        mask: optional bool ``(H, W)``; only pixels where it is True are lifted.
        return_pixels: also return the pixels the points come from.

    Returns:
        float64 ``(N, 3)`` points in row-major pixel order; with ``return_pixels``,
        ``(points, (rows, cols))`` with int64 ``(N,)`` index arrays (``labels[rows, cols]``
        picks each point's pixel).
    """
    depth = np.asarray(depth)
    shape = (intrinsics.height, intrinsics.width)
    if depth.shape != shape:
        raise ValueError(f"depth has shape {depth.shape}, the intrinsics are for {shape}")
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != shape:
            raise ValueError(f"mask has shape {mask.shape}, expected {shape}")
        valid &= mask
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(np.float64)
    x = (cols - intrinsics.cx) * z / intrinsics.fx
    y = (rows - intrinsics.cy) * z / intrinsics.fy
    points = np.stack([x, y, z], axis=1)
    if return_pixels:
        return points, (rows.astype(np.int64), cols.astype(np.int64))
    return points


def _voxel_inverse(flat: np.ndarray) -> np.ndarray:
    """``np.unique(flat, return_inverse=True)[1]`` for keys below 2**31, by one sort.

    Key and index packed in one int64 (key in the high 32 bits) sort in one pass of NumPy's
    vectorised integer sort, 3x faster than ``unique``'s argsort on a frame's 150,000
    points; the voxels are numbered in key order, as ``unique`` numbers them.

    Args:
        flat: int64 ``(N,)`` voxel keys in ``[0, 2**31)``, ``0 < N < 2**32``.

    Returns:
        int64 ``(N,)`` each point's voxel number.
    """
    packed = (flat << 32) | np.arange(len(flat), dtype=np.int64)
    packed.sort()
    ordered = packed >> 32
    starts = np.empty(len(flat), dtype=np.int64)
    starts[0] = 0
    starts[1:] = ordered[1:] != ordered[:-1]
    inverse = np.empty(len(flat), dtype=np.int64)
    inverse[packed & 0xFFFFFFFF] = np.cumsum(starts)
    return inverse


def voxel_downsample(points: np.ndarray, voxel_m: float = 0.015) -> np.ndarray:
    """One point per occupied voxel: the mean of the points in it.

    Voxels are the cubes ``[i, i + 1) * voxel_m`` (per axis) of a grid anchored at the
    frame's origin.

    Args:
        points: float ``(N, 3)``, finite.
        voxel_m: voxel side in metres (> 0).

    Returns:
        float64 ``(M, 3)``, ``M <= N``, ordered by voxel index (x, then y, then z), so the
        result does not depend on the input order beyond floating-point summation.
    """
    points = _as_points(points)
    if not (math.isfinite(voxel_m) and voxel_m > 0):
        raise ValueError(f"voxel_m must be a number > 0, got {voxel_m}")
    if len(points) == 0:
        return points.copy()
    axes = np.ascontiguousarray(points.T)  # (3, N): every per-axis pass reads contiguously
    keys = np.floor(axes / voxel_m).astype(np.int64)
    keys -= keys.min(axis=1, keepdims=True)
    extent = keys.max(axis=1) + 1
    cells = float(np.prod(extent.astype(np.float64)))
    if cells < 2.0**31 and len(points) < 2**32:
        inverse = _voxel_inverse(np.ravel_multi_index(tuple(keys), tuple(extent)))
    elif cells < 2.0**62:
        # one integer key per voxel: much faster than a row-wise unique
        _, inverse = np.unique(np.ravel_multi_index(tuple(keys), tuple(extent)),
                               return_inverse=True)
    else:
        _, inverse = np.unique(keys.T, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    sums = np.stack(
        [np.bincount(inverse, weights=axes[axis], minlength=len(counts))
         for axis in range(3)],
        axis=1,
    )
    return sums / counts[:, None]


_KNN_LEAF_SIZE = 20
"""Points per leaf of the outlier query's k-d tree (fastest of 8-48 on a 640 x 480 frame's
floor points, benchmarks/bench_latency.py; the answers do not depend on it)."""


def mean_neighbour_distance(points: np.ndarray, k: int) -> np.ndarray:
    """Mean Euclidean distance of each point to its ``k`` nearest other points.

    Exact k nearest neighbours from pykdtree's k-d tree, queried on OpenMP threads (every
    core by default; as many as ``torch.set_num_threads`` set, in our measurements): on a
    frame's ~27,000 floor points it answers in half the time of SciPy's ``cKDTree`` with
    ``workers=-1`` on a 2-core CPU, with the same distances.

    Args:
        points: float64 ``(N, 3)``, finite, ``N > k``.
        k: neighbours per point (>= 1); the point itself is not one of them (a duplicate
            of it is, at distance 0).

    Returns:
        float64 ``(N,)`` mean distances, in the points' units.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    distances, _ = KDTree(points, leafsize=_KNN_LEAF_SIZE).query(points, k=k + 1)
    # column 0 is the point itself (distance 0; a duplicate point gives the same 0)
    return distances[:, 1:].mean(axis=1)


OUTLIER_RULES: tuple[str, ...] = ("paper", "depth")
"""``paper``: Open3D's statistical rule on the mean neighbour distance; ``depth``: the same
rule on the mean neighbour distance divided by the point's depth, since back-projected
pixels spread linearly with depth and the plain rule drops the sparse far floor."""

MIN_OUTLIER_DEPTH_M = 0.1
"""Depths below this count as this in the ``depth`` rule (no division by ~0)."""


def remove_statistical_outliers(
    points: np.ndarray, neighbours: int = 30, std_ratio: float = 1.5, rule: str = "paper"
) -> np.ndarray:
    """Statistical outlier removal (Open3D's ``remove_statistical_outlier`` rule).

    For each point, ``m_i`` = mean distance to its ``neighbours`` nearest other points
    (itself excluded; all others when there are fewer), divided by its depth ``z_i``
    (camera frame, at least :data:`MIN_OUTLIER_DEPTH_M`) under the ``depth`` rule. A point
    is kept iff ``m_i <= mean(m) + std_ratio * std(m)``, the std with ``ddof=1`` as in
    Open3D.

    Args:
        points: float ``(N, 3)``, finite, in the camera frame (z = depth).
        neighbours: ``k`` (>= 1).
        std_ratio: threshold in standard deviations.
        rule: one of :data:`OUTLIER_RULES`.

    Returns:
        bool ``(N,)`` keep mask (all True when ``N < 3``).
    """
    points = _as_points(points)
    if neighbours < 1:
        raise ValueError(f"neighbours must be >= 1, got {neighbours}")
    if rule not in OUTLIER_RULES:
        raise ValueError(f"outlier rule must be one of {', '.join(OUTLIER_RULES)}, got "
                         f"{rule!r}")
    count = len(points)
    if count < 3:
        return np.ones(count, dtype=bool)
    k = min(neighbours, count - 1)
    mean_distance = mean_neighbour_distance(points, k)
    if rule == "depth":
        mean_distance = mean_distance / np.maximum(points[:, 2], MIN_OUTLIER_DEPTH_M)
    threshold = mean_distance.mean() + std_ratio * mean_distance.std(ddof=1)
    return mean_distance <= threshold


@dataclass(frozen=True, eq=False)
class Plane:
    """The plane ``{p : p . normal + offset = 0}`` in the camera frame.

    Planes fitted here are oriented so that the camera origin is on the positive side:
    ``signed_distance(0) = offset >= 0``, i.e. ``normal`` points from the floor towards
    the camera ("up" for a floor below the camera) and ``offset`` is the camera's distance
    to the plane.

    Attributes:
        normal: float64 ``(3,)`` unit normal (normalised on construction).
        offset: ``d`` in metres.
    """

    normal: np.ndarray
    offset: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _unit(self.normal, "plane normal"))
        object.__setattr__(self, "offset", float(self.offset))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``points @ normal + offset``: float64 ``(N,)`` metres, > 0 on the camera's side."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    def flipped(self) -> Plane:
        """The same plane with the opposite orientation."""
        return Plane(-self.normal, -self.offset)


def _facing_camera(normal: np.ndarray, offset: float) -> Plane:
    return Plane(normal, offset) if offset >= 0 else Plane(-normal, -offset)


def _spread(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, singular values (descending) and right singular vectors of the points."""
    centroid = points.mean(axis=0)
    _, singular, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, singular, vt


def _is_degenerate(singular: np.ndarray) -> bool:
    # all points on one line (or one point): the second direction has no extent
    return len(singular) < 2 or singular[1] <= 1e-9 * singular[0]


def refine_plane_svd(points: np.ndarray) -> Plane:
    """Least-squares plane: through the centroid, normal = the direction of least variance
    (last right singular vector of the centred points). Oriented towards the camera.

    Raises:
        FrontEndError: fewer than 3 points, or all on one line.
    """
    points = _as_points(points)
    if len(points) < 3:
        raise FrontEndError(f"only {len(points)} points to fit the floor plane (need >= 3)")
    centroid, singular, vt = _spread(points)
    if _is_degenerate(singular):
        raise FrontEndError("the floor points lie on one line; no plane fits them")
    normal = vt[2]
    return _facing_camera(normal, -float(normal @ centroid))


def _generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(0 if rng is None else rng)


def fit_plane_ransac(
    points: np.ndarray,
    trials: int = 1000,
    threshold_m: float = 0.05,
    rng: np.random.Generator | int | None = None,
    normal_prior: np.ndarray | tuple[float, float, float] | None = None,
    max_angle_deg: float | None = None,
    score_points: int | None = SCORE_POINTS,
    probability: float = RANSAC_PROBABILITY,
) -> tuple[Plane, np.ndarray]:
    """Fit the dominant plane with RANSAC, then refine it by least squares.

    Each trial samples 3 points (with replacement; degenerate triples are skipped) and
    counts the inliers ``|distance| < threshold_m`` (in float32); trials run in vectorised
    batches (the first of 32). After each batch sampling stops early, as Open3D's
    ``segment_plane`` does, once :func:`ransac_trials_needed` trials for the best inlier
    share so far have run (at the default confidence: 10 trials for an inlier share of
    0.95, 279 for 0.4, all of 1000 below 0.262).

    With more than ``score_points`` points the counts are taken on a random subset of
    that many (drawn once, from ``rng``), which ranks the candidates as the full counts do
    up to a sampling error of ``sqrt(w (1 - w) / score_points)`` in the inlier share ``w``
    (0.006 at 8192). The candidate with the most inliers (first one on ties) wins; its
    inliers among all the points are refitted by :func:`refine_plane_svd` and the
    inliers recomputed with the refined plane.

    Args:
        points: float ``(N, 3)`` camera-frame points, finite.
        trials: number of 3-point samples.
        threshold_m: inlier distance in metres (> 0).
        rng: generator, or a seed; ``None`` = seed 0 (so the fit is reproducible).
        normal_prior: optional direction; candidates whose normal is more than
            ``max_angle_deg`` from ``+-normal_prior`` are discarded (e.g. the image's up,
            ``(0, -1, 0)``, to skip walls). Give both or neither.
        max_angle_deg: see ``normal_prior``.
        score_points: the most points a candidate is scored on (None: every point).
        probability: the early stop's confidence in ``(0, 1]`` (1: all ``trials`` run).

    Returns:
        ``(plane, inliers)``: the refined :class:`Plane` (oriented towards the camera) and
        bool ``(N,)`` inlier mask of the refined plane.

    Raises:
        FrontEndError: fewer than 3 points, all points on one line, or no candidate within
            the prior's angle.
    """
    points = _as_points(points)
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not threshold_m > 0:
        raise ValueError(f"threshold_m must be > 0, got {threshold_m}")
    if (normal_prior is None) != (max_angle_deg is None):
        raise ValueError("give normal_prior and max_angle_deg together")
    if not 0.0 < probability <= 1.0:
        raise ValueError(f"probability must be in (0, 1], got {probability}")
    count = len(points)
    if count < 3:
        raise FrontEndError(f"only {count} points to fit the floor plane (need >= 3)")
    if _is_degenerate(_spread(points)[1]):
        raise FrontEndError("the floor points lie on one line; no plane fits them")
    prior = None if normal_prior is None else _unit(normal_prior, "normal_prior")
    min_cosine = None if max_angle_deg is None else math.cos(math.radians(max_angle_deg))
    generator = _generator(rng)
    if score_points is not None and score_points < 3:
        raise ValueError(f"score_points must be >= 3 or None, got {score_points}")
    scored = points
    if score_points is not None and count > score_points:
        scored = points[np.sort(generator.choice(count, size=score_points, replace=False))]
    # candidates are ranked in float32, in batches that stay in the cache (5x faster than
    # float64 in one pass); the winner's inliers are counted in float64
    scored = scored.astype(np.float32)

    batch = max(1, min(trials, _SCORE_BUDGET // len(scored)))
    best_count, best_normal, best_offset = -1, None, 0.0
    done, limit = 0, trials  # limit: trials to run, lowered by the early stop
    while done < limit:
        size = min(min(_FIRST_BATCH, batch) if done == 0 else batch, limit - done)
        done += size
        triples = points[generator.integers(0, count, size=(size, 3))]  # (B, 3, 3)
        edge_a, edge_b = triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0]
        normals = np.cross(edge_a, edge_b)
        lengths = np.linalg.norm(normals, axis=1)
        # |a x b| = |a||b| sin(angle): skip repeated or (near) collinear triples
        usable = lengths > 1e-9 * np.linalg.norm(edge_a, axis=1) * np.linalg.norm(edge_b, axis=1)
        normals = normals[usable] / lengths[usable, None]
        anchors = triples[usable, 0]
        if prior is not None:
            close = np.abs(normals @ prior) >= min_cosine
            normals, anchors = normals[close], anchors[close]
        if len(normals) == 0:
            continue
        offsets = -np.einsum("ij,ij->i", normals, anchors)
        distances = scored @ normals.T.astype(np.float32) + offsets.astype(np.float32)
        counts = (np.abs(distances) < threshold_m).sum(axis=0)
        best = int(np.argmax(counts))
        if counts[best] > best_count:
            best_count, best_normal, best_offset = int(counts[best]), normals[best], offsets[best]
            needed = ransac_trials_needed(best_count / len(scored), probability)
            if math.isfinite(needed):
                limit = min(trials, math.ceil(needed))
    if best_normal is None:
        if prior is not None:
            raise FrontEndError(
                f"no plane within {max_angle_deg:g} deg of the expected floor normal"
            )
        raise FrontEndError("no non-degenerate 3-point sample; no plane fits the points")
    inliers = np.abs(points @ best_normal + best_offset) < threshold_m
    plane = refine_plane_svd(points[inliers])
    return plane, np.abs(plane.signed_distance(points)) < threshold_m


@dataclass(frozen=True, eq=False)
class FloorFrame:
    """The rigid map from the camera frame to the floor frame (see module doc).

    ``floor_points = camera_points @ rotation.T + translation``.

    Attributes:
        rotation: float64 ``(3, 3)``, rows = the floor frame's right, forward and up axes
            in camera coordinates (a proper rotation, det +1).
        translation: float64 ``(3,)`` = ``(0, 0, camera_height_m)``.
        camera_height_m: optical centre's height above the floor plane, metres (> 0).
        normal_camera: float64 ``(3,)`` floor normal in the camera frame, pointing up.
        forward: float64 ``(2,)`` the optical axis projected on the floor, unit, in floor
            frame ``(x, y)``: ``(0, 1)`` by construction.
    """

    rotation: np.ndarray
    translation: np.ndarray
    camera_height_m: float
    normal_camera: np.ndarray
    forward: np.ndarray

    def to_floor(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points ``(N, 3)`` to floor-frame points ``(N, 3)`` (float64)."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    @property
    def pitch_deg(self) -> float:
        """Angle of the optical axis below the floor plane, degrees (> 0 looks down)."""
        return math.degrees(math.asin(float(np.clip(-self.normal_camera[2], -1.0, 1.0))))

    @property
    def roll_deg(self) -> float:
        """Rotation about the optical axis, degrees: the angle between the image's up (-Y)
        and the floor's up projected on the image plane; > 0 when camera +X dips below
        the horizon (clockwise as seen from behind the camera)."""
        up_x, up_y, _ = self.normal_camera
        return math.degrees(math.atan2(-up_x, -up_y))


def align_to_floor(
    plane: Plane,
    up_hint: np.ndarray | tuple[float, float, float] = IMAGE_UP,
    max_pitch_deg: float = MAX_CAMERA_PITCH_DEG,
) -> FloorFrame:
    """Build the floor frame of a fitted floor plane.

    The plane's "up" side is the one ``up_hint`` points to (default: the image's up, -Y),
    so a plane above the camera (a ceiling) is recognised whatever its stored orientation.
    Axes: up = that normal; forward = the optical axis (camera +Z) projected onto the
    floor plane, normalised; right = forward x up.

    Raises:
        FrontEndError: ``camera looks along the floor normal`` when the optical axis is
            steeper than ``max_pitch_deg`` to the floor; ``floor plane is not below the
            camera`` when the camera is not on the plane's up side.
    """
    normal, offset = plane.normal, plane.offset
    alignment = float(normal @ _unit(up_hint, "up_hint"))
    if alignment < -1e-6:
        normal, offset = -normal, -offset
    elif alignment <= 1e-6 and offset < 0:
        # the hint lies in the plane: keep the camera-side orientation
        normal, offset = -normal, -offset
    optical_axis = np.array([0.0, 0.0, 1.0])
    forward = optical_axis - (optical_axis @ normal) * normal
    length = float(np.linalg.norm(forward))
    if length < math.cos(math.radians(max_pitch_deg)):
        raise FrontEndError("camera looks along the floor normal")
    if not offset > 0:
        raise FrontEndError("floor plane is not below the camera")
    forward /= length
    right = np.cross(forward, normal)
    rotation = np.stack([right, forward, normal])
    return FloorFrame(
        rotation=rotation,
        translation=np.array([0.0, 0.0, offset]),
        camera_height_m=offset,
        normal_camera=normal.copy(),
        forward=np.array([0.0, 1.0]),
    )
