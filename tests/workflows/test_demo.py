"""``flatlands demo`` (no input at all) and ``flatlands complete`` with no ``--method`` (the
shipped model for camera frames; K = 4 for a sampler, 1 for a deterministic model)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import flatlands.zoo as zoo
from flatlands.cli import main
from flatlands.grid import GRID_SIZE

NYU = Path(__file__).resolve().parents[3] / "shared" / "data" / "rgbd" / "nyu"


def complete_nyu_frame(out: Path) -> int:
    """``flatlands complete`` on the first NYU frame with its depth and intrinsics and no
    ``--method``."""
    camera = json.loads((NYU / "cameras.json").read_text())["frames"][0]
    return main(["complete", str(NYU / camera["rgb"]), "--depth", str(NYU / camera["depth"]),
                 "--depth-scale", "1000", "--intrinsics",
                 *(str(camera[key]) for key in ("fx", "fy", "cx", "cy")),
                 "--out", str(out), "--quiet"])


@pytest.fixture
def tiny_zoo(tmp_path, monkeypatch):
    """A zoo holding one tiny open-conditioning U-Net, the default for frames."""
    from flatlands.networks import UNetConfig
    from flatlands.training.checkpoint import save_model
    from flatlands.training.objectives.masked_bce import UNetObjective

    folder = tmp_path / "zoo"
    folder.mkdir()
    monkeypatch.setattr(zoo, "ZOO_DIR", folder)
    torch.manual_seed(0)
    objective = UNetObjective(UNetConfig(base_channels=4, depth=2, norm_groups=2))
    run = save_model(tmp_path / "run", objective, objective.build_modules(), resolution=64)
    entry = zoo.ShippedModel(id="unet-tiny", method="unet", conditioning="open",
                             resolution=0, parameters=0, dtype="", data="none", steps=0)
    zoo.ship_model(run, entry, frame_default=True)
    return folder


def test_demo_writes_every_output_and_is_deterministic(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--method", "nn_propagation", "--seed", "3"]) == 0
    for name in ("demo.png", "summary.json", "observed_floor.png", "unobserved.png",
                 "floor_probability.png", "variance.png", "sample_0.png", "completion.pgm",
                 "completion.yaml", "overlay.png"):
        assert (out / name).is_file(), name
    figure = Image.open(out / "demo.png")
    assert figure.size == (6 * GRID_SIZE, GRID_SIZE + 16)  # depth, evidence, sample, p, var, truth
    summary = json.loads((out / "summary.json").read_text())
    ious = summary["demo"]["sample_iou"]
    assert len(ious) == 1 and 0.0 <= ious[0] <= 1.0 and summary["samples"] == 1
    assert 0.0 < summary["demo"]["all_floor_iou"] <= 1.0
    observed = np.array(Image.open(out / "observed_floor.png")) > 0
    sample = np.array(Image.open(out / "sample_0.png")) > 0
    assert np.array_equal(sample[observed], observed[observed])  # evidence kept
    assert "IoU on the unseen cells" in capsys.readouterr().out
    again = tmp_path / "again"
    assert main(["demo", "--out", str(again), "--method", "nn_propagation", "--seed", "3"]) == 0
    assert json.loads((again / "summary.json").read_text())["demo"] == summary["demo"]
    assert main(["demo", "--out", str(out), "--method", "nn_propagation"]) == 2  # exists


def test_demo_without_a_method_uses_the_shipped_model(tiny_zoo, tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "unet" and summary["samples"] == 1  # deterministic: K = 1
    assert Path(summary["checkpoint"]) == tiny_zoo / "unet-tiny"
    assert Image.open(out / "demo.png").size == (6 * GRID_SIZE, GRID_SIZE + 16)
    out4 = tmp_path / "demo4"
    assert main(["demo", "--out", str(out4), "-K", "4"]) == 0
    assert Image.open(out4 / "demo.png").size == (9 * GRID_SIZE, GRID_SIZE + 16)


def test_no_method_and_nothing_shipped_is_a_named_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path / "empty_zoo")
    assert main(["demo", "--out", str(tmp_path / "d")]) == 2
    assert "--method" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


@pytest.mark.skipif(not NYU.is_dir(), reason=f"NYU sample frames not found at {NYU}")
def test_complete_with_no_method_runs_on_the_nyu_frame(tiny_zoo, tmp_path):
    out = tmp_path / "nyu"
    assert complete_nyu_frame(out) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "unet" and summary["samples"] == 1
    assert Path(summary["checkpoint"]) == tiny_zoo / "unet-tiny"
    assert (out / "sample_0.png").is_file()


def test_a_learned_method_without_a_checkpoint_records_the_shipped_one(tiny_zoo, tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--method", "unet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert Path(summary["checkpoint"]) == tiny_zoo / "unet-tiny"
    assert main(["demo", "--out", str(tmp_path / "p"), "--method", "pconv_unet"]) == 2


@pytest.mark.skipif(zoo.frame_default() is None, reason="no shipped model for frames")
def test_demo_and_complete_with_the_real_shipped_default(tmp_path):
    shipped = zoo.frame_default()
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == shipped.method
    assert Path(summary["checkpoint"]) == shipped.folder
    if not NYU.is_dir():
        return
    frame = tmp_path / "nyu"
    assert complete_nyu_frame(frame) == 0
    completed = json.loads((frame / "summary.json").read_text())
    assert Path(completed["checkpoint"]) == shipped.folder
    observed = np.array(Image.open(frame / "observed_floor.png")) > 0
    sample = np.array(Image.open(frame / "sample_0.png")) > 0
    assert np.array_equal(sample[observed], observed[observed])
