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
