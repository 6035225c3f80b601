"""LaMa generator and PatchGAN discriminator: shapes, the paper topology, image-wide receptive
field, FP32 FFTs under autocast, gradient checkpointing."""

from __future__ import annotations

import copy
import itertools

import pytest
import torch
from torch import nn

from flatlands.networks.discriminator import NLayerDiscriminator, PatchDiscriminatorConfig
from flatlands.networks.ffc import FourierUnit
from flatlands.networks.lama import LamaConfig, LamaGenerator


def tiny_config(**overrides) -> LamaConfig:
    values = {"base_channels": 4, "n_downsampling": 3, "n_blocks": 1, **overrides}
    return LamaConfig(**values)


@pytest.mark.parametrize("size", [64, 128, 256])
def test_generator_returns_one_logit_per_cell(size: int) -> None:
    torch.manual_seed(0)
    net = LamaGenerator(tiny_config()).eval()
    model_input = torch.randint(0, 2, (2, 2, size, size)).float()
    with torch.no_grad():
        logits = net(model_input)
    assert logits.shape == (2, 1, size, size)
    assert logits.dtype == torch.float32 and torch.isfinite(logits).all()


def test_cpu_preset_runs_at_the_cpu_resolution() -> None:
    net = LamaGenerator(LamaConfig.cpu()).eval()
    with torch.no_grad():
        assert net(torch.zeros(1, 2, 64, 64)).shape == (1, 1, 64, 64)


def test_inputs_must_have_two_channels_and_sides_divisible_by_the_downsampling() -> None:
    net = LamaGenerator(tiny_config())
    with pytest.raises(ValueError, match="divisible by 8"):
        net(torch.zeros(1, 2, 60, 64))
    with pytest.raises(ValueError, match=r"\(N, 2, h, w\)"):
        net(torch.zeros(1, 3, 64, 64))


def test_paper_preset_is_lamas_ffc_resnet_075() -> None:
    config = LamaConfig.paper()
    assert (config.base_channels, config.n_downsampling, config.n_blocks) == (64, 3, 9)
    assert config.ratio_global == 0.75 and not config.enable_lfu
    assert (config.in_channels, config.out_channels) == (2, 1)
    net = LamaGenerator(config)
    # stem and the first two downsamplings are local; the last one splits 128 / 384
    assert net.stem.ffc.out_split == (64, 0)
    assert [layer.ffc.out_split for layer in net.down] == [(128, 0), (256, 0), (128, 384)]
    for block in net.blocks:
        assert block.conv1.ffc.in_split == (128, 384) == block.conv2.ffc.out_split
        assert block.conv1.ffc.spectral_g2g.fu.conv.in_channels == 384  # 2 x 192 spectrum
    assert [m.out_channels for m in net.up if isinstance(m, nn.ConvTranspose2d)] == [256, 128, 64]
    parameters = sum(p.numel() for p in net.parameters())
    assert 26.5e6 < parameters < 27.5e6  # LaMa-Fourier's reported 27 M


def test_global_branch_gives_an_image_wide_receptive_field() -> None:
    # A cell in one corner changes the output in the opposite corner only through the
    # spectral path: with ratio_global 0 (ordinary convolutions) the output there is unchanged.
    torch.manual_seed(0)
    size = 128
    model_input = torch.randint(0, 2, (1, 2, size, size)).double()
    changed = model_input.clone()
    changed[0, :, -4:, -4:] = 1.0 - changed[0, :, -4:, -4:]
    for ratio, reaches in ((0.75, True), (0.0, False)):
        net = LamaGenerator(tiny_config(ratio_global=ratio)).double().eval()
        with torch.no_grad():
            before, after = net(model_input)[0, 0, :4, :4], net(changed)[0, 0, :4, :4]
        assert (not torch.equal(before, after)) == reaches


def test_fourier_units_run_in_float32_while_the_rest_autocasts_to_bfloat16() -> None:
    torch.manual_seed(0)
    net = LamaGenerator(tiny_config()).eval()
    spectral: list[torch.dtype] = []
    for module in net.modules():
        if isinstance(module, FourierUnit):
            module.conv.register_forward_pre_hook(lambda _, x: spectral.append(x[0].dtype))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        logits = net(torch.rand(1, 2, 64, 64))
    assert logits.dtype == torch.bfloat16  # autocast is active around the spatial layers
    assert spectral and set(spectral) == {torch.float32}


def test_gradient_checkpointing_changes_neither_outputs_gradients_nor_running_stats() -> None:
    torch.manual_seed(0)
    plain = LamaGenerator(tiny_config(n_blocks=2)).train()
    checkpointed = LamaGenerator(tiny_config(n_blocks=2, gradient_checkpointing=True)).train()
    checkpointed.load_state_dict(plain.state_dict())
    model_input = torch.randint(0, 2, (2, 2, 64, 64)).float()
    outputs = []
    for net in (plain, checkpointed):
        out = net(model_input)
        out.square().mean().backward()
        outputs.append(out.detach())
    assert torch.allclose(outputs[0], outputs[1], atol=1e-5)
    for (name, a), (_, b) in zip(
        plain.named_parameters(), checkpointed.named_parameters(), strict=True
    ):
        assert torch.allclose(a.grad, b.grad, atol=1e-5, rtol=1e-4), name
    for (name, a), (_, b) in zip(plain.named_buffers(), checkpointed.named_buffers(), strict=True):
        assert torch.allclose(a.float(), b.float(), atol=1e-6), name  # updated once, not twice


@pytest.mark.parametrize("size", [64, 128, 256])
def test_discriminator_returns_patch_logits_and_every_hidden_stage(size: int) -> None:
    torch.manual_seed(0)
    config = PatchDiscriminatorConfig.cpu()
    net = NLayerDiscriminator(config)
    logits, features = net(torch.rand(2, 1, size, size))
    # 4x4 kernels, padding 2: stride 2 maps s -> s / 2 + 1, stride 1 maps s -> s + 1
    sides = [size // 2 + 1]
    for _ in range(config.n_layers - 1):
        sides.append(sides[-1] // 2 + 1)
    sides.append(sides[-1] + 1)
    assert [f.shape[1] for f in features] == [16, 32, 64, 128, 256]
    assert [f.shape[-1] for f in features] == sides
    assert logits.shape == (2, 1, sides[-1] + 1, sides[-1] + 1) == (2, 1, size // 16 + 3,
                                                                     size // 16 + 3)


def test_discriminator_paper_preset_is_pix2pixhd_nlayer_with_four_layers() -> None:
    widths = [64, 128, 256, 512, 512]
    expected = 16 * 1 * 64 + 64  # first stage: conv with bias, no norm
    for c_in, c_out in itertools.pairwise(widths):
        expected += 16 * c_in * c_out + c_out + 2 * c_out  # conv + BatchNorm
    expected += 16 * 512 + 1  # head
    net = NLayerDiscriminator(PatchDiscriminatorConfig.paper())
    assert sum(p.numel() for p in net.parameters()) == expected
    assert LamaConfig.paper().discriminator_config() == PatchDiscriminatorConfig.paper()
    assert LamaConfig.cpu().discriminator_config() == PatchDiscriminatorConfig.cpu()


def test_generator_config_rebuilds_an_identical_network() -> None:
    torch.manual_seed(0)
    config = tiny_config()
    net = LamaGenerator(config).eval()
    rebuilt = LamaGenerator(copy.deepcopy(config)).eval()
    rebuilt.load_state_dict(net.state_dict())
    model_input = torch.rand(1, 2, 64, 64)
    with torch.no_grad():
        assert torch.equal(net(model_input), rebuilt(model_input))
