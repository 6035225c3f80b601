"""Floor segmentation: the floor-label rule, the SegFormer wrapper on a tiny random network
saved to disk, and the geometric segmenter on an analytically ray-cast room."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from flatlands.errors import FlatLandsDataError
from flatlands.frontend import (
    FrontEndError,
    GeometricFloorConfig,
    Intrinsics,
    SegFormerFloorSegmenter,
    fit_plane_ransac,
    floor_class_ids,
    geometric_floor_mask,
    voxel_downsample,
)
from flatlands.frontend.geometry import IMAGE_UP, backproject

LABELS = {0: "wall", 1: "flowerpot", 2: "floor", 3: "ceiling"}
FLOOR_ID = 2


# ---------------------------------------------------------------- floor labels
def test_floor_class_ids_match_the_word_floor():
    ade20k_excerpt = {0: "wall", 3: "floor", 17: "plant", 66: "flower", 125: "pot, flowerpot"}
    assert floor_class_ids(ade20k_excerpt) == (3,)
    assert floor_class_ids({"5": "Floor, flooring", "1": "floor_mat", "2": "flooring"}) == (1, 5)


def test_floor_class_ids_without_floor_names_the_labels():
    with pytest.raises(ValueError, match=r"'wall'.*'flower'"):
        floor_class_ids({0: "wall", 1: "flower"})


# ---------------------------------------------------------------- SegFormer
def transformers():
    """The optional dependency; its tests skip without it (the geometric ones run)."""
    return pytest.importorskip("transformers")


def save_tiny_segformer(folder, id2label=LABELS):
    torch.manual_seed(0)
    config = transformers().SegformerConfig(
        num_encoder_blocks=2, depths=[1, 1], sr_ratios=[2, 1], hidden_sizes=[8, 16],
        patch_sizes=[7, 3], strides=[4, 2], num_attention_heads=[1, 2], mlp_ratios=[2, 2],
        decoder_hidden_size=16, num_labels=len(id2label), id2label=id2label,
        label2id={label: class_id for class_id, label in id2label.items()},
    )
    transformers().SegformerForSemanticSegmentation(config).eval().save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def segformer_folder(tmp_path_factory):
    return save_tiny_segformer(tmp_path_factory.mktemp("segformer"))


@pytest.fixture(scope="module")
def rgb():
    return np.random.default_rng(2).integers(0, 256, size=(48, 64, 3), dtype=np.uint8)


def hand_preprocess(rgb, size, mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225)):
    x = torch.tensor(rgb, dtype=torch.float32).permute(2, 0, 1)[None] / 255.0
    x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
    return (x - torch.tensor(mean).reshape(-1, 1, 1)) / torch.tensor(std).reshape(-1, 1, 1)


def test_segment_is_the_argmax_of_the_upsampled_logits(segformer_folder, rgb):
    segmenter = SegFormerFloorSegmenter.from_folder(segformer_folder)
    assert segmenter.floor_ids == (FLOOR_ID,) and segmenter.input_size == (512, 512)
    pixel_values = segmenter.preprocess(rgb)
    torch.testing.assert_close(pixel_values, hand_preprocess(rgb, (512, 512)),
                               atol=1e-5, rtol=0)

    model = transformers().SegformerForSemanticSegmentation.from_pretrained(
        segformer_folder, local_files_only=True
    ).eval()
    with torch.no_grad():
        logits = model(pixel_values=pixel_values).logits  # (1, 4, 128, 128)
    upsampled = F.interpolate(logits, size=(48, 64), mode="bilinear", align_corners=False)
    labels = upsampled.argmax(dim=1)[0].numpy()

    mask = segmenter.segment(rgb)
    assert mask.dtype == bool and mask.shape == (48, 64)
    np.testing.assert_array_equal(mask, labels == FLOOR_ID)
    # the random network predicts every class somewhere, "flowerpot" (1) is not floor
    assert set(np.unique(labels)) == {0, 1, 2, 3}


def test_preprocessing_matches_the_transformers_processor(tmp_path):
    # at the image's own size the resize is the identity for both, so this checks the
    # scaling and the normalisation against SegformerImageProcessorPil (no torchvision)
    transformers()
    from transformers.models.segformer.image_processing_pil_segformer import (
        SegformerImageProcessorPil,
    )

    folder = save_tiny_segformer(tmp_path / "model")
    (folder / "preprocessor_config.json").write_text(
        json.dumps({"size": {"height": 40, "width": 56}})
    )
    segmenter = SegFormerFloorSegmenter.from_folder(folder)
    assert segmenter.input_size == (40, 56)
    rgb = np.random.default_rng(3).integers(0, 256, size=(40, 56, 3), dtype=np.uint8)
    processor = SegformerImageProcessorPil(size={"height": 40, "width": 56})
    expected = torch.as_tensor(processor(images=rgb, return_tensors="pt").pixel_values)
    torch.testing.assert_close(segmenter.preprocess(rgb), expected.float(), atol=1e-5, rtol=0)


def test_preprocessor_config_overrides_mean_and_std(tmp_path, rgb):
    folder = save_tiny_segformer(tmp_path / "model")
    settings = {"size": {"height": 64, "width": 96}, "image_mean": [0.5, 0.5, 0.5],
                "image_std": [0.5, 0.25, 0.125]}
    (folder / "preprocessor_config.json").write_text(json.dumps(settings))
    segmenter = SegFormerFloorSegmenter.from_folder(folder)
    expected = hand_preprocess(rgb, (64, 96), settings["image_mean"], settings["image_std"])
    torch.testing.assert_close(segmenter.preprocess(rgb), expected, atol=1e-5, rtol=0)


def test_a_model_without_a_floor_label_is_refused(tmp_path):
    folder = save_tiny_segformer(tmp_path / "model", {0: "wall", 1: "flower", 2: "sky"})
    with pytest.raises(FlatLandsDataError, match=r"'wall'.*'flower'.*'sky'") as error:
        SegFormerFloorSegmenter.from_folder(folder)
    assert error.value.where == str(folder)


def test_missing_or_empty_folders_are_refused(tmp_path):
    transformers()
    for folder in (tmp_path / "absent", tmp_path):  # a hub id: test_a_hub_id_offline_...
        with pytest.raises(FlatLandsDataError, match="no SegFormer model") as error:
            SegFormerFloorSegmenter.from_folder(folder)
        assert error.value.where == str(folder)


# ---------------------------------------------------------------- geometric segmenter
# World frame: x right, y forward, z up; floor z = 0, camera at (0, 0, 1.25) looking
# along +y, pitched up 5 deg so the ceiling (z = 2.65, 1.4 m above the camera) fills
# more of the image than the floor. A floor-to-ceiling wall segment and a box stand on the
# floor; the sensor reads nothing beyond 10 m.
K = Intrinsics(fx=80.0, fy=80.0, cx=80.0, cy=60.0, width=160, height=120)
CAMERA_HEIGHT = 1.25
CEILING_HEIGHT = CAMERA_HEIGHT + 1.4
PITCH_UP_DEG = 5.0
MAX_RANGE = 10.0
WALL = (np.array([-3.0, 4.0, 0.0]), np.array([0.0, 4.2, CEILING_HEIGHT]))
BOX = (np.array([0.3, 2.0, 0.0]), np.array([0.9, 2.6, 0.5]))
NONE, FLOOR, CEILING, WALL_ID, BOX_ID = range(5)


def camera_axes(pitch_up_deg: float) -> np.ndarray:
    """(3, 3), columns = camera X, Y (down in the image), Z (optical axis) in world axes."""
    pitch = math.radians(pitch_up_deg)
    x = np.array([1.0, 0.0, 0.0])
    z = np.array([0.0, math.cos(pitch), math.sin(pitch)])
    y = np.cross(z, x)  # completes a right-handed frame: points down when level
    return np.stack([x, y, z], axis=1)


def box_hit(origin, dirs, lo, hi):
    """Ray parameter of the first hit with the box [lo, hi] from outside, inf if none."""
    near = np.full(len(dirs), -np.inf)
    far = np.full(len(dirs), np.inf)
    for axis in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo[axis] - origin[axis]) / dirs[:, axis]
            t2 = (hi[axis] - origin[axis]) / dirs[:, axis]
        near = np.maximum(near, np.minimum(t1, t2))
        far = np.minimum(far, np.maximum(t1, t2))
    return np.where((near <= far) & (near > 0), near, np.inf)


def render_room():
    """z-depth (0 = beyond range) and per-pixel surface labels, exact per pixel centre."""
    axes = camera_axes(PITCH_UP_DEG)
    origin = np.array([0.0, 0.0, CAMERA_HEIGHT])
    rows, cols = np.mgrid[0:K.height, 0:K.width]
    # camera ray with unit z component: its ray parameter is the z-depth
    rays = np.stack([(cols - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)], -1)
    dirs = rays.reshape(-1, 3) @ axes.T
    with np.errstate(divide="ignore"):
        floor = np.where(dirs[:, 2] < 0, -CAMERA_HEIGHT / dirs[:, 2], np.inf)
        ceiling = np.where(dirs[:, 2] > 0, (CEILING_HEIGHT - CAMERA_HEIGHT) / dirs[:, 2], np.inf)
    hits = np.stack([floor, ceiling, box_hit(origin, dirs, *WALL), box_hit(origin, dirs, *BOX)])
    depth, labels = hits.min(axis=0), hits.argmin(axis=0) + FLOOR
    far = depth > MAX_RANGE
    depth[far], labels[far] = 0.0, NONE
    return depth.reshape(K.height, K.width), labels.reshape(K.height, K.width)


def test_geometric_mask_is_the_floor_not_the_larger_ceiling():
    depth, labels = render_room()
    floor = labels == FLOOR
    assert (labels == CEILING).sum() > floor.sum() > 4000
    # the premise: the dominant roughly-horizontal plane is the ceiling, also after the
    # voxel down-sampling, so a plain fit would pick it
    points = voxel_downsample(backproject(depth, K), 0.05)
    dominant, _ = fit_plane_ransac(points, normal_prior=IMAGE_UP, max_angle_deg=30.0)
    assert dominant.offset == pytest.approx(CEILING_HEIGHT - CAMERA_HEIGHT, abs=0.01)

    mask, plane = geometric_floor_mask(depth, K)
    assert mask.dtype == bool and mask.shape == depth.shape
    iou = (mask & floor).sum() / (mask | floor).sum()
    assert iou > 0.97
    assert not (mask & (labels == CEILING)).any()
    # the floor's up in camera axes is the world's +z, seen from the camera
    up = camera_axes(PITCH_UP_DEG).T @ np.array([0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(min(1.0, float(plane.normal @ up))))
    assert angle < 1.0
    assert plane.offset == pytest.approx(CAMERA_HEIGHT, abs=0.02)


def test_geometric_mask_is_reproducible():
    depth, _ = render_room()
    first, _ = geometric_floor_mask(depth, K, rng=5)
    second, _ = geometric_floor_mask(depth, K, GeometricFloorConfig(), rng=5)
    np.testing.assert_array_equal(first, second)


def test_only_a_ceiling_is_rejected():
    # a level camera 1.4 m below an endless ceiling: every row above the horizon sees it
    rows = np.arange(K.height, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        depth = np.where(rows < K.cy, 1.4 * K.fy / (K.cy - rows), 0.0) * np.ones((1, K.width))
    depth[depth > MAX_RANGE] = 0.0
    with pytest.raises(FrontEndError, match="below the camera"):
        geometric_floor_mask(depth, K)


def test_config_is_checked():
    with pytest.raises(ValueError, match="max_normal_angle_deg"):
        GeometricFloorConfig(max_normal_angle_deg=90.0)
    with pytest.raises(ValueError, match="voxel_m"):
        GeometricFloorConfig(voxel_m=0.0)


# ---------------------------------------------------------------- hub ids
def test_a_hub_id_loads_the_snapshot_huggingface_hub_gives(segformer_folder, monkeypatch):
    huggingface_hub = pytest.importorskip("huggingface_hub")
    asked = []

    def snapshot(repo_id, allow_patterns=None, **kwargs):  # what an online machine returns
        asked.append((repo_id, tuple(allow_patterns)))
        return str(segformer_folder)

    monkeypatch.setattr(huggingface_hub, "snapshot_download", snapshot)
    segmenter = SegFormerFloorSegmenter.from_folder("nvidia/segformer-tiny-test")
    assert segmenter.folder == segformer_folder and segmenter.floor_ids == (FLOOR_ID,)
    assert asked[0][0] == "nvidia/segformer-tiny-test"
    assert "*.safetensors" in asked[0][1] and not any("bin" in p for p in asked[0][1])


def test_a_hub_id_offline_is_one_error_naming_it_and_the_way_out(tmp_path, monkeypatch):
    pytest.importorskip("huggingface_hub")
    from flatlands.errors import FlatLandsDataError
    from flatlands.frontend.image_ops import is_hub_id

    assert is_hub_id("apple/DepthPro-hf") and not is_hub_id(str(tmp_path))
    assert not is_hub_id("no_slash") and not is_hub_id("a/b/c")
    with pytest.raises(FlatLandsDataError) as error:  # HF_HUB_OFFLINE=1 (conftest): no cache
        SegFormerFloorSegmenter.from_folder("nvidia/segformer-never-cached-xyz")
    message = str(error.value)
    assert "nvidia/segformer-never-cached-xyz" in message
    assert "huggingface-cli download nvidia/segformer-never-cached-xyz --local-dir" in message
