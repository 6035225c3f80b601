"""Learned methods: pooled inference, clamping, checkpoint loading, train + evaluate CLI."""

from __future__ import annotations

import csv
import io
import json
from contextlib import redirect_stderr
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torch import nn

from flatlands.cli import main
from flatlands.grid import upsample_nearest
from flatlands.inference.evidence import model_input, pool_evidence
from flatlands.inference.model_folder import load_model
from flatlands.io.release import write_release
from flatlands.methods import create_method, method_classes
from flatlands.methods.learned import LearnedMethod
from flatlands.observation import Observation
from flatlands.training.checkpoint import save_model
from flatlands.training.objective import Objective, register_objective


@dataclass(frozen=True)
class TinyConfig:
    width: int = 4

    @classmethod
    def paper(cls) -> TinyConfig:
        return cls(width=8)

    @classmethod
    def cpu(cls) -> TinyConfig:
        return cls()


@register_objective
class TinyLearnedObjective(Objective):
    name = "tiny_learned_test"
    config_class = TinyConfig

    def build_modules(self):
        return {"generator": nn.Sequential(nn.Conv2d(2, self.model_config.width, 3, padding=1),
                                           nn.Tanh(), nn.Conv2d(self.model_config.width, 1, 1))}

    def training_step(self, modules, optimizers, batch, step):
        return {"loss": 0.0}

    def predict(self, generator, observed_floor, unobserved):
        return torch.sigmoid(generator(model_input(observed_floor, unobserved)))


class TinyLearnedMethod(LearnedMethod):
    """The tiny recipe as a method (not registered)."""

    name = "tiny_learned_test"


def _evidence(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    unobserved = np.zeros((count, 256, 256), dtype=bool)
    for index in range(count):
        row, col = rng.integers(0, 128, 2)
        unobserved[index, row:row + 128, col:col + 100] = True
    observed_floor = (rng.random((count, 256, 256)) > 0.4) & ~unobserved
    return observed_floor, unobserved


@pytest.fixture()
def model_folder(tmp_path):
    torch.manual_seed(0)
    objective = TinyLearnedObjective(TinyConfig(width=4))
    modules = objective.build_modules()
    with torch.no_grad():
        modules["generator"][2].bias.fill_(0.3)  # some cells above and some below 0.5
    return save_model(tmp_path / "run" / "best", objective, modules, resolution=32)


def test_learned_method_predicts_at_its_resolution_and_clamps(model_folder):
    method = TinyLearnedMethod.from_checkpoint(model_folder.parent, device="cpu", batch_size=2)
    assert method.resolution == 32
    observed_floor, unobserved = _evidence(5, seed=1)  # 5 = batches of 2, 2, 1
    completion = method.complete(observed_floor, unobserved, samples=3, seed=0)
    assert completion.shape == (5, 3, 256, 256) and completion.dtype == bool
    outside = ~unobserved[:, None].repeat(3, axis=1)
    assert np.array_equal(completion[outside], observed_floor[:, None].repeat(3, axis=1)[outside])

    # independently: pool with pool_evidence (factor 8), run the net, upsample, threshold
    model = load_model(model_folder)
    observed_r, unobserved_r = pool_evidence(torch.from_numpy(observed_floor)[:, None],
                                             torch.from_numpy(unobserved)[:, None], 8)
    with torch.no_grad():
        logits = model.generator(model_input(observed_r, unobserved_r))
    floor_hat = upsample_nearest((torch.sigmoid(logits) >= 0.5).numpy()[:, 0], 8)
    expected = observed_floor | (unobserved & floor_hat)
    assert np.array_equal(completion[:, 0], expected)
    assert np.array_equal(completion[:, 1], completion[:, 0])  # deterministic: K copies
    inside = completion[:, 0][unobserved]
    assert inside.any() and not inside.all()  # the test exercises both decisions


def test_probabilities_come_back_pooled(model_folder):
    method = TinyLearnedMethod.from_checkpoint(model_folder, device="cpu")
    observed_floor, unobserved = _evidence(2, seed=2)
    probability = method.predict(observed_floor, unobserved, 1, np.zeros(2, np.int64))
    assert probability.shape == (2, 1, 32, 32) and probability.dtype == np.float32
    assert probability.min() >= 0 and probability.max() <= 1


def test_a_checkpoint_of_another_method_is_refused(model_folder):
    with pytest.raises(ValueError, match="tiny_learned_test"):
        method_classes()["unet"].from_checkpoint(model_folder, device="cpu")


def test_learned_methods_are_listed_without_a_checkpoint(capsys, empty_zoo):
    classes = method_classes()
    for name in ("unet", "pconv_unet", "lama", "lama_ensemble"):
        assert classes[name].needs_checkpoint
    with pytest.raises(ValueError, match="checkpoint"):
        create_method("unet")
    assert main(["methods"]) == 0
    listed = {line.split()[0] for line in capsys.readouterr().out.splitlines()}
    assert {"unet", "pconv_unet", "lama", "lama_ensemble"} <= listed


def _observation(obs_id: str, split: str, rng: np.random.Generator) -> Observation:
    floor = np.zeros((256, 256), dtype=bool)
    top, left = rng.integers(0, 64, 2)
    floor[top:top + 180, left:left + 170] = True
    valid = np.ones((256, 256), dtype=bool)
    seen = np.zeros((256, 256), dtype=bool)
    seen[140:, 60:200] = True
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & seen,
                       unobserved=valid & ~seen, split=split, source="ScanNet")


def test_train_then_evaluate_unet_from_the_command_line(tmp_path, capsys):
    rng = np.random.default_rng(5)
    observations = [_observation(f"tr{i}", "train", rng) for i in range(4)]
    observations += [_observation(f"te{i}", "test", rng) for i in range(2)]
    data = tmp_path / "release"
    write_release(observations, data)
    run = tmp_path / "unet_run"  # no val split: no best/, evaluation loads last/
    with redirect_stderr(io.StringIO()) as printed:
        assert main(["train", "--method", "unet", "--data", str(data), "--preset", "cpu",
                     "--out", str(run), "--steps", "4", "--batch-size", "2", "--resolution",
                     "32", "--workers", "0", "--device", "cpu", "--quiet"]) == 0
    assert "flatlands train: warning: " in printed.getvalue()
    assert "no val split" in printed.getvalue()
    assert '"method": "unet"' in capsys.readouterr().out
    assert json.loads((run / "last" / "config.json").read_text())["step"] == 4
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "unet", "--checkpoint", str(run),
                 "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "unet (unet_run)" and summary["n"] == 2  # run names the row
    # the scores are those of the loaded network's clamped completions
    method = create_method("unet", run, device="cpu")
    assert method.model.folder == run / "last"
    test = [obs for obs in observations if obs.split == "test"]
    completion = method.complete(np.stack([obs.observed_floor for obs in test]),
                                 np.stack([obs.unobserved for obs in test]))[:, 0]
    with open(out / "per_observation.csv", newline="") as stream:
        scored = {row["obs_id"]: float(row["iou"]) for row in csv.DictReader(stream)}
    for obs, maps in zip(test, completion, strict=True):
        assert np.array_equal(maps[~obs.unobserved], obs.observed_floor[~obs.unobserved])
        region = obs.unobserved & obs.valid
        union = ((maps | obs.floor) & region).sum()
        iou = ((maps & obs.floor) & region).sum() / union if union else 1.0
        assert scored[obs.obs_id] == pytest.approx(iou, abs=1e-12)
