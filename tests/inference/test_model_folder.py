"""Model folders record the SHA-256 of their weights; loading checks it and names the file."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch

from flatlands.errors import FlatLandsDataError
from flatlands.inference.model_folder import CHECKSUM_KEY, CONFIG_FILE, WEIGHTS_FILE, load_model
from flatlands.networks import UNetConfig
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.masked_bce import UNetObjective

TINY = UNetConfig(base_channels=4, depth=2, norm_groups=2)


@pytest.fixture
def model_folder(tmp_path):
    objective = UNetObjective(TINY)
    torch.manual_seed(0)
    return save_model(tmp_path / "model", objective, objective.build_modules(), resolution=16)


def test_config_records_the_sha256_of_the_weights(model_folder) -> None:
    config = json.loads((model_folder / CONFIG_FILE).read_text())
    assert config[CHECKSUM_KEY] == hashlib.sha256(
        (model_folder / WEIGHTS_FILE).read_bytes()).hexdigest()
    assert load_model(model_folder).family.name == "unet"


def test_a_flipped_byte_is_refused_naming_the_weights(model_folder) -> None:
    path = model_folder / WEIGHTS_FILE
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x01  # inside a tensor: safetensors alone would load it silently
    path.write_bytes(bytes(data))
    with pytest.raises(FlatLandsDataError, match="SHA-256") as error:
        load_model(model_folder)
    assert error.value.where == str(path)


def test_a_folder_without_a_checksum_still_loads(model_folder) -> None:
    config = json.loads((model_folder / CONFIG_FILE).read_text())
    del config[CHECKSUM_KEY]
    (model_folder / CONFIG_FILE).write_text(json.dumps(config))
    assert load_model(model_folder).resolution == 16


def test_weights_of_another_architecture_are_refused(model_folder, tmp_path) -> None:
    other = UNetObjective(UNetConfig(base_channels=8, depth=2, norm_groups=2))
    save_model(tmp_path / "other", other, other.build_modules(), resolution=16)
    (model_folder / WEIGHTS_FILE).write_bytes((tmp_path / "other" / WEIGHTS_FILE).read_bytes())
    config = json.loads((model_folder / CONFIG_FILE).read_text())
    config[CHECKSUM_KEY] = hashlib.sha256((model_folder / WEIGHTS_FILE).read_bytes()).hexdigest()
    (model_folder / CONFIG_FILE).write_text(json.dumps(config))
    with pytest.raises(FlatLandsDataError, match="does not fit"):
        load_model(model_folder)


def test_a_sampler_folder_keeps_one_flat_model_object_and_inference_reads_its_network(
        tmp_path) -> None:
    from flatlands.inference.generative import DiffusionConfig, DiffusionFamily
    from flatlands.networks.denoiser import DenoiserUNetConfig
    from flatlands.training.objectives.generative import DiffusionObjective, GenerativeRecipe

    network = DenoiserUNetConfig(base_channels=8, channel_multipliers=(1, 2, 2, 2), norm_groups=4,
                                 attention_heads=2, encoder_channels=8, blocks_per_level=1)
    objective = DiffusionObjective(DiffusionConfig(network, timesteps=500),
                                   GenerativeRecipe(condition_dropout=0.2, ema_decay=0.5))
    folder = save_model(tmp_path / "diffusion", objective, objective.build_modules(),
                        resolution=16)
    model = json.loads((folder / CONFIG_FILE).read_text())["model"]
    network_fields = set(json.loads(json.dumps(network.__dict__)))
    # the format written before recipes were split: network + schedule + recipe, flat
    assert set(model) == network_fields | {"timesteps", "schedule_offset",
                                           "condition_dropout", "ema_decay"}
    assert (model["timesteps"], model["condition_dropout"], model["ema_decay"]) == (500, 0.2, 0.5)
    loaded = load_model(folder)
    assert isinstance(loaded.family, DiffusionFamily)
    assert loaded.family.model_config == DiffusionConfig(network, timesteps=500)
    assert loaded.family.alpha_bar.shape == (500,)
    assert set(loaded.modules) == {"generator"}  # the average; "online" is training's
    again = DiffusionObjective.from_saved(model)
    assert again.recipe == objective.recipe and again.model_config == objective.model_config
    # a velocity-trained model says so, and loads as one
    velocity = DiffusionObjective(DiffusionConfig(network, timesteps=500, prediction="v"))
    folder = save_model(tmp_path / "velocity", velocity, velocity.build_modules(), resolution=16)
    assert json.loads((folder / CONFIG_FILE).read_text())["model"]["prediction"] == "v"
    assert load_model(folder).family.model_config.prediction == "v"


def test_on_a_cpu_the_convolutions_are_channels_last_with_the_same_outputs(model_folder):
    loaded = load_model(model_folder)
    weights = [p for module in loaded.modules.values() for p in module.parameters()
               if p.dim() == 4]
    assert all(p.is_contiguous(memory_format=torch.channels_last) for p in weights)
    # (a 1 x 1 kernel or one input channel is contiguous in both layouts)
    assert any(not p.is_contiguous() for p in weights)
    # the same network in the default (NCHW) layout, from the same weights
    reference = UNetObjective(TINY).build_modules()
    for name, module in reference.items():
        module.load_state_dict({key: value.contiguous() for key, value
                                in loaded.modules[name].state_dict().items()})
        module.eval()
    torch.manual_seed(1)
    inputs = torch.rand(3, 2, 16, 16)
    with torch.no_grad():
        for name, module in reference.items():
            assert torch.allclose(loaded.modules[name](inputs), module(inputs), atol=1e-5)
