"""The model zoo: shipping a run (inference modules only, fp16, checksummed), the index,
the default model a learned method uses without a checkpoint, and ``flatlands models``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import flatlands.zoo as zoo
from flatlands.cli import main
from flatlands.evaluation.sources import method_source
from flatlands.inference.model_folder import CHECKSUM_KEY, load_model, sha256_of
from flatlands.methods import create_method
from flatlands.networks import UNetConfig
from flatlands.networks.denoiser import DenoiserUNetConfig
from flatlands.networks.lama import LamaConfig
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.generative import FlowMatchingObjective, GenerativeRecipe
from flatlands.training.objectives.lama import LamaObjective
from flatlands.training.objectives.masked_bce import UNetObjective


def _unet_run(tmp_path, conditioning="open"):
    from flatlands.training.config import TrainConfig

    torch.manual_seed(0)
    objective = UNetObjective(UNetConfig(base_channels=4, depth=2, norm_groups=2))
    config = TrainConfig.cpu("unet", conditioning=conditioning, resolution=32)
    return save_model(tmp_path / "runs" / "unet" / "best", objective,
                      objective.build_modules(), resolution=32, train_config=config,
                      extra={"step": 123})


def _entry(model_id, method="unet", conditioning="open", **values):
    return zoo.ShippedModel(id=model_id, method=method, conditioning=conditioning,
                            resolution=0, parameters=0, dtype="", data="tiny test data",
                            steps=123, **values)


def test_a_shipped_model_is_an_fp16_inference_folder_with_its_checksum(empty_zoo, tmp_path):
    run = _unet_run(tmp_path)
    shipped = zoo.ship_model(run, _entry("unet-tiny-open", rebuild=("flatlands train ...",)))
    folder = empty_zoo / "unet-tiny-open"
    assert shipped.folder == folder and shipped.resolution == 32 and shipped.dtype == "float16"
    weights = load_file(folder / "model.safetensors")
    assert all(t.dtype == torch.float16 for t in weights.values() if t.is_floating_point())
    config = json.loads((folder / "config.json").read_text())
    assert config[CHECKSUM_KEY] == sha256_of(folder / "model.safetensors")
    assert config["train"]["conditioning"] == "open" and config["step"] == 123
    original, loaded = load_model(run), load_model(folder)
    assert shipped.parameters == sum(p.numel() for p in original.generator.parameters())
    for a, b in zip(original.generator.state_dict().values(),
                    loaded.generator.state_dict().values(), strict=True):
        assert torch.allclose(a.float(), b.float(), atol=1e-3 * (1 + a.abs().max()))
    index = json.loads((empty_zoo / "index.json").read_text())
    assert [m["id"] for m in index["models"]] == ["unet-tiny-open"]
    assert zoo.shipped_models() == [shipped]


def test_the_default_model_is_used_without_a_checkpoint_for_its_conditioning(
        empty_zoo, tmp_path):
    zoo.ship_model(_unet_run(tmp_path), _entry("unet-tiny-open"))
    method = create_method("unet", conditioning="open")
    assert method.model.folder == empty_zoo / "unet-tiny-open"
    with pytest.raises(ValueError, match=r"no shipped model for the paper conditioning.*"
                                         r"unet-tiny-open \(open\)"):
        create_method("unet")
    source = method_source("unet", None, 1, 0, "open")
    assert source.label == "unet (unet-tiny-open) [open]"
    obs_floor = np.zeros((1, 256, 256), bool)
    obs_floor[0, 200:, 100:150] = True
    unobserved = np.ones((1, 256, 256), bool)
    unobserved[0, 200:, 100:160] = False
    samples = method.complete(obs_floor, unobserved, 2, [7])
    assert np.array_equal(samples[0][:, ~unobserved[0]],
                          np.broadcast_to(obs_floor[0][~unobserved[0]], (2, 60 * 56)))


def test_a_new_default_replaces_the_old_one_and_ids_stay_unique(empty_zoo, tmp_path):
    run = _unet_run(tmp_path)
    zoo.ship_model(run, _entry("unet-a"))
    zoo.ship_model(run, _entry("unet-b"))
    models = {m.id: m for m in zoo.shipped_models()}
    assert not models["unet-a"].default and models["unet-b"].default
    assert zoo.default_model("unet", "open").id == "unet-b"
    index = json.loads((empty_zoo / "index.json").read_text())
    index["models"].append(index["models"][0])
    (empty_zoo / "index.json").write_text(json.dumps(index))
    with pytest.raises(Exception, match="unique"):
        zoo.shipped_models()


def test_a_fusion_variant_serves_fused_maps_and_any_shipped_id_is_a_checkpoint(
        empty_zoo, tmp_path, capsys):
    from flatlands.workflows.fuse import fusion_checkpoint

    run = _unet_run(tmp_path)
    zoo.ship_model(run, _entry("unet-one-view"))
    assert zoo.fusion_model("unet") is None and fusion_checkpoint("unet") is None
    zoo.ship_model(run, _entry("unet-multi-view", default=False), fusion_default=True)
    assert zoo.fusion_model("unet").id == "unet-multi-view"
    assert fusion_checkpoint("unet") == str(empty_zoo / "unet-multi-view")
    assert zoo.fusion_model("pconv_unet") is None
    assert zoo.default_model("unet", "open").id == "unet-one-view"  # single views keep theirs
    assert create_method("unet", "unet-multi-view", conditioning="open").model.folder == (
        empty_zoo / "unet-multi-view")
    assert main(["models"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "[fuse default]" not in lines[0] and lines[1].endswith("[fuse default]")


def test_an_ema_sampler_ships_only_its_average(empty_zoo, tmp_path):
    torch.manual_seed(0)
    objective = FlowMatchingObjective(
        DenoiserUNetConfig(base_channels=8, channel_multipliers=(1, 2, 2, 2),
                           blocks_per_level=1, norm_groups=4, attention_heads=2,
                           encoder_channels=8), GenerativeRecipe(ema_decay=0.9))
    modules = objective.build_modules()
    assert set(modules) == {"generator", "online"}
    run = save_model(tmp_path / "fm", objective, modules, resolution=32)
    zoo.ship_model(run, _entry("fm-tiny", method="flow_matching"))
    keys = load_file(empty_zoo / "fm-tiny" / "model.safetensors")
    assert {key.partition(".")[0] for key in keys} == {"generator"}
    assert load_model(empty_zoo / "fm-tiny").family.name == "flow_matching"


def test_an_ensemble_ships_its_members_and_loads_as_lama_ensemble(empty_zoo, tmp_path):
    members = []
    for seed in (1, 2):
        torch.manual_seed(seed)
        objective = LamaObjective(LamaConfig(base_channels=4, n_downsampling=2, n_blocks=1,
                                             discriminator_channels=4, discriminator_layers=2))
        members.append(save_model(tmp_path / f"m{seed}", objective, objective.build_modules(),
                                  resolution=32))
    shipped = zoo.ship_model(None, _entry("ens", method="lama_ensemble"), members=members)
    assert sorted(p.name for p in shipped.folder.iterdir()) == ["member_0", "member_1"]
    keys = load_file(shipped.folder / "member_0" / "model.safetensors")
    assert {key.partition(".")[0] for key in keys} == {"generator"}  # no discriminator
    method = create_method("lama_ensemble", conditioning="open")
    samples = method.complete(np.zeros((1, 256, 256), bool), np.ones((1, 256, 256), bool), 2,
                              [0])
    assert samples.shape == (1, 2, 256, 256)


def test_models_command_lists_and_ships_with_scores(empty_zoo, tmp_path, capsys):
    run = _unet_run(tmp_path)
    assert main(["models"]) == 0
    assert "no shipped models" in capsys.readouterr().out
    from flatlands.io.release import write_release
    from flatlands.observation import Observation

    valid = np.ones((256, 256), bool)
    unobserved = valid.copy()
    unobserved[150:, 100:160] = False
    floor = valid.copy()
    floor[:40] = False  # a wall band in U: All-Floor's IoU on U is floor cells / U cells
    obs = Observation(obs_id="o1", floor=floor, observed_floor=floor & ~unobserved,
                      unobserved=unobserved, valid=valid, split="test", source="ScanNet")
    write_release([obs], tmp_path / "release")
    evaluated = tmp_path / "eval"
    assert main(["evaluate", "--data", str(tmp_path / "release"), "--method", "unet",
                 "--checkpoint", str(run), "--conditioning", "open", "--out", str(evaluated),
                 "--quiet"]) == 0
    iou = json.loads((evaluated / "summary.json").read_text())["fidelity"]["ID"]["iou"][0]
    baseline = tmp_path / "all_floor"
    assert main(["evaluate", "--data", str(tmp_path / "release"), "--method", "all_floor",
                 "--conditioning", "open", "--out", str(baseline), "--quiet"]) == 0
    assert main(["models", "ship", str(run), "--id", "unet-cli", "--data-description", "tiny",
                 "--score", f"tiny={evaluated}@{baseline}", "--rebuild", "flatlands train x"]
                ) == 0
    capsys.readouterr()
    assert main(["models"]) == 0
    printed = capsys.readouterr().out
    assert "unet-cli: unet, open conditioning, 32 x 32" in printed and "[default]" in printed
    assert f"tiny IoU {iou:.3f}" in printed
    entry = zoo.model_by_id("unet-cli")
    # six decimals, so the card's three-decimal cells round the evaluation once
    assert entry.scores["tiny"]["iou"] == round(iou, 6)
    floor_iou = (floor & unobserved).sum() / unobserved.sum()
    assert entry.scores["tiny"]["all_floor_iou"] == round(floor_iou, 6)
    # from the IoUs as evaluated, not from their roundings
    assert entry.scores["tiny"]["error_removed"] == round(1 - (1 - iou) / (1 - floor_iou), 6)
    assert entry.rebuild == ("flatlands train x",) and entry.steps == 123


@pytest.mark.parametrize("argv, shown", [(["list", "runs/unet"], "RUN"),
                                         (["card", "--fp32"], "--fp32"),
                                         (["--id", "x"], "--id")])
def test_a_ship_option_outside_ship_is_refused(argv, shown, capsys):
    with pytest.raises(SystemExit) as info:
        main(["models", *argv])
    action = argv[0] if argv[0] in ("list", "card") else "list"
    assert info.value.code == 2
    assert f"{shown} is for 'models ship', not 'models {action}'" in capsys.readouterr().err
