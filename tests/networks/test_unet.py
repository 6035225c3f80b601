"""U-Net with GroupNorm: shapes, the paper preset's size, gradient checkpointing."""

from __future__ import annotations

import itertools

import pytest
import torch

from flatlands.networks import UNet, UNetConfig


def tiny_config(**overrides) -> UNetConfig:
    return UNetConfig(**{"base_channels": 4, "depth": 4, "norm_groups": 2, **overrides})


@pytest.mark.parametrize("size", [64, 128, 256])
def test_output_is_one_logit_per_cell_at_any_divisible_resolution(size: int) -> None:
    torch.manual_seed(0)
    net = UNet(tiny_config()).eval()
    model_input = torch.randint(0, 2, (2, 2, size, size)).float()
    with torch.no_grad():
        logits = net(model_input)
    assert logits.shape == (2, 1, size, size)
    assert logits.dtype == torch.float32
    assert torch.isfinite(logits).all()


def test_sides_not_divisible_by_two_to_the_depth_are_rejected() -> None:
    net = UNet(tiny_config(depth=3))
    with pytest.raises(ValueError, match="divisible by 8"):
        net(torch.zeros(1, 2, 60, 64))
    with pytest.raises(ValueError, match=r"\(N, 2, h, w\)"):
        net(torch.zeros(1, 3, 64, 64))


def test_widths_must_suit_the_group_count() -> None:
    with pytest.raises(ValueError, match="norm_groups"):
        UNetConfig(base_channels=12, norm_groups=8)
    with pytest.raises(ValueError, match=r"base_channels \(0\) must be a positive multiple"):
        UNetConfig(base_channels=0, norm_groups=8)  # 0 is a multiple of 8, and no network


def double_conv_parameters(c_in: int, c_out: int) -> int:
    """Two bias-free 3 x 3 convolutions and two GroupNorms (scale and shift)."""
    return 9 * c_in * c_out + 9 * c_out * c_out + 2 * 2 * c_out


def test_paper_preset_is_the_original_unet_topology() -> None:
    config = UNetConfig.paper()
    widths = [64, 128, 256, 512, 1024]
    assert config.widths == tuple(widths)
    expected = double_conv_parameters(2, 64)
    expected += sum(double_conv_parameters(a, b) for a, b in itertools.pairwise(widths))
    for deep, shallow in zip(widths[:0:-1], widths[-2::-1], strict=True):
        expected += 4 * deep * shallow + shallow  # 2 x 2 up-convolution with bias
        expected += double_conv_parameters(2 * shallow, shallow)
    expected += 64 * 1 + 1  # 1 x 1 head
    net = UNet(config)
    assert sum(p.numel() for p in net.parameters()) == expected
    assert 30e6 < expected < 32e6  # the original U-Net's ~31 M


def test_gradient_checkpointing_changes_neither_outputs_nor_gradients() -> None:
    torch.manual_seed(1)
    plain = UNet(tiny_config(depth=3))
    checkpointed = UNet(tiny_config(depth=3, gradient_checkpointing=True))
    checkpointed.load_state_dict(plain.state_dict())
    model_input = torch.randint(0, 2, (2, 2, 32, 32)).float()
    target = torch.rand(2, 1, 32, 32)
    outputs = []
    for net in (plain, checkpointed):
        net.train()
        logits = net(model_input)
        ((logits - target) ** 2).mean().backward()
        outputs.append(logits.detach())
    torch.testing.assert_close(outputs[0], outputs[1], rtol=0, atol=1e-6)
    for (name, p), q in zip(plain.named_parameters(), checkpointed.parameters(), strict=True):
        assert q.grad is not None, name
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-5, atol=1e-7, msg=name)
