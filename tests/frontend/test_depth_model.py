"""Depth Pro wrapper, checked on a tiny randomly initialised network saved to disk.

The expected outputs are computed here from the network's raw output with the published
post-processing rule (Apple's ``DepthPro.infer``, transformers'
``post_process_depth_estimation``), independently of the code under test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from flatlands.errors import FlatLandsDataError
from flatlands.frontend import DepthProEstimator, Intrinsics
from flatlands.frontend.depth_model import depth_pro_input_size

transformers = pytest.importorskip("transformers")

HEIGHT, WIDTH = 48, 64
FOV_DEG = 55.0  # the tiny network's field-of-view output, set through its last bias


def tiny_config(use_fov_model: bool = True):
    encoder = dict(model_type="dinov2", hidden_size=16, num_hidden_layers=2,
                   num_attention_heads=2, intermediate_size=32, patch_size=4, image_size=16)
    return transformers.DepthProConfig(
        patch_size=16, fusion_hidden_size=16, intermediate_hook_ids=[1, 0],
        intermediate_feature_dims=[8, 8], scaled_images_ratios=[0.5, 1.0],
        scaled_images_overlap_ratios=[0.0, 0.25], scaled_images_feature_dims=[16, 16],
        merge_padding_value=1, use_fov_model=use_fov_model, num_fov_head_layers=1,
        image_model_config=dict(encoder), patch_model_config=dict(encoder),
        fov_model_config=dict(encoder),
    )


def save_tiny(folder, use_fov_model: bool = True):
    torch.manual_seed(0)
    model = transformers.DepthProForDepthEstimation(tiny_config(use_fov_model)).eval()
    with torch.no_grad():
        # the depth head ends in ReLU(conv(ReLU(.))): positive weights and bias keep every
        # pixel's inverse depth > 0, so no pixel is clamped
        model.head.layers[-2].weight.abs_()
        model.head.layers[-2].bias.fill_(0.5)
        if use_fov_model:
            last = model.fov_model.head.layers[-1]
            last.weight.zero_()
            last.bias.fill_(FOV_DEG)
    model.save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def fov_folder(tmp_path_factory):
    return save_tiny(tmp_path_factory.mktemp("depth_pro_fov"))


@pytest.fixture(scope="module")
def rgb():
    return np.random.default_rng(1).integers(0, 256, size=(HEIGHT, WIDTH, 3), dtype=np.uint8)


def hand_preprocess(rgb: np.ndarray, size, mean=0.5, std=0.5) -> torch.Tensor:
    """DepthProImageProcessor's recipe: /255, normalise, then bilinear resize without
    antialiasing (its ``_preprocess``; the processor itself needs torchvision)."""
    x = torch.tensor(rgb, dtype=torch.float64).permute(2, 0, 1)[None] / 255.0
    mean = torch.tensor(mean, dtype=torch.float64).reshape(-1, 1, 1)
    std = torch.tensor(std, dtype=torch.float64).reshape(-1, 1, 1)
    x = (x - mean) / std
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False).float()


def raw_output(folder, pixel_values):
    model = transformers.DepthProForDepthEstimation.from_pretrained(
        folder, local_files_only=True
    ).eval()
    with torch.no_grad():
        return model(pixel_values=pixel_values)


def test_input_size_from_config():
    # the released model: 384-pixel patches, ratios (0.25, 0.5, 1) -> 1536 x 1536
    assert depth_pro_input_size(transformers.DepthProConfig()) == (1536, 1536)
    assert depth_pro_input_size(tiny_config()) == (32, 32)


def test_preprocessing_matches_the_processor_recipe(fov_folder, rgb):
    estimator = DepthProEstimator.from_folder(fov_folder)
    assert estimator.input_size == (32, 32)
    pixel_values = estimator.preprocess(rgb)
    assert pixel_values.dtype == torch.float32 and pixel_values.shape == (1, 3, 32, 32)
    torch.testing.assert_close(pixel_values, hand_preprocess(rgb, (32, 32)), atol=1e-6, rtol=0)


def test_preprocessing_matches_transformers_processor(fov_folder, rgb):
    pytest.importorskip("torchvision")  # DepthProImageProcessor needs it
    processor = transformers.DepthProImageProcessor(size={"height": 32, "width": 32})
    expected = processor(images=rgb, return_tensors="pt").pixel_values
    estimator = DepthProEstimator.from_folder(fov_folder)
    torch.testing.assert_close(estimator.preprocess(rgb), expected, atol=1e-5, rtol=0)


def test_preprocessor_config_overrides(tmp_path, rgb):
    folder = save_tiny(tmp_path / "model")
    settings = {"size": {"height": 64, "width": 64}, "image_mean": [0.4, 0.5, 0.6],
                "image_std": [0.2, 0.25, 0.3]}
    (folder / "preprocessor_config.json").write_text(json.dumps(settings))
    estimator = DepthProEstimator.from_folder(folder)
    assert estimator.input_size == (64, 64)
    expected = hand_preprocess(rgb, (64, 64), settings["image_mean"], settings["image_std"])
    torch.testing.assert_close(estimator.preprocess(rgb), expected, atol=1e-6, rtol=0)


def test_depth_with_intrinsics_follows_the_post_processing_rule(fov_folder, rgb):
    intrinsics = Intrinsics(fx=70.0, fy=72.0, cx=31.0, cy=25.0, width=WIDTH, height=HEIGHT)
    estimator = DepthProEstimator.from_folder(fov_folder)
    estimate = estimator.estimate(rgb, intrinsics)
    assert estimate.depth_m.dtype == np.float32 and estimate.depth_m.shape == (HEIGHT, WIDTH)
    assert np.isfinite(estimate.depth_m).all() and (estimate.depth_m > 0).all()
    assert estimate.intrinsics == intrinsics and estimate.focal_px == 70.0

    # the network on the same input (the pre-processing is checked separately)
    output = raw_output(fov_folder, estimator.preprocess(rgb))
    inverse = output.predicted_depth[:, None] * WIDTH / 70.0
    inverse = F.interpolate(inverse, size=(HEIGHT, WIDTH), mode="bilinear", align_corners=False)
    expected = (1.0 / inverse.clamp(1e-4, 1e4))[0, 0].numpy()
    np.testing.assert_allclose(estimate.depth_m, expected, rtol=1e-5)
    assert estimate.field_of_view_deg == pytest.approx(float(output.field_of_view[0]))
    # a non-trivial map, the clamp out of play
    assert estimate.depth_m.max() < 1e3 and np.ptp(estimate.depth_m) > 0


def test_depth_without_intrinsics_uses_the_field_of_view(fov_folder, rgb):
    estimator = DepthProEstimator.from_folder(fov_folder)
    estimate = estimator.estimate(rgb)
    # the network on the same input (the pre-processing is checked separately)
    output = raw_output(fov_folder, estimator.preprocess(rgb))
    fov = float(output.field_of_view[0])
    assert fov == pytest.approx(FOV_DEG, abs=1e-4)
    focal = 0.5 * WIDTH / math.tan(math.radians(fov) / 2)
    assert estimate.field_of_view_deg == pytest.approx(fov)
    assert estimate.focal_px == pytest.approx(focal)
    k = estimate.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((focal, focal, WIDTH / 2, HEIGHT / 2))
    assert (k.width, k.height) == (WIDTH, HEIGHT)

    inverse = output.predicted_depth[:, None] * WIDTH / focal
    inverse = F.interpolate(inverse, size=(HEIGHT, WIDTH), mode="bilinear", align_corners=False)
    expected = (1.0 / inverse.clamp(1e-4, 1e4))[0, 0].numpy()
    np.testing.assert_allclose(estimate.depth_m, expected, rtol=1e-5)


def test_no_fov_head_needs_intrinsics(tmp_path, rgb):
    folder = save_tiny(tmp_path / "no_fov", use_fov_model=False)
    estimator = DepthProEstimator.from_folder(folder)
    assert not estimator.has_fov_head
    with pytest.raises(FlatLandsDataError, match="needs --intrinsics") as error:
        estimator.estimate(rgb)
    assert error.value.where == str(folder)
    estimate = estimator.estimate(rgb, Intrinsics.from_focal(WIDTH, HEIGHT, 60.0))
    assert estimate.field_of_view_deg is None and estimate.depth_m.shape == (HEIGHT, WIDTH)


def test_intrinsics_of_another_size_are_refused(fov_folder, rgb):
    with pytest.raises(FlatLandsDataError, match="64 x 48"):
        DepthProEstimator.from_folder(fov_folder).estimate(
            rgb, Intrinsics.from_focal(640, 480, 500.0)
        )


def test_missing_or_incomplete_folders_are_refused(tmp_path):
    for folder in (tmp_path / "absent", tmp_path):
        with pytest.raises(FlatLandsDataError, match="no Depth Pro model") as error:
            DepthProEstimator.from_folder(folder)
        assert error.value.where == str(folder)
    # a hub id offline (HF_HUB_OFFLINE=1, conftest) with nothing cached: named, with the fix
    with pytest.raises(FlatLandsDataError, match="cannot get the Depth Pro model") as error:
        DepthProEstimator.from_folder("apple/DepthPro-hf-not-cached")
    assert error.value.where == "hub model apple/DepthPro-hf-not-cached"
    assert "huggingface-cli download apple/DepthPro-hf-not-cached" in str(error.value)
    (tmp_path / "config.json").write_text(tiny_config().to_json_string())
    with pytest.raises(FlatLandsDataError, match="no weight file"):
        DepthProEstimator.from_folder(tmp_path)


def test_another_model_type_is_refused(tmp_path):
    torch.manual_seed(0)
    config = transformers.SegformerConfig(num_encoder_blocks=1, depths=[1], sr_ratios=[1],
                                          hidden_sizes=[8], patch_sizes=[3], strides=[2],
                                          num_attention_heads=[1], mlp_ratios=[1],
                                          decoder_hidden_size=8)
    transformers.SegformerForSemanticSegmentation(config).save_pretrained(tmp_path)
    with pytest.raises(FlatLandsDataError, match="'segformer' model"):
        DepthProEstimator.from_folder(tmp_path)
