"""The sampler objectives: masked MSE, the probability paths, condition dropout, sampling
through the objective with closed-form networks, and a loss that goes down."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from flatlands.inference.evidence import model_input
from flatlands.training.objective import masked_mse
from flatlands.training.objectives.generative import (
    DenoiserUNetConfig,
    DiffusionConfig,
    DiffusionObjective,
    FlowMatchingObjective,
    FMXAttnConfig,
    FMXAttnObjective,
    GenerativeRecipe,
)

TINY = dict(base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1,
            norm_groups=4, attention_heads=2, encoder_channels=8)


def _batch(count: int = 4, side: int = 16, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    floor = (torch.rand((count, 1, side, side), generator=generator) > 0.4).float()
    unobserved = torch.zeros_like(floor)
    unobserved[..., :, side // 2:] = 1.0
    return {"observed_floor": floor * (1 - unobserved), "unobserved": unobserved,
            "floor": floor, "valid": torch.ones_like(floor), "eval_mask": unobserved.clone()}


def test_masked_mse_is_the_per_observation_mean_on_the_mask():
    prediction = torch.tensor([[[[1.0, 2.0], [0.0, 5.0]]], [[[3.0, 0.0], [0.0, 0.0]]]])
    target = torch.zeros_like(prediction)
    mask = torch.tensor([[[[1, 1], [0, 0]]], [[[1, 0], [0, 0]]]])
    # observation 1: (1 + 4) / 2 = 2.5; observation 2: 9 / 1 = 9 -> mean 5.75
    assert float(masked_mse(prediction, target, mask)) == pytest.approx(5.75)


def test_flow_matching_pair_lies_on_the_straight_path_with_velocity_target():
    objective = FlowMatchingObjective(DenoiserUNetConfig(**TINY))
    clean = torch.where(torch.rand(3, 1, 4, 4) > 0.5, 1.0, -1.0)
    noise = torch.randn_like(clean)
    signal, time, target = objective.training_pair(clean, noise)
    t = time[:, None, None, None]
    torch.testing.assert_close(signal, (1 - t) * noise + t * clean)
    torch.testing.assert_close(target, clean - noise)
    assert time.shape == (3,) and bool(((time >= 0) & (time <= 1)).all())


def test_diffusion_pair_is_the_forward_process_with_noise_target():
    objective = DiffusionObjective(DiffusionConfig(DenoiserUNetConfig(**TINY)))
    clean = torch.where(torch.rand(5, 1, 4, 4) > 0.5, 1.0, -1.0)
    noise = torch.randn_like(clean)
    signal, time, target = objective.training_pair(clean, noise)
    steps = torch.round(time * 1000).long()
    assert torch.equal(steps.float() / 1000, time)  # times are the discrete t / T
    a = objective.alpha_bar[steps].float()[:, None, None, None]
    torch.testing.assert_close(signal, a.sqrt() * clean + (1 - a).sqrt() * noise)
    assert torch.equal(target, noise)


def test_velocity_diffusion_pair_has_the_velocity_target_of_its_forward_process():
    objective = DiffusionObjective(DiffusionConfig(DenoiserUNetConfig(**TINY), prediction="v"))
    clean = torch.where(torch.rand(5, 1, 4, 4) > 0.5, 1.0, -1.0)
    noise = torch.randn_like(clean)
    signal, time, target = objective.training_pair(clean, noise)
    a = objective.alpha_bar[torch.round(time * 1000).long()].float()[:, None, None, None]
    torch.testing.assert_close(signal, a.sqrt() * clean + (1 - a).sqrt() * noise)
    torch.testing.assert_close(target, a.sqrt() * noise - (1 - a).sqrt() * clean)
    # v and x_t give back both ends:
    # eps = sqrt(a) v + sqrt(1-a) x_t and x_0 = sqrt(a) x_t - sqrt(1-a) v
    torch.testing.assert_close(a.sqrt() * target + (1 - a).sqrt() * signal, noise)
    torch.testing.assert_close(a.sqrt() * signal - (1 - a).sqrt() * target, clean)
    with pytest.raises(ValueError, match="prediction"):
        DiffusionConfig(DenoiserUNetConfig(**TINY), prediction="x0")


class Recorder(nn.Module):
    """A 'network' that records its condition input; one parameter so AdamW has work."""

    def __init__(self) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(()))
        self.conditions: list[torch.Tensor] = []

    def forward(self, signal, time, condition):
        self.conditions.append(condition.detach().clone())
        return signal * self.weight


def test_condition_dropout_zeroes_whole_conditions_at_its_rate():
    objective = FlowMatchingObjective(DenoiserUNetConfig(**TINY),
                                      GenerativeRecipe(condition_dropout=0.3))
    recorder = Recorder()
    optimizer = torch.optim.AdamW(recorder.parameters())
    batch = _batch(count=64)
    torch.manual_seed(0)
    for step in range(20):
        objective.training_step({"generator": recorder}, {"generator": optimizer}, batch, step)
    full = model_input(batch["observed_floor"], batch["unobserved"])
    dropped = kept = 0
    for condition in recorder.conditions:
        for row, expected in zip(condition, full, strict=True):
            if torch.count_nonzero(row) == 0:
                dropped += 1
            else:
                assert torch.equal(row, expected)  # kept conditions are untouched
                kept += 1
    rate = dropped / (dropped + kept)
    assert abs(rate - 0.3) < 4 * math.sqrt(0.3 * 0.7 / 1280)  # 1280 Bernoulli(0.3) draws


def test_sampling_with_the_optimal_denoiser_of_one_example_reproduces_it():
    objective = DiffusionObjective(DiffusionConfig(DenoiserUNetConfig(**TINY)))
    batch = _batch(count=2)
    example = batch["floor"] * 2 - 1
    alpha_bar = objective.alpha_bar

    def oracle(signal, time, condition):  # eps of the one-example data set
        a = alpha_bar[torch.round(time * 1000).long()][:, None, None, None]
        rows = example.repeat(signal.shape[0] // example.shape[0], 1, 1, 1)  # guided: 2 B
        return (signal.double() - a.sqrt() * rows.double()) / (1 - a).sqrt()

    noise = torch.randn(example.shape, generator=torch.Generator().manual_seed(3))
    for steps in (1, 10):
        signal = objective.sample(oracle, batch["observed_floor"], batch["unobserved"], noise,
                                  steps=steps, guidance=2.0)
        torch.testing.assert_close(signal, example, atol=1e-4, rtol=0)


def test_flow_sampling_follows_the_gaussian_flow_and_ends_on_the_evidence():
    objective = FlowMatchingObjective(DenoiserUNetConfig(**TINY))
    batch = _batch(count=2)
    mean, std = 0.4, 0.5

    def oracle(signal, time, condition):  # marginal velocity of N(0, 1) -> N(mean, std^2)
        t = time.double()[:, None, None, None]
        sigma = torch.sqrt((1 - t) ** 2 + (t * std) ** 2)
        return (mean + (t * std**2 - (1 - t)) / sigma**2 * (signal.double() - t * mean)).float()

    noise = torch.randn(batch["floor"].shape, generator=torch.Generator().manual_seed(4))
    signal = objective.sample(oracle, batch["observed_floor"], batch["unobserved"], noise,
                              steps=50, guidance=2.0)
    free = batch["unobserved"] > 0.5
    torch.testing.assert_close(signal[free], (mean + std * noise)[free], atol=1e-3, rtol=0)
    assert torch.equal(signal[~free], (batch["observed_floor"] * 2 - 1)[~free])


@pytest.mark.parametrize("objective_class", [
    FlowMatchingObjective, DiffusionObjective, FMXAttnObjective])
def test_training_lowers_the_loss_and_validation_prediction_is_deterministic(objective_class):
    torch.manual_seed(0)
    objective = objective_class.from_saved(TINY)
    generator = objective.build_modules()["generator"]
    optimizer = torch.optim.AdamW(generator.parameters(), lr=3e-3)
    batch = _batch(count=8)

    def fixed_loss() -> float:  # the same dropout, noise and times every time
        torch.manual_seed(123)
        with torch.no_grad():
            return float(objective.loss(generator, batch))

    before = fixed_loss()
    torch.manual_seed(1)
    for step in range(40):
        objective.training_step({"generator": generator}, {"generator": optimizer}, batch, step)
    assert fixed_loss() < 0.9 * before  # FM keeps a large irreducible part (~1 of 2)
    generator.eval()
    first = objective.predict(generator, batch["observed_floor"], batch["unobserved"])
    again = objective.predict(generator, batch["observed_floor"], batch["unobserved"])
    assert first.shape == batch["floor"].shape and torch.equal(first, again)
    assert bool(((first >= 0) & (first <= 1)).all())
    observed = batch["unobserved"] < 0.5
    assert torch.equal(first[observed], batch["observed_floor"][observed])


def test_xattn_config_turns_the_encoder_and_cross_attention_on():
    config = FMXAttnConfig.cpu()
    assert config.condition_encoder and config.cross_attention
    assert not DenoiserUNetConfig.cpu().condition_encoder
    ablated = FMXAttnConfig.cpu(cross_attention=False)
    assert ablated.condition_encoder and not ablated.cross_attention
    assert DiffusionConfig.paper().timesteps == 1000
    paper = FMXAttnConfig.paper()  # levels 256, 128, 64, 32: cross-attention at 64 and 32
    assert [256 // 2**level for level in paper.cross_attention_levels] == [64, 32]
    with pytest.raises(ValueError, match="condition_dropout"):
        GenerativeRecipe(condition_dropout=1.0)


def test_ema_is_the_sampling_network_and_follows_the_warmed_up_average(tmp_path):
    assert GenerativeRecipe().ema_decay == 0.0  # old run configs load without an average
    assert GenerativeRecipe.cpu().ema_decay == 0.999 == GenerativeRecipe.paper().ema_decay
    assert FlowMatchingObjective.from_saved(TINY).recipe.ema_decay == 0.0
    torch.manual_seed(0)
    objective = FlowMatchingObjective(DenoiserUNetConfig(**TINY), GenerativeRecipe(ema_decay=0.5))
    modules = objective.build_modules()
    average, online = modules["generator"], modules["online"]
    assert objective.optimizer_modules() == {"generator": ["online"]}
    assert not any(p.requires_grad for p in average.parameters())
    start = [p.detach().clone() for p in average.parameters()]
    for p, q in zip(start, online.parameters(), strict=True):
        assert torch.equal(p, q)
    optimizer = torch.optim.AdamW(online.parameters(), lr=1e-2)
    objective.training_step(modules, {"generator": optimizer}, _batch(count=4), step=0)
    decay = objective.ema_decay_at(0)
    assert decay == pytest.approx(0.1)  # min(0.5, 1 / 10)
    for a, s, o in zip(average.parameters(), start, online.parameters(), strict=True):
        torch.testing.assert_close(a, decay * s + (1 - decay) * o.detach())
    assert objective.ema_decay_at(1000) == 0.5
    from flatlands.inference.model_folder import load_model
    from flatlands.training.checkpoint import save_model

    save_model(tmp_path / "m", objective, modules, resolution=16)
    loaded = load_model(tmp_path / "m")
    for a, b in zip(loaded.generator.parameters(), average.parameters(), strict=True):
        assert torch.equal(a, b)  # the average is what samples
