"""The two conditionings: ``paper`` hands a model U = V & ~O, ``open`` hands it ~O on the
whole canvas; both are scored on M_eval = U & V.

The hand-made case: V is columns 0-199, the camera saw columns 0-99 (all floor), so U is
columns 100-199 and every cell of V is floor. Nearest-neighbour propagation gives a cell the
label of the nearest cell the model was told is observed. Under ``paper`` the invalid
columns 200-255 count as observed non-floor, so column c of U is floor only when it is
nearer to column 99 than to column 200: c - 99 < 200 - c, i.e. c <= 149. That is 50 of the
100 columns of U: IoU 0.5. Under ``open`` the invalid columns are unobserved too, every cell
of U takes column 99's floor: IoU 1.0.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from flatlands.cli import main
from flatlands.evaluation.runner import load_summary
from flatlands.evaluation.scoring import score_batch
from flatlands.evaluation.sources import MethodSamples, PredictionSamples
from flatlands.io.release import write_release
from flatlands.methods import create_method
from flatlands.observation import Observation, model_unobserved


def _observation() -> Observation:
    valid = np.zeros((256, 256), bool)
    valid[:, :200] = True
    unobserved = valid.copy()
    unobserved[:, :100] = False
    return Observation(obs_id="band", floor=valid.copy(), observed_floor=valid & ~unobserved,
                       unobserved=unobserved, valid=valid, split="test", source="ScanNet")


def test_model_unobserved_is_u_or_not_o():
    obs = _observation()
    assert np.array_equal(model_unobserved(obs.unobserved, obs.valid, "paper"), obs.unobserved)
    opened = model_unobserved(obs.unobserved, obs.valid, "open")
    assert opened[:, 100:].all() and not opened[:, :100].any()  # ~O: columns 100-255
    with pytest.raises(ValueError, match="unknown conditioning 'closed'"):
        model_unobserved(obs.unobserved, obs.valid, "closed")


class Recording:
    """A completion method wrapper that keeps the unobserved mask it was handed."""

    def __init__(self, inner):
        self.inner, self.name, self.seen = inner, inner.name, []

    def settings(self):
        return {}

    def settings_label(self):
        return ""

    def complete(self, observed_floor, unobserved, samples, seeds):
        self.seen.append(unobserved.copy())
        return self.inner.complete(observed_floor, unobserved, samples, seeds)


@pytest.mark.parametrize(("conditioning", "iou"), [("paper", 0.5), ("open", 1.0)])
def test_the_model_gets_its_conditioning_and_is_scored_on_u_and_v(conditioning, iou):
    obs = _observation()
    method = Recording(create_method("nn_propagation"))
    source = MethodSamples(method, samples=1, seed=0, conditioning=conditioning)
    samples = source([obs])
    given = method.seen[0][0]
    assert np.array_equal(given, model_unobserved(obs.unobserved, obs.valid, conditioning))
    observed = obs.valid & ~obs.unobserved
    assert np.array_equal(samples[0, 0][observed], obs.observed_floor[observed])  # evidence kept
    record = score_batch([obs], samples)[0]
    assert record["iou"] == pytest.approx(iou)
    assert source.label == "nn_propagation" + ("" if conditioning == "paper" else " [open]")


@pytest.fixture
def release(tmp_path):
    root = tmp_path / "release"
    write_release([_observation()], root)
    return root


def _run(*args: str) -> int:
    return main([*args, "--quiet"])


def test_evaluate_records_the_conditioning_and_names_it(release, tmp_path):
    for conditioning, iou in (("paper", 0.5), ("open", 1.0)):
        out = tmp_path / conditioning
        assert _run("evaluate", "--data", str(release), "--method", "nn_propagation",
                    "--conditioning", conditioning, "--out", str(out)) == 0
        summary = load_summary(out)
        assert summary["conditioning"] == conditioning
        assert summary["fidelity"]["ID"]["iou"][0] == pytest.approx(iou)
        run = json.loads((out / "run.json").read_text())
        assert run.get("conditioning", "paper") == conditioning
    assert "nn_propagation [open]" in (tmp_path / "open" / "tables.md").read_text()
    # an earlier paper run.json (written without the key) still resumes unchanged
    assert "conditioning" not in json.loads((tmp_path / "paper" / "run.json").read_text())


def test_open_predictions_are_checked_on_o_and_keep_their_conditioning(release, tmp_path):
    pred = tmp_path / "pred"
    assert _run("predict", "--data", str(release), "--method", "nn_propagation",
                "--conditioning", "open", "--out", str(pred)) == 0
    assert json.loads((pred / "predictions.json").read_text())["conditioning"] == "open"
    samples = np.load(pred / "band.npz")["samples"]
    assert samples[0][:, 200:].all()  # floor outside V: allowed, the model was told ~O
    source = PredictionSamples(pred)
    assert source.conditioning == "open" and source.label == "nn_propagation [open]"
    out = tmp_path / "scored"
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(out)) == 0
    assert load_summary(out)["fidelity"]["ID"]["iou"][0] == pytest.approx(1.0)
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--conditioning", "paper", "--out", str(tmp_path / "refused")) == 2


def test_training_batches_hand_the_model_not_o_and_keep_m_eval():
    from flatlands.training.loop import PooledBatch

    obs = _observation()
    item = {"index": 0, "floor": obs.floor, "valid": obs.valid,
            "observed_floor": obs.observed_floor, "unobserved": obs.unobserved}
    paper, opened = PooledBatch(4, "paper")([item]), PooledBatch(4, "open")([item])
    assert torch.equal(paper["eval_mask"], opened["eval_mask"])  # U & V: columns 25-49 at 64
    assert opened["eval_mask"][0, 0, :, 25:50].all() and opened["eval_mask"].sum() == 64 * 25
    assert opened["unobserved"][0, 0, :, 25:].all() and not opened["unobserved"][0, 0, :, :25].any()
    assert not paper["unobserved"][0, 0, :, 50:].any()
    assert torch.equal(paper["observed_floor"], opened["observed_floor"])


def test_train_config_carries_the_conditioning_and_old_configs_read_as_paper():
    from flatlands.training.config import TrainConfig

    config = TrainConfig.cpu("unet", conditioning="open")
    assert config.conditioning == "open"
    saved = config.to_dict()
    del saved["conditioning"]  # a config.json written before the option existed
    assert TrainConfig.from_dict(saved).conditioning == "paper"
    with pytest.raises(ValueError, match="conditioning must be one of paper, open"):
        TrainConfig.cpu("unet", conditioning="closed")
