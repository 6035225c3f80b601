"""The front-end pipeline, checked on a frame whose answer is known and on real frames.

The synthetic frame: a camera 1.25 m above a plane floor, pitched down 15 deg, with a
0.6 x 0.6 x 0.7 m box 2.5 m ahead, rendered by an exact per-pixel ray caster written here
(world frame = the expected floor frame: x right, y forward, z up). Its floor mask is the
analytic one: the pixels whose ray hits the floor.
"""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from flatlands.frontend import pipeline
from flatlands.frontend.bev import BEVConfig
from flatlands.frontend.depth_io import load_depth
from flatlands.frontend.geometry import Plane, backproject
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.pipeline import STAGES, FrontEndConfig, observe_frame
from flatlands.frontend.validity import FrameChecks, FrontEndError

K = Intrinsics(fx=80.0, fy=80.0, cx=80.0, cy=60.0, width=160, height=120)
HEIGHT_M, PITCH_DEG = 1.25, 15.0
BOX_LO = np.array([-0.3, 2.2, 0.0])  # 0.6 x 0.6 x 0.7 m, centred 2.5 m ahead
BOX_HI = np.array([0.3, 2.8, 0.7])
MAX_RANGE_M = 12.0
NYU = Path(__file__).resolve().parents[3] / "shared" / "data" / "rgbd" / "nyu"  # ../shared


# ---------------------------------------------------------------- the ray caster
def camera_axes(pitch_deg: float = PITCH_DEG) -> np.ndarray:
    """(3, 3), columns = camera X, Y, Z in world coordinates (yaw 0, roll 0)."""
    pitch = math.radians(pitch_deg)
    return np.stack([[1.0, 0.0, 0.0],
                     [0.0, -math.sin(pitch), -math.cos(pitch)],
                     [0.0, math.cos(pitch), -math.sin(pitch)]], axis=1)


def render() -> tuple[np.ndarray, np.ndarray]:
    """z-depth float32 (120, 160) (0 = no hit within range) and the analytic floor mask."""
    rows, cols = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(cols - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)],
                    axis=-1).reshape(-1, 3)
    dirs = rays @ camera_axes().T  # camera z = 1, so the ray parameter is the z-depth
    origin = np.array([0.0, 0.0, HEIGHT_M])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -HEIGHT_M / dirs[:, 2], np.inf)
        t1, t2 = (BOX_LO - origin) / dirs, (BOX_HI - origin) / dirs
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    t_box = np.where((near <= far) & (near > 0), near, np.inf)
    t = np.minimum(t_floor, t_box)
    hit = t <= MAX_RANGE_M
    depth = np.where(hit, t, 0.0).reshape(rows.shape).astype(np.float32)
    floor = (hit & (t_floor < t_box)).reshape(rows.shape)
    return depth, floor


DEPTH, FLOOR = render()
RGB = np.random.default_rng(0).integers(0, 256, (K.height, K.width, 3), dtype=np.uint8)
TRUE_UP = camera_axes().T @ np.array([0.0, 0.0, 1.0])  # world up in the camera frame


def cell_of(x_m: float, y_m: float) -> tuple[int, int]:
    """Hand-applied grid rule (SPEC §1)."""
    return math.floor(192.5 - 25.6 * y_m), math.floor(128.5 + 25.6 * x_m)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b),
                                          -1.0, 1.0)))


@pytest.fixture
def analytic_floor(monkeypatch):
    """Every floor mask is the rendered one (the pipeline, not a segmenter, is under test)."""
    monkeypatch.setattr(pipeline, "segment_floor", lambda *args, **kwargs: FLOOR.copy())


# ------------------------------------------------------------------ synthetic frame
def test_renderer_sanity():
    # independent of the code under test: the centre row sees the floor at h / sin(pitch)
    assert DEPTH[60, 20] == pytest.approx(HEIGHT_M / math.sin(math.radians(PITCH_DEG)),
                                          rel=1e-6)
    assert FLOOR.sum() > 5000 and (~FLOOR & (DEPTH > 0)).sum() > 100  # floor and the box
    assert not (DEPTH[:40] > 0).any()  # above the horizon: no hit within range


def test_observe_frame_recovers_the_floor_and_the_box(analytic_floor):
    frame = observe_frame(RGB, DEPTH, K, floor="geometric")
    assert abs(frame.camera_height_m - HEIGHT_M) < 0.02
    assert angle_deg(frame.plane_normal_camera, TRUE_UP) < 1.0
    assert frame.pitch_deg == pytest.approx(PITCH_DEG, abs=0.5)
    assert frame.roll_deg == pytest.approx(0.0, abs=0.5)
    assert frame.inlier_ratio > 0.99
    assert np.array_equal(frame.floor_mask, FLOOR)
    assert frame.floor_pixels == FLOOR.sum()
    assert frame.floor_coverage == pytest.approx(FLOOR.sum() / (120 * 160))
    assert frame.observed_floor_cells == frame.observed_floor.sum() > 0
    f_obs, unobserved, footprint, valid = (frame.observed_floor, frame.unobserved,
                                           frame.footprint, frame.valid)
    assert not (f_obs & ~footprint).any() and not (footprint & ~valid).any()
    assert np.array_equal(unobserved, valid & ~footprint)
    for x, y in [(0.0, 2.0), (-0.6, 2.0), (0.5, 1.5), (-1.0, 3.0)]:
        assert f_obs[cell_of(x, y)], ("floor", x, y)
    # the box top: seen (in strips, one per image row at this resolution), never floor
    box = np.zeros_like(valid)
    (r0, c0), (r1, c1) = cell_of(-0.25, 2.75), cell_of(0.25, 2.25)
    box[r0:r1 + 1, c0:c1 + 1] = True
    assert not (f_obs & box).any() and (footprint & box).sum() > 0.3 * box.sum()
    for x, y in [(0.0, 3.5), (0.1, 4.5)]:
        assert unobserved[cell_of(x, y)], ("box shadow", x, y)
    for x, y in [(0.0, -1.0), (3.0, 0.5), (0.0, 0.5)]:
        # behind, outside the FOV, nearer than the lowest ray (1.25 / tan(51.9 deg) = 0.98)
        assert unobserved[cell_of(x, y)], ("unseen", x, y)
    assert set(frame.timings) == set(STAGES) and min(frame.timings.values()) >= 0
    summary = frame.to_summary()
    json.dumps(summary)
    assert summary["intrinsics"] == K.to_dict()
    assert summary["observed_floor_cells"] == frame.observed_floor_cells


def test_a_given_floor_plane_replaces_the_fit(analytic_floor):
    fitted = observe_frame(RGB, DEPTH, K, floor="geometric")
    true_plane = Plane(TRUE_UP, HEIGHT_M)  # the floor exactly, in camera coordinates
    given = observe_frame(RGB, DEPTH, K, floor="geometric", plane=true_plane)
    assert given.camera_height_m == pytest.approx(HEIGHT_M)
    assert given.pitch_deg == pytest.approx(PITCH_DEG, abs=1e-9)
    assert given.inlier_ratio > 0.99
    # the fit is within 2 cm and 1 degree of the truth: the maps agree but for edge cells
    changed = (given.observed_floor ^ fitted.observed_floor).sum()
    assert changed < 0.02 * fitted.observed_floor.sum()
    # a plane 1 m off misses every floor point
    with pytest.raises(FrontEndError, match="no floor point lies on the given floor plane"):
        observe_frame(RGB, DEPTH, K, floor="geometric", plane=Plane(TRUE_UP, HEIGHT_M + 1))


def test_models_path_matches_given_depth():
    """Depth and intrinsics from a depth model, the mask from a segmenter: the same maps;
    the mask is restricted to valid depth."""
    calls = []

    class DepthModel:
        def estimate(self, rgb, intrinsics=None):
            calls.append(intrinsics)
            return types.SimpleNamespace(depth_m=DEPTH.copy(), intrinsics=K,
                                         field_of_view_deg=90.0, focal_px=80.0)

    class Segmenter:
        def segment(self, rgb):
            assert rgb.shape == (120, 160, 3)
            return FLOOR | (DEPTH == 0)  # the sky labelled floor: it has no depth

    reference = observe_frame(RGB, DEPTH, K, floor="segformer", segmenter=Segmenter())
    estimated = observe_frame(RGB, None, None, floor="segformer", depth_model=DepthModel(),
                              segmenter=Segmenter())
    assert calls == [None]
    assert np.array_equal(estimated.floor_mask, FLOOR)
    assert np.array_equal(estimated.observed_floor, reference.observed_floor)
    assert np.array_equal(estimated.unobserved, reference.unobserved)
    assert estimated.intrinsics == K
    # a given depth without intrinsics: the depth model supplies only the intrinsics
    observe_frame(RGB, DEPTH, None, floor="segformer", depth_model=DepthModel(),
                  segmenter=Segmenter())
    assert calls == [None, None]


def test_geometric_floor_goes_to_the_segmentation_module(monkeypatch):
    """floor='geometric' calls geometric_floor_mask with the config's RANSAC settings."""
    seen = {}

    class GeometricFloorConfig:
        def __init__(self, **kwargs):
            seen["config"] = kwargs

    def geometric_floor_mask(depth, intrinsics, config=None, rng=None, cloud=None):
        seen["rng"], seen["cloud"] = rng, cloud
        return FLOOR.copy(), None

    fake = types.ModuleType("flatlands.frontend.segmentation")
    fake.GeometricFloorConfig = GeometricFloorConfig
    fake.geometric_floor_mask = geometric_floor_mask
    monkeypatch.setitem(sys.modules, "flatlands.frontend.segmentation", fake)
    config = FrontEndConfig(ransac_trials=321, ransac_threshold_m=0.04,
                            ransac_probability=0.999, max_normal_angle_deg=25.0,
                            geometric_voxel_m=0.06, seed=5)
    frame = observe_frame(RGB, DEPTH, K, floor="geometric", config=config)
    assert np.array_equal(frame.floor_mask, FLOOR)
    assert seen["config"] == {"voxel_m": 0.06, "ransac_trials": 321, "threshold_m": 0.04,
                              "probability": 0.999, "max_normal_angle_deg": 25.0}
    assert seen["rng"].integers(1 << 30) == np.random.default_rng(5).integers(1 << 30)
    # the segmenter gets the frame's one back-projection of every valid pixel
    points, (rows, cols) = seen["cloud"]
    depth = DEPTH.astype(np.float32)  # as observe_frame reads it
    assert np.array_equal(points, backproject(depth, K))
    assert np.array_equal(depth[rows, cols], points[:, 2])


def test_range_limits_the_valid_region(analytic_floor):
    frame = observe_frame(RGB, DEPTH, K, config=FrontEndConfig(bev=BEVConfig(range_m=3.0)))
    assert frame.valid[cell_of(0.0, 2.9)] and not frame.valid[cell_of(0.0, 3.1)]
    assert not (frame.observed_floor & ~frame.valid).any()


# ------------------------------------------------------------------ rejections
def mask_patch(monkeypatch, mask: np.ndarray) -> None:
    monkeypatch.setattr(pipeline, "segment_floor", lambda *args, **kwargs: mask.copy())


def test_validity_filter_floor_pixels_and_coverage(monkeypatch):
    few = np.zeros_like(FLOOR)
    few[110, :50] = True
    mask_patch(monkeypatch, few)
    with pytest.raises(FrontEndError, match=r"only 50 floor pixels \(need >= 100\)"):
        observe_frame(RGB, DEPTH, K)
    small = np.zeros_like(FLOOR)
    small[100:110, :50] = True  # 500 / 19200 = 2.6 %
    mask_patch(monkeypatch, small)
    with pytest.raises(FrontEndError, match=r"floor covers 2\.6 % of the image"):
        observe_frame(RGB, DEPTH, K)


def test_validity_filter_inlier_ratio(analytic_floor):
    # most floor pixels get a wrong depth: the plane explains under 60 % of the points
    rng = np.random.default_rng(1)
    noisy = DEPTH * np.where(rng.random(DEPTH.shape) < 0.7,
                             rng.uniform(0.6, 1.4, DEPTH.shape), 1.0).astype(np.float32)
    with pytest.raises(FrontEndError, match=r"RANSAC inlier ratio 0\.\d+ \(need >= 0\.60\)"):
        observe_frame(RGB, noisy, K)


@pytest.mark.parametrize("fill", [0.0, np.nan])
def test_no_valid_depth_is_rejected(analytic_floor, fill):
    with pytest.raises(FrontEndError, match="no valid measurement"):
        observe_frame(RGB, np.full(DEPTH.shape, fill, np.float32), K)


def test_plane_above_the_camera_is_rejected(monkeypatch):
    # the image upside down: the floor becomes a ceiling 1.25 m above the camera
    mask_patch(monkeypatch, FLOOR[::-1])
    with pytest.raises(FrontEndError, match="not below the camera"):
        observe_frame(RGB, DEPTH[::-1].copy(), K)


def test_too_few_floor_points_are_rejected(monkeypatch):
    two = np.zeros_like(FLOOR)
    two[100, 10:12] = True
    mask_patch(monkeypatch, two)
    checks = FrameChecks(min_floor_pixels=0, min_floor_coverage=0.0)
    with pytest.raises(FrontEndError, match="only 2 points to fit the floor plane"):
        observe_frame(RGB, DEPTH, K, config=FrontEndConfig(checks=checks))


def test_inconsistent_inputs_are_value_errors(analytic_floor):
    with pytest.raises(ValueError, match="needs --intrinsics"):
        observe_frame(RGB, DEPTH, None)
    with pytest.raises(ValueError, match="depth map or a depth model"):
        observe_frame(RGB)
    with pytest.raises(ValueError, match="the image is"):
        observe_frame(RGB[:100], DEPTH, K)
    with pytest.raises(ValueError, match="intrinsics are for"):
        observe_frame(RGB, DEPTH, K.scaled(80, 60))
    with pytest.raises(ValueError, match="floor must be one of"):
        observe_frame(RGB, DEPTH, K, floor="magic")
    with pytest.raises(ValueError, match="voxel_m"):
        FrontEndConfig(voxel_m=0.0)
    with pytest.raises(ValueError, match="max_normal_angle_deg"):
        FrontEndConfig(max_normal_angle_deg=90.0)


# ------------------------------------------------------------------ real frames
@pytest.mark.skipif(not NYU.is_dir(), reason=f"NYU sample frames not found at {NYU}")
def test_real_nyu_frames_pass_the_filter():
    from flatlands.frontend.depth_io import load_rgb
    from flatlands.workflows.complete import height_warning

    cameras = json.loads((NYU / "cameras.json").read_text())
    for camera in cameras["frames"]:
        rgb = load_rgb(NYU / camera["rgb"])
        intrinsics = Intrinsics(**{key: camera[key] for key in ("fx", "fy", "cx", "cy",
                                                                  "width", "height")})
        depth = load_depth(NYU / camera["depth"], cameras["depth_scale"],
                           expected_shape=rgb.shape[:2])
        frame = observe_frame(rgb, depth, intrinsics, floor="geometric")
        assert 0.5 <= frame.camera_height_m <= 2.0, camera["rgb"]
        assert height_warning(frame.camera_height_m) is None  # the true scale: no warning
        assert height_warning(frame.camera_height_m / 5) is not None  # TUM's 5000 on mm
        assert frame.observed_floor.any(), camera["rgb"]
        assert frame.inlier_ratio >= 0.6 and frame.floor_coverage >= 0.05
