"""Model folders: round trip, key prefixes, atomic replacement, run-folder resolution."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest
import torch
from safetensors.torch import load_file
from torch import nn

from flatlands.files import write_folder_atomic
from flatlands.inference.evidence import model_input
from flatlands.inference.model_folder import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    load_model,
    resolve_model_folder,
)
from flatlands.training.checkpoint import save_model
from flatlands.training.config import TrainConfig
from flatlands.training.objective import Objective, register_objective


@dataclass(frozen=True)
class PairConfig:
    width: int = 3
    kernels: tuple[int, int] = (3, 1)

    @classmethod
    def paper(cls) -> PairConfig:
        return cls(width=16)

    @classmethod
    def cpu(cls) -> PairConfig:
        return cls()


@register_objective
class PairObjective(Objective):
    """Two modules (a GAN-like pair); the critic carries BatchNorm buffers."""

    name = "tiny_checkpoint_test"
    config_class = PairConfig

    def build_modules(self):
        first, second = self.model_config.kernels
        width = self.model_config.width
        generator = nn.Sequential(nn.Conv2d(2, width, first, padding=first // 2), nn.GELU(),
                                  nn.Conv2d(width, 1, second, padding=second // 2))
        critic = nn.Sequential(nn.Conv2d(1, width, 3), nn.BatchNorm2d(width))
        return {"generator": generator, "discriminator": critic}

    def optimizer_modules(self):
        return {"generator": ["generator"], "discriminator": ["discriminator"]}

    def training_step(self, modules, optimizers, batch, step):
        return {"loss": 0.0}

    def predict(self, generator, observed_floor, unobserved):
        return torch.sigmoid(generator(model_input(observed_floor, unobserved)))


def _trained_like_modules(seed: int) -> tuple[PairObjective, dict[str, nn.Module]]:
    torch.manual_seed(seed)
    objective = PairObjective(PairConfig(width=5, kernels=(5, 3)))
    modules = objective.build_modules()
    modules["discriminator"][1].running_mean.uniform_(-1, 1)  # buffers travel too
    modules["discriminator"][1].num_batches_tracked.fill_(17)
    return objective, modules


def test_round_trip_gives_identical_outputs(tmp_path):
    objective, modules = _trained_like_modules(seed=3)
    config = TrainConfig(method="tiny_checkpoint_test", resolution=32, batch_size=2, steps=5,
                         model={"width": 5, "kernels": [5, 3]})
    folder = save_model(tmp_path / "model", objective, modules, 32, config, extra={"step": 5})
    loaded = load_model(folder)
    assert loaded.resolution == 32 and TrainConfig.from_dict(loaded.train) == config
    assert loaded.family.model_config == PairConfig(width=5, kernels=(5, 3))  # tuple again
    assert loaded.metadata["step"] == 5 and loaded.metadata["method"] == "tiny_checkpoint_test"
    assert all(not module.training for module in loaded.modules.values())
    inputs = (torch.rand(3, 1, 32, 32) > 0.5).float(), (torch.rand(3, 1, 32, 32) > 0.5).float()
    # loaded for the CPU, the convolutions are channels-last: bit-identical to the saved
    # modules in that layout
    for module in modules.values():
        module.to(memory_format=torch.channels_last)
    with torch.no_grad():
        expected = objective.predict(modules["generator"].eval(), *inputs)
        assert torch.equal(loaded.family.predict(loaded.generator, *inputs), expected)
        critic_in = torch.rand(2, 1, 8, 8)
        assert torch.equal(loaded.modules["discriminator"](critic_in),
                           modules["discriminator"].eval()(critic_in))


def test_weights_are_prefixed_by_module_name(tmp_path):
    objective, modules = _trained_like_modules(seed=4)
    folder = save_model(tmp_path / "model", objective, modules, 64)
    keys = set(load_file(str(folder / WEIGHTS_FILE)))
    expected = {f"{name}.{key}" for name, module in modules.items()
                for key in module.state_dict()}
    assert keys == expected
    assert "discriminator.1.num_batches_tracked" in keys
    config = json.loads((folder / CONFIG_FILE).read_text())
    assert config["model"] == {"width": 5, "kernels": [5, 3]} and config["train"] is None


def test_saving_replaces_a_folder_and_a_failed_write_keeps_the_old_one(tmp_path):
    objective, first = _trained_like_modules(seed=5)
    _, second = _trained_like_modules(seed=6)
    target = tmp_path / "last"
    save_model(target, objective, first, 16, extra={"step": 1})
    save_model(target, objective, second, 16, extra={"step": 2})
    assert json.loads((target / CONFIG_FILE).read_text())["step"] == 2
    weight = load_file(str(target / WEIGHTS_FILE))["generator.0.weight"]
    assert torch.equal(weight, second["generator"][0].weight.detach())

    def broken(path):
        path.write_bytes(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_folder_atomic(target, {CONFIG_FILE: broken})
    assert json.loads((target / CONFIG_FILE).read_text())["step"] == 2
    assert [path.name for path in tmp_path.iterdir()] == ["last"]  # no staging left over


def test_a_kill_between_the_two_renames_is_recovered(tmp_path):
    objective, modules = _trained_like_modules(seed=7)
    run = tmp_path / "run"
    save_model(run / "last", objective, modules, 16, extra={"step": 9})
    # the state after `last -> .last.retired-*` and before `staging -> last`
    (run / "last").rename(run / ".last.retired-0123456789ab")
    (run / ".last.partial-ba9876543210").mkdir()
    assert resolve_model_folder(run) == run / "last"
    assert json.loads((run / "last" / CONFIG_FILE).read_text())["step"] == 9
    assert sorted(path.name for path in run.iterdir()) == ["last"]


def test_run_folder_resolves_to_best_then_last(tmp_path):
    objective, modules = _trained_like_modules(seed=8)
    run = tmp_path / "run"
    with pytest.raises(FileNotFoundError):
        resolve_model_folder(run)
    save_model(run / "last", objective, modules, 16, extra={"step": 4})
    assert resolve_model_folder(run) == run / "last"
    save_model(run / "best", objective, modules, 16, extra={"step": 2})
    assert resolve_model_folder(run) == run / "best"
    assert load_model(run).metadata["step"] == 2
    assert load_model(run / "last").metadata["step"] == 4
