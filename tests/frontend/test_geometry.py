"""Geometry of the front end, checked against scenes whose answer is known.

The scene: a camera 1.25 m above a plane floor with an axis-aligned box on it, rendered
by an exact per-pixel ray caster (written here, independent of the code under test).
World frame = the expected floor frame: x right, y forward, z up, camera at (0, 0, 1.25)
looking along +y (yaw 0), pitched down and optionally rolled.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.frontend import (
    BEVConfig,
    FrontEndError,
    Intrinsics,
    Plane,
    align_to_floor,
    backproject,
    fit_plane_ransac,
    rasterise,
    refine_plane_svd,
    remove_statistical_outliers,
    voxel_downsample,
)
from flatlands.frontend.geometry import mean_neighbour_distance, ransac_trials_needed

K = Intrinsics(fx=320.0, fy=320.0, cx=320.0, cy=240.0, width=640, height=480)
HEIGHT = 1.25
BOX_LO = np.array([0.0, 2.2, 0.0])  # 0.6 x 0.6 x 0.7 m, centre 2.5 m ahead, 0.3 m right
BOX_HI = np.array([0.6, 2.8, 0.7])
MAX_RANGE = 12.0  # a depth sensor's range: farther floor reads as "no measurement"
NONE, FLOOR, BOX = 0, 1, 2


# ---------------------------------------------------------------- the ray caster
def camera_axes(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) with columns = camera X, Y, Z axes in world coordinates."""
    pitch, roll = math.radians(pitch_deg), math.radians(roll_deg)
    x = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, -math.sin(pitch), -math.cos(pitch)])
    z = np.array([0.0, math.cos(pitch), -math.sin(pitch)])
    # roll about the optical axis: +X turns towards +Y (dips below the horizon)
    x_rolled = math.cos(roll) * x + math.sin(roll) * y
    y_rolled = -math.sin(roll) * x + math.cos(roll) * y
    return np.stack([x_rolled, y_rolled, z], axis=1)


def slab_hit(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray parameter of the first hit with the box [lo, hi] (origin outside), inf if none."""
    near = np.full(len(dirs), -np.inf)
    far = np.full(len(dirs), np.inf)
    for axis in range(3):
        d = dirs[:, axis]
        parallel = d == 0
        inside = lo[axis] <= origin[axis] <= hi[axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo[axis] - origin[axis]) / d
            t2 = (hi[axis] - origin[axis]) / d
        t_min = np.where(parallel, -np.inf if inside else np.inf, np.minimum(t1, t2))
        t_max = np.where(parallel, np.inf if inside else -np.inf, np.maximum(t1, t2))
        near, far = np.maximum(near, t_min), np.minimum(far, t_max)
    return np.where((near <= far) & (near > 0), near, np.inf)


def render(pitch_deg: float, roll_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z-depth (480, 640) float32, labels (480, 640), world hit points (480, 640, 3)."""
    rows, cols = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(cols - K.cx) / K.fx, (rows - K.cy) / K.fy,
                     np.ones(rows.shape)], axis=-1).reshape(-1, 3)
    dirs = rays @ camera_axes(pitch_deg, roll_deg).T  # camera z = 1, so t is the z-depth
    origin = np.array([0.0, 0.0, HEIGHT])
    with np.errstate(divide="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -HEIGHT / dirs[:, 2], np.inf)
    t_box = slab_hit(origin, dirs, BOX_LO, BOX_HI)
    t = np.minimum(t_floor, t_box)
    labels = np.where(t_box < t_floor, BOX, FLOOR)
    labels[~(t <= MAX_RANGE)] = NONE
    depth = np.where(labels == NONE, 0.0, t)
    hits = origin + np.where(labels[:, None] == NONE, 0.0, t[:, None]) * dirs
    return (depth.reshape(rows.shape).astype(np.float32), labels.reshape(rows.shape),
            hits.reshape(*rows.shape, 3))


def run_front_end(depth: np.ndarray, labels: np.ndarray):
    floor_points = backproject(depth, K, mask=labels == FLOOR)
    sample = voxel_downsample(floor_points, 0.05)
    plane, inliers = fit_plane_ransac(sample, trials=200, normal_prior=(0.0, -1.0, 0.0),
                                      max_angle_deg=30.0)
    frame = align_to_floor(plane)
    return plane, inliers, frame


@pytest.fixture(scope="module", params=[(15.0, 0.0), (15.0, 5.0)], ids=["pitch15", "roll5"])
def scene(request):
    pitch, roll = request.param
    depth, labels, hits = render(pitch, roll)
    plane, inliers, frame = run_front_end(depth, labels)
    return {"pitch": pitch, "roll": roll, "depth": depth, "labels": labels, "hits": hits,
            "plane": plane, "inliers": inliers, "frame": frame}


# ------------------------------------------------------------- rendered scenes
def test_renderer_sanity(scene):
    # independent of the code under test: with roll 0 the floor in the image's centre row
    # lies at z-depth h / sin(pitch) (column 300: left of the box)
    depth, labels = scene["depth"], scene["labels"]
    assert (labels == BOX).sum() > 1000 and (labels == FLOOR).sum() > 100_000
    if scene["roll"] == 0.0:
        assert depth[240, 300] == pytest.approx(HEIGHT / math.sin(math.radians(15.0)), rel=1e-6)


def test_floor_plane_recovered(scene):
    frame, plane = scene["frame"], scene["plane"]
    true_up = camera_axes(scene["pitch"], scene["roll"]).T @ np.array([0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(np.clip(frame.normal_camera @ true_up, -1.0, 1.0)))
    assert angle < 1.0
    assert abs(frame.camera_height_m - HEIGHT) < 0.02
    assert plane.offset > 0 and plane.normal @ true_up > 0  # oriented towards the camera
    assert scene["inliers"].mean() > 0.99
    assert frame.pitch_deg == pytest.approx(scene["pitch"], abs=0.5)
    assert frame.roll_deg == pytest.approx(scene["roll"], abs=0.5)


def test_floor_plane_recovered_from_noisy_mislabelled_depth(scene):
    # 1 % depth noise, and the box's pixels wrongly labelled floor: RANSAC must ignore them
    rng = np.random.default_rng(7)
    depth, labels = scene["depth"], scene["labels"]
    noisy = (depth * (1.0 + 0.01 * rng.standard_normal(depth.shape))).astype(np.float32)
    _, inliers, frame = run_front_end(noisy, np.where(labels == BOX, FLOOR, labels))
    true_up = camera_axes(scene["pitch"], scene["roll"]).T @ np.array([0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(np.clip(frame.normal_camera @ true_up, -1.0, 1.0)))
    assert angle < 1.0
    assert abs(frame.camera_height_m - HEIGHT) < 0.02
    assert 0.6 < inliers.mean() < 0.99


def test_floor_frame_is_the_world_frame(scene):
    # yaw 0: forward = optical axis on the floor = world +y, so floor frame = world frame
    depth, labels, hits, frame = scene["depth"], scene["labels"], scene["hits"], scene["frame"]
    points, (rows, cols) = backproject(depth, K, mask=labels != NONE, return_pixels=True)
    floor_frame_points = frame.to_floor(points)
    assert np.abs(floor_frame_points - hits[rows, cols]).max() < 0.01
    rotation = frame.rotation
    assert np.allclose(rotation @ rotation.T, np.eye(3)) and np.linalg.det(rotation) > 0
    assert rotation[0] @ np.array([1.0, 0.0, 0.0]) > 0.9  # camera +X projects to +right
    assert np.allclose(frame.forward, [0.0, 1.0])
    assert np.allclose(frame.to_floor(np.zeros((1, 3))), [[0.0, 0.0, frame.camera_height_m]])


def cell_of(x_m: float, y_m: float) -> tuple[int, int]:
    """Hand-applied grid rule (SPEC §1)."""
    return math.floor(192.5 - y_m * 25.6), math.floor(128.5 + x_m * 25.6)


def test_bev_maps_of_the_box_scene(scene):
    depth, labels, frame = scene["depth"], scene["labels"], scene["frame"]
    floor = frame.to_floor(backproject(depth, K, mask=labels == FLOOR))
    obstacle = frame.to_floor(backproject(depth, K, mask=labels == BOX))
    bev = rasterise(floor, obstacle, BEVConfig())
    f_obs, footprint, valid, unobserved = (bev.observed_floor, bev.footprint, bev.valid,
                                           bev.unobserved)
    assert not (f_obs & ~footprint).any() and not (footprint & ~valid).any()
    assert np.array_equal(unobserved, valid & ~footprint)
    # box footprint (cells well inside it): observed, not floor
    for x in np.arange(0.05, 0.56, 0.1):
        for y in np.arange(2.25, 2.76, 0.1):
            cell = cell_of(x, y)
            assert footprint[cell] and not f_obs[cell] and bev.obstacle[cell], (x, y)
    # floor in front of the box is observed floor
    for x, y in [(0.0, 2.0), (-0.5, 2.0), (0.3, 1.5), (0.0, 1.2)]:
        assert f_obs[cell_of(x, y)], (x, y)
    # the box's shadow, behind the camera, outside the horizontal FOV: unobserved
    for x, y in [(0.3, 3.5), (0.3, 4.5), (0.15, 3.2), (0.6, 5.0)]:
        assert unobserved[cell_of(x, y)], ("shadow", x, y)
    for x, y in [(0.0, -1.0), (2.0, -0.5), (-3.0, -2.0)]:
        assert unobserved[cell_of(x, y)], ("behind", x, y)
    for x, y in [(-4.0, 1.0), (4.0, 1.5), (-3.0, 0.5)]:
        assert unobserved[cell_of(x, y)], ("outside FOV", x, y)
    # floor nearer than the lowest ray (1.25 / tan(15 + 36.87 deg) = 0.98 m) is unseen
    assert unobserved[cell_of(0.0, 0.7)]


def test_bev_matches_a_per_cell_visibility_reference(scene):
    """Brute force: a floor cell is visible iff its centre projects into the image, within
    range, with the camera-to-centre segment clear of the box (and not under the box)."""
    depth, labels, frame = scene["depth"], scene["labels"], scene["frame"]
    floor = frame.to_floor(backproject(depth, K, mask=labels == FLOOR))
    obstacle = frame.to_floor(backproject(depth, K, mask=labels == BOX))
    bev = rasterise(floor, obstacle, BEVConfig(range_m=5.0))

    rows, cols = np.mgrid[0:256, 0:256]
    centres = np.stack([(cols - 128) / 25.6, (192 - rows) / 25.6, np.zeros(rows.shape)],
                       axis=-1).reshape(-1, 3)
    origin = np.array([0.0, 0.0, HEIGHT])
    camera = (centres - origin) @ camera_axes(scene["pitch"], scene["roll"])  # world->camera
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * camera[:, 0] / camera[:, 2] + K.cx
        v = K.fy * camera[:, 1] / camera[:, 2] + K.cy
    in_image = (camera[:, 2] > 0) & (u >= -0.5) & (u < K.width - 0.5) & (v >= -0.5) & (
        v < K.height - 0.5)
    blocked = slab_hit(origin, centres - origin, BOX_LO, BOX_HI) < 1.0
    under_box = np.all((centres[:, :2] >= BOX_LO[:2]) & (centres[:, :2] <= BOX_HI[:2]), axis=1)
    reference = (in_image & ~blocked & ~under_box).reshape(256, 256) & bev.valid
    intersection = (reference & bev.observed_floor).sum()
    union = (reference | bev.observed_floor).sum()
    # the disagreements are cells straddling the FOV and shadow edges (partly visible)
    assert intersection / union > 0.96


# ------------------------------------------------------------- hand-worked cases
def test_intrinsics_from_fov_and_scaling():
    k = Intrinsics.from_fov(640, 480, 90.0)
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((320.0, 320.0, 320.0, 240.0))
    assert k.vertical_fov_deg == pytest.approx(2 * math.degrees(math.atan(0.75)))
    half = k.scaled(320, 240)
    # pixel edges map to pixel edges: (u + 0.5) halves
    assert (half.fx, half.cx, half.cy) == pytest.approx((160.0, 159.75, 119.75))
    back = half.scaled(640, 480)
    assert (back.fx, back.cx, back.cy) == pytest.approx((k.fx, k.cx, k.cy))
    assert Intrinsics(**k.to_dict()).to_dict() == k.to_dict()
    assert Intrinsics.from_focal(100, 50, 80.0).to_dict() == {
        "fx": 80.0, "fy": 80.0, "cx": 50.0, "cy": 25.0, "width": 100, "height": 50}


@pytest.mark.parametrize("field, kwargs", [
    ("fx", {"fx": 0.0}), ("fy", {"fy": -1.0}), ("fx", {"fx": math.inf}),
    ("cx", {"cx": math.nan}), ("width", {"width": 0}), ("height", {"height": 2.5}),
])
def test_intrinsics_validation_names_the_field(field, kwargs):
    arguments = {"fx": 320.0, "fy": 320.0, "cx": 320.0, "cy": 240.0, "width": 640,
                 "height": 480, **kwargs}
    with pytest.raises(ValueError, match=field):
        Intrinsics(**arguments)


def test_backproject_hand_worked_pixel():
    depth = np.zeros((480, 640), dtype=np.float32)
    depth[100, 480] = 2.0  # X = (480 - 320) 2 / 320 = 1, Y = (100 - 240) 2 / 320 = -0.875
    depth[10, 10] = np.nan
    depth[20, 20] = -1.0
    depth[30, 30] = 4.0
    points, (rows, cols) = backproject(depth, K, return_pixels=True)
    assert points.dtype == np.float64 and points.shape == (2, 3)
    assert rows.tolist() == [30, 100] and cols.tolist() == [30, 480]
    assert points[1] == pytest.approx([1.0, -0.875, 2.0])
    assert points[0] == pytest.approx([(30 - 320) * 4 / 320, (30 - 240) * 4 / 320, 4.0])
    mask = np.zeros((480, 640), dtype=bool)
    mask[100, 480] = True
    assert backproject(depth, K, mask=mask).tolist() == [[1.0, -0.875, 2.0]]
    with pytest.raises(ValueError, match="shape"):
        backproject(depth[:-1], K)


def test_voxel_downsample_means_and_order():
    cloud = np.array([
        [0.15, 0.01, 0.01],   # voxel (1, 0, 0)
        [0.01, 0.02, 0.03],   # voxel (0, 0, 0)
        [0.05, 0.06, 0.07],   # voxel (0, 0, 0)
        [-0.05, 0.0, 0.0],    # voxel (-1, 0, 0)
        [0.02, 0.0, 0.25],    # voxel (0, 0, 2)
    ])
    out = voxel_downsample(cloud, voxel_m=0.1)
    expected = [[-0.05, 0.0, 0.0], [0.03, 0.04, 0.05], [0.02, 0.0, 0.25], [0.15, 0.01, 0.01]]
    assert out == pytest.approx(np.array(expected))
    assert voxel_downsample(cloud[::-1], voxel_m=0.1) == pytest.approx(np.array(expected))
    assert voxel_downsample(np.zeros((0, 3))).shape == (0, 3)


@pytest.mark.parametrize("spread_m", [2.0, 20.0, 2e5])
def test_voxel_downsample_matches_a_dictionary_of_voxels(spread_m):
    # 2 m: one packed sort; 20 m (1.25e11 cells): np.unique on the keys; 2e5 m (1e26
    # cells): the row-wise unique. All against voxels grouped in a Python dict.
    rng = np.random.default_rng(5)
    centres = rng.uniform(-spread_m, spread_m, (40, 3))
    cloud = centres[rng.integers(0, 40, 3000)] + rng.uniform(-0.02, 0.02, (3000, 3))
    voxel_m = 0.004
    groups: dict[tuple, list] = {}
    for point in cloud:
        groups.setdefault(tuple(np.floor(point / voxel_m).astype(int)), []).append(point)
    expected = np.array([np.mean(groups[key], axis=0) for key in sorted(groups)])
    assert voxel_downsample(cloud, voxel_m) == pytest.approx(expected, rel=0, abs=1e-9)


def test_statistical_outliers_hand_worked_rule():
    # 1-NN distances 1, 1, 1, 8: mean 2.75, std (ddof 1) 3.5, so the limit is
    # 2.75 + 1.5 * 3.5 = 8.0 (the far point stays, <=) and 2.75 + 1.0 * 3.5 = 6.25 (it goes)
    line = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [10.0, 0, 0]])
    assert remove_statistical_outliers(line, neighbours=1, std_ratio=1.5).all()
    assert remove_statistical_outliers(line, neighbours=1, std_ratio=1.0).tolist() == [
        True, True, True, False]


def test_mean_neighbour_distance_matches_brute_force():
    # clustered points with exact duplicates, against all pairwise distances sorted
    rng = np.random.default_rng(3)
    centres = rng.uniform(-2.0, 2.0, (6, 3))
    cloud = centres[rng.integers(0, 6, 400)] + rng.normal(0.0, 0.05, (400, 3))
    cloud[10] = cloud[11]
    pairwise = np.linalg.norm(cloud[:, None] - cloud[None], axis=2)
    np.fill_diagonal(pairwise, np.inf)
    for k in (1, 7, 30):
        expected = np.sort(pairwise, axis=1)[:, :k].mean(axis=1)
        assert mean_neighbour_distance(cloud, k) == pytest.approx(expected, rel=1e-12, abs=0)


def test_statistical_outliers_drop_a_far_point_from_a_patch():
    grid = np.stack(np.meshgrid(np.arange(20) * 0.01, np.arange(20) * 0.01), -1).reshape(-1, 2)
    patch = np.column_stack([grid, np.full(len(grid), 1.25)])
    keep = remove_statistical_outliers(np.vstack([patch, [[3.0, -2.0, 5.0]]]))
    assert keep[:-1].all() and not keep[-1]


def plane_patch(normal_axis: int, value: float, extent: tuple, count: int, rng) -> np.ndarray:
    others = [axis for axis in range(3) if axis != normal_axis]
    points = np.empty((count, 3))
    points[:, normal_axis] = value + rng.normal(0.0, 0.005, count)
    for axis, (lo, hi) in zip(others, extent, strict=True):
        points[:, axis] = rng.uniform(lo, hi, count)
    return points


def test_ransac_prior_ignores_a_larger_wall():
    rng = np.random.default_rng(1)
    floor = plane_patch(1, 1.25, ((-1.0, 1.0), (1.0, 3.0)), 600, rng)   # y = 1.25 (below)
    wall = plane_patch(2, 3.0, ((-2.0, 2.0), (-1.5, 1.25)), 1500, rng)  # z = 3 (ahead)
    points = np.vstack([floor, wall])
    plane, inliers = fit_plane_ransac(points, trials=300, threshold_m=0.03)
    assert abs(plane.normal[2]) > 0.99 and plane.offset == pytest.approx(3.0, abs=0.01)
    plane, inliers = fit_plane_ransac(points, trials=300, threshold_m=0.03,
                                      normal_prior=(0.0, -1.0, 0.0), max_angle_deg=30.0)
    assert plane.normal == pytest.approx([0.0, -1.0, 0.0], abs=0.01)
    assert plane.offset == pytest.approx(1.25, abs=0.005)
    assert inliers[:600].mean() > 0.99 and inliers[600:].mean() < 0.05
    again, _ = fit_plane_ransac(points, trials=300, threshold_m=0.03,
                                normal_prior=(0.0, -1.0, 0.0), max_angle_deg=30.0)
    assert np.array_equal(again.normal, plane.normal)  # default rng: seed 0


def test_ransac_scored_on_a_subset_finds_the_plane_the_full_count_finds():
    rng = np.random.default_rng(2)
    floor = plane_patch(1, 1.25, ((-2.0, 2.0), (0.5, 4.0)), 12000, rng)
    clutter = rng.uniform((-2.0, -1.0, 0.5), (2.0, 1.2, 4.0), (4000, 3))
    points = np.vstack([floor, clutter])
    full, full_inliers = fit_plane_ransac(points, trials=200, threshold_m=0.03,
                                          score_points=None)
    subset, subset_inliers = fit_plane_ransac(points, trials=200, threshold_m=0.03,
                                              score_points=1024)
    assert subset.normal @ full.normal > np.cos(np.radians(0.2))
    assert subset.offset == pytest.approx(full.offset, abs=0.002)
    # the winner's inliers are counted on every point, not on the subset
    assert subset_inliers.shape == (16000,) and subset_inliers[:12000].mean() > 0.99
    assert (subset_inliers != full_inliers).mean() < 0.005
    with pytest.raises(ValueError, match="score_points"):
        fit_plane_ransac(points, score_points=2)


def test_ransac_trials_needed_hand_worked():
    # w = 0.5, p = 0.99: log(0.01) / log(1 - 0.125) = -4.60517 / -0.133531 = 34.487
    assert ransac_trials_needed(0.5, 0.99) == pytest.approx(34.487, abs=1e-3)
    assert ransac_trials_needed(1.0, 0.99) == 0.0
    assert ransac_trials_needed(0.0, 0.99) == math.inf
    assert ransac_trials_needed(0.9, 1.0) == math.inf


def draws_after(trial_batches: list[int], count: int, seed: int) -> float:
    # the generator's next number after RANSAC drew these batches of triples
    generator = np.random.default_rng(seed)
    for size in trial_batches:
        generator.integers(0, count, size=(size, 3))
    return float(generator.random())


def test_ransac_stops_early_on_a_clean_plane_and_not_on_a_cluttered_cloud():
    rng = np.random.default_rng(4)
    floor = plane_patch(1, 1.25, ((-2.0, 2.0), (0.5, 4.0)), 2000, rng)
    generator = np.random.default_rng(9)
    plane, inliers = fit_plane_ransac(floor, trials=1000, threshold_m=0.03, rng=generator,
                                      score_points=None)
    # every point is an inlier, so ~1 trial is needed: only the first batch of 32 is drawn
    assert inliers.all() and plane.offset == pytest.approx(1.25, abs=0.002)
    assert generator.random() == draws_after([32], len(floor), 9)

    # a 10 % plane in clutter needs more than 1000 trials at this confidence: all run,
    # exactly as with the early stop off
    clutter = rng.uniform((-2.0, -1.0, 0.5), (2.0, 1.2, 4.0), (18000, 3))
    cloud = np.vstack([floor, clutter])
    stopping, never = np.random.default_rng(9), np.random.default_rng(9)
    first, _ = fit_plane_ransac(cloud, trials=300, threshold_m=0.03, rng=stopping)
    second, _ = fit_plane_ransac(cloud, trials=300, threshold_m=0.03, rng=never,
                                 probability=1.0)
    assert stopping.random() == never.random()
    assert first.normal @ second.normal == pytest.approx(1.0)
    with pytest.raises(ValueError, match="probability"):
        fit_plane_ransac(floor, probability=0.0)


def test_degenerate_plane_inputs_are_rejected():
    with pytest.raises(FrontEndError, match="frame rejected: only 2 points"):
        fit_plane_ransac(np.zeros((2, 3)))
    line = np.outer(np.linspace(0.0, 1.0, 50), [1.0, 2.0, 3.0])
    with pytest.raises(FrontEndError, match="one line") as caught:
        fit_plane_ransac(line)
    assert isinstance(caught.value, ValueError) and "one line" in caught.value.reason
    with pytest.raises(FrontEndError, match="one line"):
        refine_plane_svd(line)
    wall = plane_patch(2, 3.0, ((-1.0, 1.0), (-1.0, 1.0)), 200, np.random.default_rng(0))
    with pytest.raises(FrontEndError, match="expected floor normal"):
        fit_plane_ransac(wall, trials=50, normal_prior=(0.0, -1.0, 0.0), max_angle_deg=20.0)


def test_refine_plane_svd_is_oriented_towards_the_camera():
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(1, 3, 5)), -1).reshape(-1, 2)
    points = np.column_stack([grid[:, 0], np.full(25, 1.25), grid[:, 1]])  # floor y = 1.25
    plane = refine_plane_svd(points)
    assert plane.normal == pytest.approx([0.0, -1.0, 0.0]) and plane.offset == pytest.approx(1.25)
    assert plane.signed_distance(np.zeros((1, 3)))[0] == pytest.approx(1.25)


def test_align_to_floor_level_camera_by_hand():
    # level camera: floor y = 1.25; stored with the "wrong" orientation on purpose
    frame = align_to_floor(Plane(np.array([0.0, 1.0, 0.0]), -1.25))
    assert frame.camera_height_m == pytest.approx(1.25)
    assert frame.rotation == pytest.approx(np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]))
    # a floor point 1 m right, 2 m ahead: camera (1, 1.25, 2) -> floor (1, 2, 0)
    assert frame.to_floor(np.array([[1.0, 1.25, 2.0]])) == pytest.approx(np.array([[1, 2, 0.0]]))
    assert frame.pitch_deg == pytest.approx(0.0) and frame.roll_deg == pytest.approx(0.0)


def test_align_to_floor_rejections():
    with pytest.raises(FrontEndError, match="camera looks along the floor normal"):
        align_to_floor(Plane(np.array([0.0, 0.0, -1.0]), 1.25))  # looking straight down
    tilted = np.array([0.0, -math.sin(math.radians(3.0)), -math.cos(math.radians(3.0))])
    with pytest.raises(FrontEndError, match="camera looks along the floor normal"):
        align_to_floor(Plane(tilted, 1.25))  # 87 deg pitch
    with pytest.raises(FrontEndError, match="floor plane is not below the camera"):
        align_to_floor(Plane(np.array([0.0, 1.0, 0.0]), 1.0))  # the plane y = -1: a ceiling


def test_the_depth_rule_keeps_far_points_that_are_sparse_only_by_depth():
    """Points as a camera samples a surface: rows at depths z growing by 1 % and, in a
    row, a spacing of 0.01 z (fixed angles between pixels), so the neighbourhood of every
    point is the same up to the scale z. The plain rule sees the far points as isolated;
    divided by depth, every point's neighbour distance is the same. One point 0.5 m off the
    surface near the camera is an outlier under both rules."""
    rows, z = [], 1.0
    while z < 8.0:
        rows += [(i * 0.01 * z, 1.25, z) for i in range(-10, 11)]
        z *= 1.01
    points = np.array([*rows, (0.0, 0.75, 1.5)])
    far = points[:, 2] > 6.0
    plain = remove_statistical_outliers(points, 10, 1.5, "paper")
    scaled = remove_statistical_outliers(points, 10, 1.5, "depth")
    assert plain[:-1][far[:-1]].mean() < 0.5  # the plain rule drops most far surface points
    assert not plain[-1]
    assert scaled[:-1].all() and not scaled[-1]  # the depth rule keeps the surface only
    with pytest.raises(ValueError, match="outlier rule"):
        remove_statistical_outliers(points, 10, 1.5, "median")
