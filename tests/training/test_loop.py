"""The shared training loop: optimisation, exact resume, best checkpoint, data order, CLI."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch import nn

from flatlands.cli import main
from flatlands.commands import train as train_command
from flatlands.dataset import FlatLandsDataset
from flatlands.inference.evidence import model_input, pool_evidence, pool_targets
from flatlands.inference.model_folder import load_model
from flatlands.io.release import write_release
from flatlands.metrics import micro_iou
from flatlands.observation import Observation
from flatlands.training.config import TrainConfig
from flatlands.training.loop import (
    GlobalBatchOrder,
    PooledBatch,
    build_objective,
    build_optimizers,
    checkpoint_due,
    cosine_factor,
    train,
)
from flatlands.training.objective import (
    Objective,
    get_objective,
    masked_bce,
    register_objective,
)

# ----------------------------------------------------------------------------- tiny recipe


@dataclass(frozen=True)
class TinyConfig:
    """A 2-layer conv net; dropout makes the result depend on the torch RNG stream."""

    width: int = 4
    dropout: float = 0.25

    @classmethod
    def paper(cls) -> TinyConfig:
        return cls(width=8)

    @classmethod
    def cpu(cls) -> TinyConfig:
        return cls(width=4)


class TinyNet(nn.Module):
    def __init__(self, config: TinyConfig) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Conv2d(2, config.width, 3, padding=1), nn.ReLU(), nn.Dropout2d(config.dropout),
            nn.Conv2d(config.width, 1, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


INTERRUPT = {"at_step": None}
"""Set to a step index to make the tiny recipe fail there (after its optimizer step)."""


@register_objective
class TinyLoopObjective(Objective):
    name = "tiny_loop_test"
    config_class = TinyConfig

    def build_modules(self):
        return {"generator": TinyNet(self.model_config)}

    def training_step(self, modules, optimizers, batch, step):
        optimizer = optimizers["generator"]
        optimizer.zero_grad(set_to_none=True)
        logits = modules["generator"](model_input(batch["observed_floor"], batch["unobserved"]))
        loss = masked_bce(logits, batch["floor"], batch["eval_mask"])
        loss.backward()
        optimizer.step()
        if INTERRUPT["at_step"] == step:  # a kill in the middle of a step
            raise KeyboardInterrupt(f"killed at step {step}")
        return {"loss": float(loss.detach())}

    def predict(self, generator, observed_floor, unobserved):
        return torch.sigmoid(generator(model_input(observed_floor, unobserved)))


def _observation(obs_id: str, split: str, rng: np.random.Generator) -> Observation:
    size = 256
    floor = np.zeros((size, size), dtype=bool)
    top, left = rng.integers(0, 64, 2)
    bottom, right = rng.integers(192, size, 2)
    floor[top:bottom, left:right] = True
    valid = np.ones((size, size), dtype=bool)
    valid[:, :16] = False
    floor &= valid
    seen = np.zeros((size, size), dtype=bool)
    seen[128 + rng.integers(0, 48):, 64:192] = True
    seen &= valid
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & seen,
                       unobserved=valid & ~seen, split=split, source="ScanNet")


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    rng = np.random.default_rng(7)
    observations = [_observation(f"tr{i}", "train", rng) for i in range(10)]
    observations += [_observation(f"va{i}", "val", rng) for i in range(6)]
    root = tmp_path_factory.mktemp("loop") / "release"
    write_release(observations, root)
    return root


def _config(**changes) -> TrainConfig:
    values = dict(method="tiny_loop_test", resolution=16, batch_size=4, steps=6, lr=3e-2,
                  val_every=2, val_batches=None, log_every=1, checkpoint_every=3,
                  num_workers=0, model={"width": 4, "dropout": 0.25})
    values.update(changes)
    return TrainConfig(**values)


def _weights(run: Path, name: str = "last") -> dict[str, torch.Tensor]:
    return load_file(str(run / name / "model.safetensors"))


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


# ----------------------------------------------------------------------------- tests


@pytest.mark.parametrize("method", ["unet", "pconv_unet", "lama"])
def test_presets_differ_only_in_sizes_and_round_trip(method):
    model_class = get_objective(method).config_class
    paper, cpu = TrainConfig.paper(method), TrainConfig.cpu(method)
    assert (paper.resolution, paper.batch_size, paper.steps) == (256, 64, 300_000)
    assert cpu.resolution in (64, 128) and cpu.batch_size == 16 and cpu.steps <= 10_000
    for config in (paper, cpu):  # the optimiser settings are the paper's in both
        assert (config.lr, config.weight_decay, config.seed) == (1e-4, 1e-2, 42)
        assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert build_objective(paper).model_config == dataclasses.replace(
        model_class.paper(), gradient_checkpointing=True)  # the paper checkpoints activations
    assert build_objective(cpu).model_config == model_class.cpu()
    assert TrainConfig.cpu(method, steps=7, resolution=32).steps == 7
    with pytest.raises(ValueError):
        TrainConfig.cpu(method, resolution=48)  # not a divisor of 256


def test_training_steps_reduce_the_masked_loss_on_a_fixed_batch(release):
    torch.manual_seed(0)
    dataset = FlatLandsDataset(release, split="train")
    batch = PooledBatch(16)([dataset[i] for i in range(4)])
    objective = get_objective("tiny_loop_test")(TinyConfig(width=8, dropout=0.0))
    modules = objective.build_modules()
    optimizers, _ = build_optimizers(objective, modules, _config(lr=2e-2, steps=40))
    losses = [objective.training_step(modules, optimizers, batch, step)["loss"]
              for step in range(40)]
    assert losses[-1] < 0.7 * losses[0]


def test_batches_are_pooled_with_pool_evidence_and_pool_targets(release):
    dataset = FlatLandsDataset(release, split="train")
    items = [dataset[i] for i in range(3)]
    batch = PooledBatch(8)(items)
    stack = {name: torch.stack([item[name] for item in items])[:, None]
             for name in ("observed_floor", "unobserved", "floor", "valid")}
    observed_r, unobserved_r = pool_evidence(stack["observed_floor"], stack["unobserved"], 8)
    floor_r, valid_r, eval_r = pool_targets(stack["floor"], stack["valid"], stack["unobserved"], 8)
    expected = {"observed_floor": observed_r, "unobserved": unobserved_r, "floor": floor_r,
                "valid": valid_r, "eval_mask": eval_r}
    for name, values in expected.items():
        assert batch[name].dtype == torch.float32 and batch[name].shape == (3, 1, 32, 32)
        assert torch.equal(batch[name], values.float())
    assert batch["index"].tolist() == [0, 1, 2]


def test_global_batch_order_is_epoch_permutations():
    order = GlobalBatchOrder(size=5, batch_size=3, seed=11)
    stream = [index for step in range(5) for index in order.batch(step)]  # 15 = 3 epochs
    for epoch in range(3):
        assert sorted(stream[5 * epoch:5 * epoch + 5]) == list(range(5))
    assert stream[:5] != stream[5:10]  # epochs are reshuffled
    again = GlobalBatchOrder(size=5, batch_size=3, seed=11)
    assert again.batch(4) == order.batch(4)  # a pure function of (seed, step)


def test_cosine_schedule_closed_form():
    factor = cosine_factor(8)
    assert factor(0) == 1.0 and factor(8) == pytest.approx(0.0, abs=1e-15)
    assert factor(4) == pytest.approx(0.5)
    assert factor(2) == pytest.approx((1 + np.cos(np.pi / 4)) / 2)


def test_resume_after_a_kill_is_identical_to_an_uninterrupted_run(release, tmp_path):
    straight = tmp_path / "straight"
    train(_config(), release, straight, progress=False)
    interrupted = tmp_path / "interrupted"
    INTERRUPT["at_step"] = 4  # last/ holds step 3; step 4 has already changed the weights
    try:
        with pytest.raises(KeyboardInterrupt):
            train(_config(), release, interrupted, progress=False)
    finally:
        INTERRUPT["at_step"] = None
    assert json.loads((interrupted / "last" / "config.json").read_text())["step"] == 3
    summary = train(_config(), release, interrupted, progress=False)
    assert summary["start_step"] == 3
    reference, resumed = _weights(straight), _weights(interrupted)
    assert reference.keys() == resumed.keys()
    for key in reference:
        assert torch.equal(reference[key], resumed[key]), key
    strip = [{k: v for k, v in record.items() if k != "obs_per_s"} for record in _log(straight)]
    assert strip == [{k: v for k, v in record.items() if k != "obs_per_s"}
                     for record in _log(interrupted)]
    # the optimizer moments, the schedule and the RNG streams were restored too
    state = torch.load(interrupted / "last" / "training_state.pt", weights_only=False)
    assert state["step"] == 6
    assert state["schedulers"]["generator"]["last_epoch"] == 6
    # a finished run is not trained again
    assert train(_config(), release, interrupted, progress=False)["start_step"] == 6


def test_checkpoint_steps_include_half_way_for_short_runs():
    assert [d for d in range(1, 301) if checkpoint_due(d, 300, 250)] == [250, 300]
    assert [d for d in range(1, 121) if checkpoint_due(d, 120, 250)] == [60, 120]
    assert [d for d in range(1, 2) if checkpoint_due(d, 1, 250)] == [1]


def test_a_run_shorter_than_checkpoint_every_resumes_from_half_way(release, tmp_path,
                                                                  capsys):
    config = _config(steps=6, checkpoint_every=250, val_every=0)
    straight = tmp_path / "straight"
    train(config, release, straight, progress=False)
    assert "resuming" not in capsys.readouterr().out  # a fresh run says nothing
    run = tmp_path / "run"
    INTERRUPT["at_step"] = 4  # after the half-way step 3, before the end
    try:
        with pytest.raises(KeyboardInterrupt):
            train(config, release, run, progress=False)
    finally:
        INTERRUPT["at_step"] = None
    assert json.loads((run / "last" / "config.json").read_text())["step"] == 3
    summary = train(config, release, run, progress=False)
    assert summary["start_step"] == 3
    lines = [line for line in capsys.readouterr().out.splitlines() if "resuming" in line]
    assert lines == [f"resuming from {run / 'last'} at step 3 of 6"]
    reference, resumed = _weights(straight), _weights(run)
    assert all(torch.equal(reference[key], resumed[key]) for key in reference)


def test_resume_refuses_another_config(release, tmp_path):
    run = tmp_path / "run"
    train(_config(steps=3), release, run, progress=False)
    with pytest.raises(ValueError, match="lr"):
        train(_config(steps=3, lr=1e-3), release, run, progress=False)


def test_best_checkpoint_is_the_peak_validation_step(release, tmp_path):
    run = tmp_path / "run"
    config = _config(steps=8, val_every=1, checkpoint_every=8, lr=0.03)
    summary = train(config, release, run, progress=False)
    scores = [(record["val_micro_iou"], record["step"]) for record in _log(run)
              if "val_micro_iou" in record]
    assert [step for _, step in scores] == list(range(1, 9))
    peak = max(score for score, _ in scores)
    peak_step = next(step for score, step in scores if score == peak)  # first peak wins
    assert len({score for score, _ in scores}) > 1  # the scores move, so the choice matters
    best = json.loads((run / "best" / "config.json").read_text())
    assert best["step"] == peak_step == summary["best_step"]
    assert best["val_micro_iou"] == peak
    if peak_step != 8:  # best/ froze the peak's weights; last/ went on
        assert not torch.equal(_weights(run, "best")["generator.layers.0.weight"],
                               _weights(run, "last")["generator.layers.0.weight"])
    # recompute the micro-IoU of best/ independently on the whole val split at 16 x 16
    model = load_model(run)
    assert model.folder == run / "best"
    val = FlatLandsDataset(release, split="val")
    stack = {name: torch.stack([val[i][name] for i in range(len(val))])
             for name in ("observed_floor", "unobserved", "floor", "valid")}
    observed_r, unobserved_r = pool_evidence(stack["observed_floor"], stack["unobserved"], 16)
    floor_r, _, eval_r = pool_targets(stack["floor"], stack["valid"], stack["unobserved"], 16)
    with torch.no_grad():
        probability = model.family.predict(model.generator, observed_r[:, None].float(),
                                               unobserved_r[:, None].float())[:, 0]
    completion = observed_r | (unobserved_r & (probability >= 0.5))
    assert micro_iou(completion, floor_r, eval_r) == pytest.approx(peak, abs=1e-12)


def test_train_cli_prints_the_config_and_writes_a_loadable_run(release, tmp_path, capsys):
    run = tmp_path / "cli_run"
    status = main(["train", "--method", "tiny_loop_test", "--data", str(release), "--preset",
                   "cpu", "--out", str(run), "--steps", "4", "--batch-size", "2",
                   "--resolution", "16", "--val-every", "2", "--checkpoint-every", "2",
                   "--workers", "0", "--quiet"])
    printed = capsys.readouterr().out
    assert status == 0
    assert '"steps": 4' in printed and '"resolution": 16' in printed and '"width": 4' in printed
    saved = json.loads((run / "last" / "config.json").read_text())
    assert saved["step"] == 4 and saved["train"]["batch_size"] == 2
    assert saved["method"] == "tiny_loop_test" and saved["model"] == {"width": 4, "dropout": 0.25}
    assert load_model(run / "last").resolution == 16


def test_train_cli_lama_ensemble_trains_four_seeded_members(release, tmp_path, monkeypatch,
                                                            capsys):
    # the member recipe is swapped for the tiny one: the command's logic is what is tested
    monkeypatch.setattr(train_command, "MEMBER_METHOD", "tiny_loop_test")
    run = tmp_path / "ensemble"
    arguments = ["train", "--method", "lama_ensemble", "--data", str(release), "--out",
                 str(run), "--steps", "2", "--batch-size", "2", "--resolution", "16",
                 "--val-every", "0", "--workers", "0", "--quiet"]
    assert main(arguments) == 0
    members = sorted(path.name for path in run.iterdir())
    assert members == ["member_41", "member_42", "member_43", "member_44"]
    seeds = [json.loads((run / name / "last" / "config.json").read_text())["train"]["seed"]
             for name in members]
    assert seeds == [41, 42, 43, 44]
    first, second = _weights(run / "member_41"), _weights(run / "member_42")
    assert not torch.equal(first["generator.layers.0.weight"], second["generator.layers.0.weight"])
    capsys.readouterr()
    with pytest.raises(SystemExit):  # the members' seeds are fixed
        main([*arguments, "--seed", "3"])
