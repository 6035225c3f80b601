"""``flatlands train --model NAME=VALUE`` parsing."""

from __future__ import annotations

import pytest

from flatlands.cli import main
from flatlands.commands.train import model_overrides


def test_model_overrides_parse_json_values_else_strings():
    assert model_overrides(["discriminator_lr_scale=0.1", "n_blocks=3", "kind=wide",
                            "flags=[1, 2]"]) == {
        "discriminator_lr_scale": 0.1, "n_blocks": 3, "kind": "wide", "flags": [1, 2]}
    with pytest.raises(ValueError, match="NAME=VALUE"):
        model_overrides(["n_blocks"])


def test_unknown_model_field_is_a_usage_error(tmp_path, capsys):
    assert main(["train", "--method", "unet", "--data", str(tmp_path), "--model", "bogus=1",
                 "--out", str(tmp_path / "run")]) == 2
    assert "--model bogus=1: UNetConfig has no field 'bogus'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
