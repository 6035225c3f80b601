"""`flatlands complete` end to end through the project's loaders of tiny random Depth Pro and
SegFormer models: Depth Pro gives the intrinsics (its field-of-view head), SegFormer the
floor; the depth of a floor plane rendered with those intrinsics must give back the camera."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from flatlands.cli import main

from .test_depth_model import FOV_DEG, save_tiny
from .test_segmentation import LABELS, save_tiny_segformer

transformers = pytest.importorskip("transformers")

WIDTH, HEIGHT = 160, 120
CAMERA_HEIGHT_M, PITCH_DEG = 1.25, 15.0


def floor_depth() -> np.ndarray:
    """z-depth of a floor 1.25 m below a camera pitched down 15 deg, pinhole with the focal
    length of the tiny Depth Pro's field of view and the principal point at (W/2, H/2)."""
    focal = 0.5 * WIDTH / math.tan(math.radians(FOV_DEG) / 2)
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    pitch = math.radians(PITCH_DEG)
    up = np.array([0.0, -math.cos(pitch), -math.sin(pitch)])  # world up in the camera frame
    rays = np.stack([(cols - WIDTH / 2) / focal, (rows - HEIGHT / 2) / focal,
                     np.ones_like(rows)], axis=-1)
    towards_up = rays @ up
    depth = np.where(towards_up < 0, -CAMERA_HEIGHT_M / np.minimum(towards_up, -1e-9), 0.0)
    return np.where(depth <= 10.0, depth, 0.0).astype(np.float32)


def test_complete_runs_through_the_tiny_depth_pro_and_segformer_loaders(tmp_path, capsys):
    depth_model = save_tiny(tmp_path / "depth_pro")
    segformer = save_tiny_segformer(tmp_path / "segformer")
    floor_id = next(i for i, label in LABELS.items() if label == "floor")
    model = transformers.SegformerForSemanticSegmentation.from_pretrained(segformer)
    with torch.no_grad():  # every pixel's argmax becomes the floor class
        model.decode_head.classifier.bias[floor_id] = 100.0
    model.save_pretrained(segformer)
    image, depth = tmp_path / "frame.png", tmp_path / "frame_depth.npy"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3),
                                                      dtype=np.uint8)).save(image)
    np.save(depth, floor_depth())
    out = tmp_path / "out"
    assert main(["complete", str(image), "--depth", str(depth), "--depth-model",
                 str(depth_model), "--floor", "segformer", "--seg-model", str(segformer),
                 "--method", "all_floor", "--samples", "2", "--out", str(out), "--device",
                 "cpu", "--quiet"]) == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    focal = 0.5 * WIDTH / math.tan(math.radians(FOV_DEG) / 2)
    assert summary["intrinsics"]["fx"] == pytest.approx(focal, rel=1e-4)  # from the FOV head
    assert summary["camera_height_m"] == pytest.approx(CAMERA_HEIGHT_M, abs=0.02)
    assert summary["pitch_deg"] == pytest.approx(PITCH_DEG, abs=1.0)
    observed = np.array(Image.open(out / "observed_floor.png")) > 127
    sample = np.array(Image.open(out / "sample_1.png")) > 127
    assert observed.shape == (256, 256) and observed.sum() > 500
    assert sample.all()  # all_floor, clamped to the evidence (which is floor where seen)
