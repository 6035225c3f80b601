"""``--runtime onnx``: every family's network exported to ONNX and run by ONNX Runtime gives
the PyTorch probabilities within 1e-4 (tiny randomly initialised models saved here)."""

from __future__ import annotations

import csv
import json
import sys

import numpy as np
import pytest
import torch

from flatlands.cli import main
from flatlands.inference import RUNTIMES
from flatlands.inference.onnx_runtime import (
    CACHE_ENV,
    OnnxNetwork,
    RuntimeUnavailableError,
    onnx_logit_network,
)
from flatlands.io.release import write_release
from flatlands.methods import create_method
from flatlands.methods.lama_ensemble import MEMBER_SEEDS, member_folder
from flatlands.networks import UNet, UNetConfig
from flatlands.observation import Observation
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.generative import (
    DiffusionObjective,
    FlowMatchingObjective,
    FMXAttnObjective,
)
from flatlands.training.objectives.lama import LamaObjective
from flatlands.training.objectives.masked_bce import PConvUNetObjective, UNetObjective
from flatlands.training.objectives.residual import ResidualFMObjective

pytest.importorskip("onnxruntime", reason="the onnx extra is part of the test install")

RESOLUTION = 32
TINY_UNET = dict(base_channels=4, depth=2, norm_groups=2)
TINY_DENOISER = dict(base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1,
                     norm_groups=4, attention_heads=2, encoder_channels=8)
TINY_LAMA = dict(base_channels=4, n_downsampling=2, n_blocks=1, discriminator_channels=4,
                 discriminator_layers=2)
TINY_PCONV = dict(widths=(8, 8, 16), kernel_sizes=(5, 3, 3), norm_groups=4)


def _randomise(module: torch.nn.Module, seed: int) -> None:
    """Non-trivial weights (no zero-initialised head) and BatchNorm statistics."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.add_(0.1 * torch.randn(parameter.shape, generator=generator))
        for layer in module.modules():
            if isinstance(layer, torch.nn.BatchNorm2d):
                layer.running_mean.uniform_(-0.2, 0.2, generator=generator)
                layer.running_var.uniform_(0.5, 2.0, generator=generator)


def _save(folder, objective, seed: int = 0):
    torch.manual_seed(seed)
    modules = objective.build_modules()
    _randomise(modules["generator"], seed)
    return save_model(folder / "best", objective, modules, resolution=RESOLUTION)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx_models")
    made = {
        "unet": _save(root / "unet", UNetObjective.from_saved(TINY_UNET)),
        "pconv_unet": _save(root / "pconv_unet", PConvUNetObjective.from_saved(TINY_PCONV)),
        "lama": _save(root / "lama", LamaObjective.from_saved(TINY_LAMA)),
        "flow_matching": _save(root / "fm", FlowMatchingObjective.from_saved(TINY_DENOISER)),
        "diffusion": _save(root / "diffusion", DiffusionObjective.from_saved(TINY_DENOISER)),
        "fm_xattn": _save(root / "xattn", FMXAttnObjective.from_saved(TINY_DENOISER)),
    }
    made["fm_residual"] = _save(root / "residual", ResidualFMObjective.from_saved(
        {**TINY_DENOISER, "mean": TINY_UNET, "mean_model": str(made["unet"])}))
    ensemble = root / "ensemble"
    for seed in MEMBER_SEEDS[:2]:
        _save(member_folder(ensemble, seed), LamaObjective.from_saved(TINY_LAMA), seed)
    made["lama_ensemble"] = ensemble
    return made


@pytest.fixture
def cache(tmp_path_factory, monkeypatch):
    folder = tmp_path_factory.getbasetemp() / "onnx_cache"
    monkeypatch.setenv(CACHE_ENV, str(folder))
    return folder / "onnx"


SAMPLERS = {"flow_matching": 2, "diffusion": 3, "fm_xattn": 2, "fm_residual": 2}


@pytest.mark.parametrize("name", ["unet", "pconv_unet", "lama", "lama_ensemble",
                                  *SAMPLERS])
def test_onnx_probabilities_equal_the_torch_ones_within_1e_4(folders, cache, name,
                                                            block_evidence):
    options = {"steps": SAMPLERS[name]} if name in SAMPLERS else {}
    torch_method = create_method(name, folders[name], device="cpu", **options)
    onnx_method = create_method(name, folders[name], device="cpu", runtime="onnx", **options)
    observed_floor, unobserved = block_evidence()
    seeds = np.array([5, 6, 7])
    expected = torch_method.predict(observed_floor, unobserved, 2, seeds)
    got = onnx_method.predict(observed_floor, unobserved, 2, seeds)
    assert got.shape == expected.shape
    # the probabilities are not trivial (a zero network would pass any comparison)
    assert float(expected.std()) > 0.01
    np.testing.assert_allclose(got, expected, atol=1e-4, rtol=0)
    assert any(cache.glob("*.onnx"))


def test_a_graph_is_exported_once_per_weights_and_reused(tmp_path):
    torch.manual_seed(0)
    network = UNet(UNetConfig(**TINY_UNET)).eval()
    first = onnx_logit_network(network, "unet", RESOLUTION, cache=tmp_path)
    stamp = first.path.stat().st_mtime_ns
    again = onnx_logit_network(network, "unet", RESOLUTION, cache=tmp_path)
    assert again.path == first.path and again.path.stat().st_mtime_ns == stamp
    with torch.no_grad():
        next(network.parameters()).add_(1.0)
    changed = onnx_logit_network(network, "unet", RESOLUTION, cache=tmp_path)
    assert changed.path != first.path
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        [first.path.name, changed.path.name])  # no temporary file left behind
    evidence = torch.rand(5, 2, RESOLUTION, RESOLUTION).round()
    with torch.no_grad():
        np.testing.assert_allclose(changed(evidence).numpy(), network(evidence).numpy(),
                                   atol=1e-4)
    with pytest.raises(TypeError, match="takes 1 inputs"):
        changed(evidence, evidence)


def test_a_missing_onnxruntime_gives_the_install_hint(folders, cache, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(RuntimeUnavailableError, match=r"pip install 'flatlands\[onnx\]'"):
        create_method("unet", folders["unet"], device="cpu", runtime="onnx")
    with pytest.raises(RuntimeUnavailableError):
        OnnxNetwork(cache / "missing.onnx", ("evidence",))


def test_an_unknown_runtime_is_rejected(folders):
    with pytest.raises(ValueError, match="runtime must be one of torch, onnx"):
        create_method("unet", folders["unet"], device="cpu", runtime="tensorrt")


def _observation(obs_id: str, rng: np.random.Generator) -> Observation:
    floor = np.zeros((256, 256), dtype=bool)
    top, left = rng.integers(0, 64, 2)
    floor[top:top + 180, left:left + 170] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[140:, 60:200] = True
    return Observation(obs_id=obs_id, floor=floor, valid=np.ones((256, 256), dtype=bool),
                       observed_floor=floor & seen, unobserved=~seen, split="test",
                       source="ScanNet")


def test_evaluate_with_runtime_onnx_scores_as_torch_and_records_it(folders, cache, tmp_path):
    rng = np.random.default_rng(3)
    data = tmp_path / "release"
    write_release([_observation(f"te{i}", rng) for i in range(3)], data)
    scores = {}
    for runtime in RUNTIMES:
        out = tmp_path / runtime
        assert main(["evaluate", "--data", str(data), "--method", "flow_matching",
                     "--checkpoint", str(folders["flow_matching"]), "-K", "2", "--steps", "2",
                     "--runtime", runtime, "--out", str(out), "--quiet"]) == 0
        with open(out / "per_observation.csv") as stream:
            scores[runtime] = [float(row["iou"]) for row in csv.DictReader(stream)]
        settings = json.loads((out / "run.json").read_text())
        assert (settings.get("runtime") == "onnx") == (runtime == "onnx")
    assert len(scores["onnx"]) == 3
    np.testing.assert_allclose(scores["onnx"], scores["torch"], atol=1e-3)
    # a method without a network ignores the runtime
    assert main(["evaluate", "--data", str(data), "--method", "all_floor", "--runtime", "onnx",
                 "--out", str(tmp_path / "naive"), "--quiet"]) == 0
