"""Partial convolution (hand-worked mask update) and the PConv-UNet built from it."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from flatlands.networks import PartialConv2d, PConvUNet, PConvUNetConfig

# A 4 x 4 input and a mask with three valid cells: (0, 0) = 1, (0, 1) = 2, (1, 0) = 5.
FEATURES = torch.arange(1.0, 17.0).reshape(1, 1, 4, 4)
MASK = torch.tensor(
    [[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]
).reshape(1, 1, 4, 4)
# 3 x 3 all-ones kernel, zero padding 1 (padding counts as invalid). Windows at rows 0-1 and
# columns 0-1 cover all three valid cells: 8 * 9 / 3 = 24; columns 2 only see (0, 1):
# 2 * 9 / 1 = 18; rows 2 at columns 0-1 only see (1, 0): 5 * 9 / 1 = 45; the other windows
# hold no valid cell: output 0 and mask 0.
EXPECTED_OUTPUT = torch.tensor(
    [[24.0, 24.0, 18.0, 0.0], [24.0, 24.0, 18.0, 0.0], [45.0, 45.0, 0.0, 0.0], [0.0] * 4]
).reshape(1, 1, 4, 4)
EXPECTED_MASK = torch.tensor(
    [[1.0, 1.0, 1.0, 0.0], [1.0, 1.0, 1.0, 0.0], [1.0, 1.0, 0.0, 0.0], [0.0] * 4]
).reshape(1, 1, 4, 4)


def ones_pconv(in_channels: int = 1, bias: float | None = None, stride: int = 1) -> PartialConv2d:
    conv = PartialConv2d(in_channels, 1, 3, stride=stride, padding=1, bias=bias is not None)
    with torch.no_grad():
        conv.weight.fill_(1.0)
        if bias is not None:
            conv.bias.fill_(bias)
    return conv


def test_hand_worked_case_rescales_and_updates_the_mask() -> None:
    output, mask = ones_pconv()(FEATURES, MASK)
    assert torch.equal(output, EXPECTED_OUTPUT)
    assert torch.equal(mask, EXPECTED_MASK)


def test_bias_is_added_only_where_the_updated_mask_is_valid() -> None:
    output, mask = ones_pconv(bias=0.5)(FEATURES, MASK)
    assert torch.equal(output, EXPECTED_OUTPUT + 0.5 * EXPECTED_MASK)
    assert torch.equal(mask, EXPECTED_MASK)


def test_stride_two_keeps_every_other_window() -> None:
    output, mask = ones_pconv(stride=2)(FEATURES, MASK)
    assert torch.equal(output, EXPECTED_OUTPUT[..., ::2, ::2])
    assert torch.equal(mask, EXPECTED_MASK[..., ::2, ::2])


def test_full_mask_is_an_ordinary_convolution_rescaled_at_the_border() -> None:
    torch.manual_seed(0)
    conv = PartialConv2d(3, 5, 3, padding=1, bias=False)
    features = torch.randn(2, 3, 6, 6)
    output, mask = conv(features, torch.ones(2, 1, 6, 6))
    plain = F.conv2d(features, conv.weight, padding=1)
    # valid entries per window: 9 inside, 6 on an edge, 4 in a corner
    counts = torch.full((6, 6), 9.0)
    counts[0, :] = counts[-1, :] = counts[:, 0] = counts[:, -1] = 6.0
    counts[0, 0] = counts[0, -1] = counts[-1, 0] = counts[-1, -1] = 4.0
    torch.testing.assert_close(output, plain * 9.0 / counts)
    assert torch.equal(mask, torch.ones(2, 1, 6, 6))


def test_single_channel_mask_equals_the_same_mask_repeated_per_channel() -> None:
    torch.manual_seed(0)
    conv = PartialConv2d(3, 4, 3, padding=1)
    features = torch.randn(1, 3, 8, 8)
    mask = (torch.rand(1, 1, 8, 8) > 0.6).float()
    shared = conv(features, mask)
    repeated = conv(features, mask.expand(-1, 3, -1, -1))
    torch.testing.assert_close(shared[0], repeated[0])
    assert torch.equal(shared[1], repeated[1])


def test_per_channel_mask_counts_entries_over_all_channels() -> None:
    # Channel 0 carries the hand-worked mask, channel 1 is entirely invalid: each window now
    # has 18 entries, so the ratio sum(1) / sum(M) and hence the output double.
    features = torch.cat([FEATURES, torch.full_like(FEATURES, 100.0)], dim=1)
    mask = torch.cat([MASK, torch.zeros_like(MASK)], dim=1)
    output, updated = ones_pconv(in_channels=2)(features, mask)
    assert torch.equal(output, 2.0 * EXPECTED_OUTPUT)
    assert torch.equal(updated, EXPECTED_MASK)


def test_channel_parts_with_their_own_masks_equal_the_concatenation() -> None:
    # A skip connection: parts of 3 and 2 channels with different single-channel masks are
    # the 5-channel concatenation under the per-channel mask [M1 x 3, M2 x 2].
    torch.manual_seed(0)
    conv = PartialConv2d(5, 4, 3, padding=1)
    first, second = torch.randn(2, 3, 8, 8), torch.randn(2, 2, 8, 8)
    first_mask = (torch.rand(2, 1, 8, 8) > 0.5).float()
    second_mask = (torch.rand(2, 1, 8, 8) > 0.7).float()
    by_parts = conv((first, second), (first_mask, second_mask))
    per_channel = torch.cat(
        [first_mask.expand(-1, 3, -1, -1), second_mask.expand(-1, 2, -1, -1)], 1
    )
    concatenated = conv(torch.cat([first, second], 1), per_channel)
    torch.testing.assert_close(by_parts[0], concatenated[0])
    assert torch.equal(by_parts[1], concatenated[1])
    with pytest.raises(ValueError, match="totalling 5 channels"):
        conv((first, first), (first_mask, first_mask))


def test_mask_gets_no_gradient_and_the_window_kernel_is_not_saved() -> None:
    conv = ones_pconv(bias=0.0)
    features = FEATURES.clone().requires_grad_(True)
    mask = MASK.clone().requires_grad_(True)
    output, updated = conv(features, mask)
    output.sum().backward()
    assert not updated.requires_grad
    # d(sum of outputs)/d(feature) is 0 for an invalid cell, and the window kernel is fixed
    assert features.grad[0, 0, 3, 3] == 0.0 and features.grad[0, 0, 0, 0] > 0.0
    assert set(conv.state_dict()) == {"weight", "bias"}


def tiny_pconv_config(depth: int, **overrides) -> PConvUNetConfig:
    widths = (4, 8, 8, 8, 8, 8, 8, 8)[:depth]
    return PConvUNetConfig(
        widths=widths, kernel_sizes=(7, 5, 5, 3, 3, 3, 3, 3)[:depth], norm_groups=2, **overrides
    )


def evidence_batch(size: int, seed: int = 0) -> torch.Tensor:
    """[F_obs, U] with a random observed rectangle; float (2, 2, size, size)."""
    generator = torch.Generator().manual_seed(seed)
    unobserved = torch.ones(2, 1, size, size)
    unobserved[:, :, size // 4 : size // 2, size // 8 : size // 2] = 0.0
    floor = (torch.rand(2, 1, size, size, generator=generator) > 0.3).float()
    return torch.cat([floor * (1 - unobserved), unobserved], dim=1)


@pytest.mark.parametrize(("size", "depth"), [(64, 6), (128, 7), (256, 8)])
def test_pconv_unet_gives_one_logit_per_cell(size: int, depth: int) -> None:
    torch.manual_seed(0)
    net = PConvUNet(tiny_pconv_config(depth)).eval()
    with torch.no_grad():
        logits = net(evidence_batch(size))
    assert logits.shape == (2, 1, size, size)
    assert torch.isfinite(logits).all()


def test_pconv_unet_rejects_sides_not_divisible_by_two_to_the_depth() -> None:
    with pytest.raises(ValueError, match="divisible by 64"):
        PConvUNet(tiny_pconv_config(6))(torch.zeros(1, 2, 32, 32))


def test_paper_preset_is_liu_et_al_eight_levels() -> None:
    config = PConvUNetConfig.paper()
    assert config.widths == (64, 128, 256, 512, 512, 512, 512, 512)
    assert config.kernel_sizes == (7, 5, 5, 3, 3, 3, 3, 3)
    widths = (2, *config.widths)
    expected = 7 * 7 * 2 * 64 + 64  # first encoder layer: bias, no norm
    for level in range(2, 9):  # bias-free partial conv + GroupNorm (scale and shift)
        kernel = config.kernel_sizes[level - 1]
        expected += kernel * kernel * widths[level - 1] * widths[level] + 2 * widths[level]
    for level in range(8, 1, -1):  # decoder: 3 x 3 over [upsampled, skip] + GroupNorm
        expected += 9 * (widths[level] + widths[level - 1]) * widths[level - 1]
        expected += 2 * widths[level - 1]
    expected += 9 * (64 + 2) * 1 + 1  # last layer: [upsampled, input] -> logit, with bias
    assert sum(p.numel() for p in PConvUNet(config).parameters()) == expected
    assert PConvUNetConfig.paper(depth=6).widths == (64, 128, 256, 512, 512, 512)


def test_config_from_json_lists_equals_the_preset() -> None:
    config = PConvUNetConfig.cpu()
    reloaded = PConvUNetConfig(**{**config.__dict__, "widths": list(config.widths)})
    assert reloaded == config


def test_output_ignores_feature_values_under_unobserved_cells() -> None:
    torch.manual_seed(0)
    net = PConvUNet(tiny_pconv_config(5)).eval()
    model_input = evidence_batch(64)
    unobserved = model_input[:, 1:2]
    scrambled = model_input.clone()
    noise = torch.randn(2, 1, 64, 64) * 10.0
    scrambled[:, 0:1] = torch.where(unobserved > 0, noise, model_input[:, 0:1])
    mask = net.input_mask(model_input)
    with torch.no_grad():
        first = net.encoder[0](model_input, mask)
        first_scrambled = net.encoder[0](scrambled, mask)
        logits, logits_scrambled = net(model_input), net(scrambled)
    assert torch.equal(first[0], first_scrambled[0]) and torch.equal(first[1], first_scrambled[1])
    assert torch.equal(logits, logits_scrambled)
    # ...while the same change on observed cells does reach the output
    changed = model_input.clone()
    changed[:, 0:1] = torch.where(unobserved > 0, model_input[:, 0:1], 1 - model_input[:, 0:1])
    with torch.no_grad():
        assert not torch.allclose(net(changed), logits)


def test_pconv_unet_gradient_checkpointing_changes_neither_outputs_nor_gradients() -> None:
    torch.manual_seed(1)
    plain = PConvUNet(tiny_pconv_config(5))
    checkpointed = PConvUNet(tiny_pconv_config(5, gradient_checkpointing=True))
    checkpointed.load_state_dict(plain.state_dict())
    model_input = evidence_batch(32)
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
