"""``fm_residual``: flow matching of the residual around a frozen U-Net."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr

import numpy as np
import pytest
import torch

from flatlands.cli import main
from flatlands.inference.model_folder import load_model
from flatlands.inference.residual import ResidualFMConfig
from flatlands.io.release import write_release
from flatlands.methods import create_method
from flatlands.observation import Observation
from flatlands.sampling import floor_probability, to_signal
from flatlands.training.checkpoint import save_model
from flatlands.training.objectives.masked_bce import UNetObjective
from flatlands.training.objectives.residual import ResidualFMObjective

TINY_UNET = dict(base_channels=4, depth=2, norm_groups=2)
TINY_DENOISER = dict(base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1,
                     norm_groups=4, attention_heads=2, encoder_channels=8)


def _unet_folder(root):
    torch.manual_seed(1)
    objective = UNetObjective.from_saved(TINY_UNET)
    modules = objective.build_modules()
    return save_model(root / "unet" / "best", objective, modules, resolution=32)


def _residual_folder(root, unet, *, zero_velocity: bool):
    torch.manual_seed(2)
    objective = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET,
                                                "mean_model": str(unet)})
    modules = objective.build_modules()
    if not zero_velocity:
        with torch.no_grad():  # the zero-initialised head would make the velocity 0
            for name, parameter in modules["generator"].denoiser.named_parameters():
                if name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                    torch.nn.init.normal_(parameter, std=0.2)
    name = "zero" if zero_velocity else "random"
    return save_model(root / name / "best", objective, modules, resolution=32)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("residual")
    unet = _unet_folder(root)
    return {"unet": unet, "zero": _residual_folder(root, unet, zero_velocity=True),
            "random": _residual_folder(root, unet, zero_velocity=False)}


def test_a_zero_velocity_samples_the_mean_plus_the_noise(folders):
    """Closed form: with velocity 0 Heun leaves the residual at its noise z, so a sample is
    m + z on U and the evidence signal on the observed cells (clamped at t = 1)."""
    loaded = load_model(folders["zero"])
    family, network = loaded.family, loaded.generator
    rng = np.random.default_rng(4)
    observed_floor = torch.from_numpy(rng.random((2, 1, 32, 32)) > 0.5).float()
    unobserved = torch.zeros((2, 1, 32, 32))
    unobserved[:, :, 8:30, 4:20] = 1
    observed_floor = observed_floor * (1 - unobserved)
    noise = torch.randn((2, 1, 32, 32), generator=torch.Generator().manual_seed(3))
    signal = family.sample(network, observed_floor, unobserved, noise, steps=3)
    unet = load_model(folders["unet"]).generator
    with torch.no_grad():
        mean = 2 * torch.sigmoid(unet(torch.cat([observed_floor, unobserved], 1))) - 1
    inside = unobserved > 0.5
    torch.testing.assert_close(signal[inside], (mean + noise)[inside], atol=1e-5, rtol=0)
    torch.testing.assert_close(signal[~inside], to_signal(observed_floor)[~inside], atol=1e-5,
                               rtol=0)
    assert floor_probability(signal).min() >= 0


def test_the_saved_folder_holds_the_mean_unet_and_its_config(folders):
    loaded = load_model(folders["random"])
    config = loaded.family.model_config
    assert isinstance(config, ResidualFMConfig)
    assert config.network.condition_channels == 3 and config.mean.base_channels == 4
    unet = load_model(folders["unet"]).generator.state_dict()
    for key, tensor in loaded.generator.mean.state_dict().items():
        assert torch.equal(tensor, unet[key])
    saved = json.loads((folders["random"] / "config.json").read_text())["model"]
    assert saved["mean"]["depth"] == 2 and saved["mean_model"] == str(folders["unet"])
    assert ResidualFMConfig.from_dict(ResidualFMConfig.cpu().to_dict()) == ResidualFMConfig.cpu()


def test_samples_keep_the_evidence_differ_and_repeat_under_a_seed(folders, block_evidence):
    method = create_method("fm_residual", folders["random"], steps=3, device="cpu")
    assert method.stochastic and method.settings() == {"steps": 3, "guidance": 0.0, "nfe": 6}
    observed_floor, unobserved = block_evidence(2)
    samples = method.complete(observed_floor, unobserved, samples=3, seed=[1, 2])
    for index in range(2):
        for k in range(3):
            outside = ~unobserved[index]
            assert np.array_equal(samples[index, k][outside], observed_floor[index][outside])
    assert not np.array_equal(samples[0, 0], samples[0, 1])
    assert np.array_equal(samples, method.complete(observed_floor, unobserved, samples=3,
                                                   seed=[1, 2]))
    # unguided: one network row per solver evaluation
    assert method.stats.network_rows == method.nfe == 6
    assert create_method("fm_residual", folders["random"], device="cpu").steps == 5


def test_training_moves_the_denoiser_and_never_the_mean(folders):
    objective = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET,
                                                "mean_model": str(folders["unet"]),
                                                "ema_decay": 0.0})
    modules = objective.build_modules()
    network = modules["generator"]
    before = {name: tensor.clone() for name, tensor in network.state_dict().items()}
    optimizer = torch.optim.AdamW([p for p in network.parameters() if p.requires_grad],
                                  lr=1e-2)
    rng = np.random.default_rng(0)
    batch = {key: torch.from_numpy(rng.random((2, 1, 32, 32)) > 0.5).float()
             for key in ("observed_floor", "unobserved", "floor", "valid", "eval_mask")}
    for step in range(2):
        logged = objective.training_step(modules, {"generator": optimizer}, batch, step)
    assert np.isfinite(logged["loss"])
    after = network.state_dict()
    assert all(torch.equal(after[name], before[name]) for name in before
               if name.startswith("mean."))
    assert any(not torch.equal(after[name], before[name]) for name in before
               if name.startswith("denoiser."))


def test_a_mean_model_of_another_method_is_refused(folders):
    objective = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean": TINY_UNET,
                                                "mean_model": str(folders["random"])})
    with pytest.raises(ValueError, match="fm_residual model, not a unet"):
        objective.build_modules()
    other = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean_model": str(folders["unet"])})
    with pytest.raises(ValueError, match="not the configured"):
        other.build_modules()
    with pytest.raises(ValueError, match="mean_model=FOLDER"):
        ResidualFMObjective.from_saved(TINY_DENOISER).build_modules()


def _observation(obs_id: str, split: str, rng: np.random.Generator) -> Observation:
    floor = np.zeros((256, 256), dtype=bool)
    top, left = rng.integers(0, 64, 2)
    floor[top:top + 180, left:left + 170] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[140:, 60:200] = True
    return Observation(obs_id=obs_id, floor=floor, valid=np.ones((256, 256), dtype=bool),
                       observed_floor=floor & seen, unobserved=~seen, split=split,
                       source="ScanNet")


def test_train_then_evaluate_from_the_command_line(folders, tmp_path, capsys):
    rng = np.random.default_rng(6)
    data = tmp_path / "release"
    write_release([_observation(f"tr{i}", "train", rng) for i in range(3)]
                  + [_observation(f"te{i}", "test", rng) for i in range(2)], data)
    run = tmp_path / "run"
    command = ["train", "--method", "fm_residual", "--data", str(data), "--out", str(run),
               "--steps", "2", "--batch-size", "2", "--resolution", "32", "--workers", "0",
               "--device", "cpu", "--quiet", "--model", "mean={\"base_channels\": 4, "
               "\"depth\": 2, \"norm_groups\": 2}"]
    for field, value in TINY_DENOISER.items():
        command += ["--model", f"{field}={json.dumps(value)}"]
    with redirect_stderr(io.StringIO()) as printed:
        assert main([*command, "--model", f"mean_model={folders['unet']}"]) == 0
    assert "flatlands train: warning: " in printed.getvalue()
    assert "no val split" in printed.getvalue()
    assert json.loads((run / "last" / "config.json").read_text())["step"] == 2
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "fm_residual", "--checkpoint",
                 str(run), "-K", "2", "--steps", "2", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["n"] == 2
    capsys.readouterr()
    # a mean model that is not a U-Net: exit 2 naming the rule
    with pytest.raises(SystemExit) as stopped:
        main([*command, "--out", str(tmp_path / "bad"),
              "--model", f"mean_model={folders['random']}"])
    assert stopped.value.code == 2
    assert "not a unet" in capsys.readouterr().err


def test_the_mean_can_be_a_shipped_model_id():
    from flatlands import zoo
    from flatlands.commands.train import resolve_reference

    shipped = zoo.default_model("unet", "open")
    if shipped is None:
        pytest.skip("no shipped open-conditioning unet")
    assert resolve_reference("", "open") == shipped.id
    assert resolve_reference("runs/unet", "open") == "runs/unet"
    from flatlands.networks import UNetConfig

    cpu = {"base_channels": UNetConfig.cpu().base_channels,
           "norm_groups": UNetConfig.cpu().norm_groups}
    objective = ResidualFMObjective.from_saved({**TINY_DENOISER, "mean": cpu,
                                                "mean_model": shipped.id})
    state = objective.mean_state()
    weights = load_model(shipped.folder).generator.state_dict()
    assert state.keys() == weights.keys()
    assert all(torch.equal(state[key], weights[key]) for key in state)
    if zoo.default_model("unet", "paper") is None:
        with pytest.raises(ValueError, match="no shipped unet for the paper conditioning"):
            resolve_reference("", "paper")
