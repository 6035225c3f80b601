"""The time-conditioned U-Net of the samplers: shapes, identity start, conditioning paths,
cross-attention placement and the ablation switch."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from flatlands.networks.denoiser import (
    Attention,
    DenoiserUNet,
    DenoiserUNetConfig,
    position_code,
    timestep_embedding,
)


def _tiny(**overrides) -> DenoiserUNetConfig:
    values = dict(base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1,
                  norm_groups=4, attention_heads=2, encoder_channels=8, encoder_downsampling=3)
    values.update(overrides)
    return DenoiserUNetConfig(**values)


def _randomise_head(network: DenoiserUNet) -> None:
    """The head, the blocks' second convolutions and the attention outputs start at zero
    (each block the identity, output 0); give them weights so every input shows through."""
    with torch.no_grad():
        for name, parameter in network.named_parameters():
            if name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                torch.nn.init.normal_(parameter, std=0.2)


def _inputs(batch: int = 2, side: int = 32, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    signal = torch.randn((batch, 1, side, side), generator=generator)
    time = torch.rand(batch, generator=generator)
    condition = (torch.rand((batch, 2, side, side), generator=generator) > 0.5).float()
    return signal, time, condition


def test_output_has_the_signal_shape_and_starts_at_zero():
    torch.manual_seed(0)
    network = DenoiserUNet(_tiny())
    signal, time, condition = _inputs()
    output = network(signal, time, condition)
    assert output.shape == signal.shape
    assert torch.count_nonzero(output) == 0  # zero-initialised head


def test_output_depends_on_signal_time_and_condition():
    torch.manual_seed(0)
    network = DenoiserUNet(_tiny(condition_encoder=True, cross_attention=True))
    _randomise_head(network)
    signal, time, condition = _inputs()
    base = network(signal, time, condition)
    assert not torch.allclose(base, network(signal + 0.5, time, condition))
    assert not torch.allclose(base, network(signal, time * 0.5, condition))
    assert not torch.allclose(base, network(signal, time, torch.zeros_like(condition)))
    # a scalar time means that time for every row
    torch.testing.assert_close(network(signal, torch.tensor(0.3), condition),
                               network(signal, torch.full((2,), 0.3), condition))


def test_rows_are_independent_so_batching_does_not_change_outputs():
    torch.manual_seed(1)
    network = DenoiserUNet(_tiny(condition_encoder=True, cross_attention=True))
    _randomise_head(network)
    signal, time, condition = _inputs(batch=3)
    together = network(signal, time, condition)
    alone = torch.cat([network(signal[i:i + 1], time[i:i + 1], condition[i:i + 1])
                       for i in range(3)])
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=1e-5)


def _attention_resolutions(network: DenoiserUNet, side: int) -> list[tuple[str, int]]:
    seen: list[tuple[str, int]] = []
    hooks = [module.register_forward_hook(
        lambda module, args, output: seen.append(
            ("cross" if module.context_norm is not None else "self", args[0].shape[-1])))
        for module in network.modules() if isinstance(module, Attention)]
    network(*_inputs(side=side))
    for hook in hooks:
        hook.remove()
    return seen


def test_cross_attention_sits_at_a_quarter_and_an_eighth_of_the_side():
    torch.manual_seed(0)
    network = DenoiserUNet(_tiny(condition_encoder=True, cross_attention=True))
    seen = _attention_resolutions(network, side=64)
    cross = sorted({side for kind, side in seen if kind == "cross"})
    assert cross == [8, 16]  # 64 / 8 and 64 / 4 (the paper's 32 and 64 at 256)
    assert {side for kind, side in seen if kind == "self"} == {8}  # middle block only


def test_the_ablation_keeps_the_encoder_but_has_no_cross_attention():
    torch.manual_seed(0)
    full = DenoiserUNet(_tiny(condition_encoder=True, cross_attention=True))
    ablated = DenoiserUNet(_tiny(condition_encoder=True, cross_attention=False))
    plain = DenoiserUNet(_tiny())
    assert ablated.encoder is not None and plain.encoder is None
    assert [kind for kind, _ in _attention_resolutions(ablated, 32)] == ["self"]
    count = lambda net: sum(p.numel() for p in net.parameters())  # noqa: E731
    assert count(plain) < count(ablated) < count(full)
    # the encoder still conditions the ablated network (through the embedding)
    _randomise_head(ablated)
    signal, time, condition = _inputs()
    with torch.no_grad():
        reference = ablated(signal, time, condition)
        ablated.encoder.layers[0].weight.add_(1.0)
        assert not torch.allclose(reference, ablated(signal, time, condition))


def test_config_validation_and_presets():
    with pytest.raises(ValueError, match="condition_encoder"):
        _tiny(cross_attention=True)
    with pytest.raises(ValueError, match="divisible"):
        _tiny(base_channels=6)
    with pytest.raises(ValueError, match="cross_attention_levels"):
        _tiny(condition_encoder=True, cross_attention=True, cross_attention_levels=(4,))
    paper = DenoiserUNetConfig.paper()
    assert paper.widths == (64, 128, 256, 512)
    assert DenoiserUNetConfig.cpu().widths == (16, 32, 64, 128)
    assert DenoiserUNetConfig(**dataclasses.asdict(paper)) == paper
    with pytest.raises(ValueError, match="divisible by 8"):
        DenoiserUNet(_tiny())(*_inputs(side=12))


def test_sinusoidal_codes_are_the_closed_form():
    code = timestep_embedding(torch.tensor([0.0, 0.25]), 8)
    assert code.shape == (2, 8)
    torch.testing.assert_close(code[0], torch.tensor([1.0] * 4 + [0.0] * 4))
    frequencies = torch.exp(-torch.log(torch.tensor(10_000.0)) * torch.arange(4) / 4)
    torch.testing.assert_close(code[1, :4], torch.cos(250.0 * frequencies))
    positions = position_code(2, 3, 8, torch.device("cpu"))
    assert positions.shape == (6, 8)
    assert len({tuple(row.tolist()) for row in positions}) == 6  # every token distinct


def test_gradient_checkpointing_gives_the_same_gradients():
    torch.manual_seed(0)
    plain = DenoiserUNet(_tiny())
    checkpointed = DenoiserUNet(_tiny(gradient_checkpointing=True))
    checkpointed.load_state_dict(plain.state_dict())
    _randomise_head(plain)
    checkpointed.load_state_dict(plain.state_dict())
    inputs = _inputs()
    for network in (plain, checkpointed):
        network.train()
        network(*inputs).square().sum().backward()
    for (name, a), (_, b) in zip(plain.named_parameters(), checkpointed.named_parameters(),
                                 strict=True):
        torch.testing.assert_close(a.grad, b.grad, msg=name)
