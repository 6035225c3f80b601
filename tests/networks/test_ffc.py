"""FFC building blocks: the Fourier unit against closed forms, channel splits, FP32 FFTs."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from flatlands.networks.ffc import (
    FFC,
    FFC_BN_ACT,
    FFCResnetBlock,
    FourierUnit,
    SpectralTransform,
    concat_pair,
    split_channels,
)


def identity_spectral_conv(unit: FourierUnit) -> None:
    """Make the unit's 1x1 spectral convolution the identity on (re, im) channels."""
    with torch.no_grad():
        unit.conv.weight.copy_(torch.eye(unit.conv.out_channels)[:, :, None, None])


def linear_unit(channels: int) -> FourierUnit:
    """A Fourier unit without BatchNorm and ReLU (a linear map of the spectrum)."""
    unit = FourierUnit(channels, channels)
    unit.bn, unit.relu = nn.Identity(), nn.Identity()
    return unit


def test_fourier_unit_with_identity_weights_round_trips_any_input() -> None:
    torch.manual_seed(0)
    unit = linear_unit(3)
    identity_spectral_conv(unit)
    x = torch.randn(2, 3, 16, 12)  # odd number of rfft bins (12 // 2 + 1 = 7), non-square
    assert torch.allclose(unit(x), x, atol=1e-5)


@pytest.mark.parametrize("value", [0.7, -0.7])
def test_constant_input_has_only_a_dc_term_so_the_relu_gives_max_of_value_and_zero(
    value: float,
) -> None:
    # rfft2 (ortho) of a constant c on h x w is c * sqrt(h w) at DC and 0 elsewhere; identity
    # conv and identity BatchNorm (eval, mean 0, var 1, eps 0) keep it; the ReLU keeps a
    # positive DC and zeroes a negative one, so the unit returns max(c, 0) everywhere.
    unit = FourierUnit(2, 2).eval()
    identity_spectral_conv(unit)
    unit.bn.eps = 0.0
    x = torch.full((1, 2, 8, 8), value)
    assert torch.allclose(unit(x), torch.full_like(x, max(value, 0.0)), atol=1e-6)


def test_multiplying_the_spectrum_by_i_turns_a_cosine_into_minus_a_sine() -> None:
    # (re, im) -> (-im, re) is multiplication by i; with Hermitian symmetry this maps
    # cos(w n) to -sin(w n) along the rfft axis (a quarter-period phase shift).
    unit = linear_unit(1)
    with torch.no_grad():
        unit.conv.weight.copy_(torch.tensor([[0.0, -1.0], [1.0, 0.0]])[:, :, None, None])
    width, frequency = 16, 3
    columns = torch.arange(width, dtype=torch.float32)
    phase = 2 * math.pi * frequency * columns / width
    x = torch.cos(phase).expand(1, 1, 8, width)
    expected = -torch.sin(phase).expand(1, 1, 8, width)
    assert torch.allclose(unit(x), expected, atol=1e-5)


def record_input_dtypes(module: nn.Module, dtypes: list[torch.dtype]) -> None:
    module.register_forward_pre_hook(lambda _, inputs: dtypes.append(inputs[0].dtype))


def test_fourier_unit_runs_in_float32_under_bfloat16_autocast() -> None:
    unit = FourierUnit(4, 4)
    spectral: list[torch.dtype] = []
    record_input_dtypes(unit.conv, spectral)
    spatial = nn.Conv2d(4, 4, 1)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        features = spatial(torch.randn(2, 4, 8, 8))  # autocast is on: bfloat16 here
        out = unit(features)
    assert features.dtype == torch.bfloat16
    assert spectral == [torch.float32]
    assert out.dtype == torch.bfloat16 and out.shape == features.shape


def test_channel_split_truncates_the_global_share() -> None:
    assert split_channels(512, 0.75) == (128, 384)
    assert split_channels(10, 0.75) == (3, 7)  # int(7.5) = 7 global, as LaMa
    assert split_channels(64, 0.0) == (64, 0)
    with pytest.raises(ValueError):
        split_channels(8, 1.5)


def test_ffc_has_the_four_paths_of_its_split_and_adds_them() -> None:
    torch.manual_seed(0)
    layer = FFC(16, 8, kernel_size=3, ratio_gin=0.75, ratio_gout=0.5, padding=1)
    assert layer.in_split == (4, 12) and layer.out_split == (4, 4)
    assert layer.conv_l2l.in_channels == 4 and layer.conv_l2l.out_channels == 4
    assert layer.conv_g2l.in_channels == 12 and layer.conv_l2g.out_channels == 4
    x_local, x_global = torch.randn(2, 4, 8, 8), torch.randn(2, 12, 8, 8)
    layer.eval()
    out_local, out_global = layer((x_local, x_global))
    assert torch.allclose(out_local, layer.conv_l2l(x_local) + layer.conv_g2l(x_global))
    assert torch.allclose(out_global, layer.conv_l2g(x_local) + layer.spectral_g2g(x_global))


def test_ffc_without_global_input_or_output_has_no_such_paths() -> None:
    local_only = FFC(8, 8, kernel_size=3, ratio_gin=0.0, ratio_gout=0.0, padding=1)
    assert local_only.conv_l2g is None and local_only.conv_g2l is None
    assert local_only.spectral_g2g is None
    out_local, out_global = local_only(torch.randn(1, 8, 8, 8))  # a plain tensor = local
    assert out_global is None and out_local.shape == (1, 8, 8, 8)

    splitting = FFC(8, 16, kernel_size=3, ratio_gin=0.0, ratio_gout=0.75, stride=2, padding=1)
    out_local, out_global = splitting(torch.randn(1, 8, 8, 8))
    assert out_local.shape == (1, 4, 4, 4) and out_global.shape == (1, 12, 4, 4)
    assert splitting.spectral_g2g is None and splitting.conv_g2l is None


def test_spectral_transform_halves_with_stride_two_and_supports_the_lfu() -> None:
    torch.manual_seed(0)
    assert SpectralTransform(8, 16, stride=2)(torch.randn(2, 8, 16, 16)).shape == (2, 16, 8, 8)
    with_lfu = SpectralTransform(8, 16, enable_lfu=True)
    assert with_lfu.lfu is not None
    assert with_lfu(torch.randn(2, 8, 16, 16)).shape == (2, 16, 16, 16)
    with pytest.raises(ValueError):
        SpectralTransform(8, 12, enable_lfu=True)  # 12 / 2 = 6 channels: no quarter split


def test_resnet_block_is_the_identity_when_its_last_norm_outputs_zero() -> None:
    # zero scale and shift in the second layer's BatchNorms: the branch is ReLU(0) = 0
    torch.manual_seed(0)
    block = FFCResnetBlock(16, ratio_global=0.75)
    for norm in (block.conv2.bn_local, block.conv2.bn_global):
        nn.init.zeros_(norm.weight)
        nn.init.zeros_(norm.bias)
    x = (torch.randn(2, 4, 8, 8), torch.randn(2, 12, 8, 8))
    out = block(x)
    assert torch.equal(out[0], x[0]) and torch.equal(out[1], x[1])


def test_ffc_bn_act_normalises_each_group_and_concat_orders_local_first() -> None:
    torch.manual_seed(0)
    layer = FFC_BN_ACT(8, 8, kernel_size=1, ratio_gin=0.5, ratio_gout=0.75, activation="identity")
    assert layer.bn_local.num_features == 2 and layer.bn_global.num_features == 6
    out = layer((torch.randn(4, 4, 6, 6), torch.randn(4, 4, 6, 6)))
    for group in out:  # training-mode BN, unit scale, zero shift: batch mean 0, variance 1
        assert torch.allclose(group.mean(dim=(0, 2, 3)), torch.zeros(group.shape[1]), atol=1e-5)
        assert torch.allclose(
            group.var(dim=(0, 2, 3), unbiased=False), torch.ones(group.shape[1]), atol=1e-3
        )
    merged = concat_pair(out)
    assert torch.equal(merged[:, :2], out[0]) and torch.equal(merged[:, 2:], out[1])
