"""The ``unet`` and ``pconv_unet`` objectives: registration, masked loss, training, predict."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from flatlands.inference.evidence import model_input
from flatlands.networks import PConvUNet, PConvUNetConfig, UNet, UNetConfig
from flatlands.training.objective import get_objective
from flatlands.training.objectives.masked_bce import PConvUNetObjective, UNetObjective

TINY_CONFIGS = {
    "unet": UNetConfig(base_channels=8, depth=3, norm_groups=4),
    "pconv_unet": PConvUNetConfig(widths=(8, 16, 16), kernel_sizes=(7, 5, 3), norm_groups=4),
}


def fixed_batch(size: int = 32, count: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    """Rooms (rectangles of floor with a furniture block) seen through a left-hand window;
    float32 (count, 1, size, size) maps as the training stack gives them."""
    generator = torch.Generator().manual_seed(seed)
    floor = torch.zeros(count, 1, size, size)
    valid = torch.ones(count, 1, size, size)
    unobserved = torch.ones(count, 1, size, size)
    for n in range(count):
        top, left = torch.randint(0, size // 4, (2,), generator=generator).tolist()
        bottom, right = torch.randint(3 * size // 4, size, (2,), generator=generator).tolist()
        floor[n, 0, top:bottom, left:right] = 1.0
        row, col = torch.randint(size // 4, size // 2, (2,), generator=generator).tolist()
        floor[n, 0, row : row + 6, col : col + 6] = 0.0
        unobserved[n, 0, :, : size // 3 + 2 * n] = 0.0
        valid[n, 0, -2:, :] = 0.0  # an invalid strip
    floor = floor * valid
    return {
        "observed_floor": floor * (1 - unobserved),
        "unobserved": unobserved,
        "floor": floor,
        "valid": valid,
        "eval_mask": unobserved * valid,
    }


def test_objectives_are_registered_by_method_name() -> None:
    assert get_objective("unet") is UNetObjective
    assert get_objective("pconv_unet") is PConvUNetObjective
    assert UNetObjective.config_class is UNetConfig
    assert PConvUNetObjective.config_class is PConvUNetConfig
    assert isinstance(UNetObjective(UNetConfig.cpu()).build_modules()["generator"], UNet)
    assert isinstance(
        PConvUNetObjective(PConvUNetConfig.cpu()).build_modules()["generator"], PConvUNet
    )
    with pytest.raises(TypeError):
        UNetObjective(PConvUNetConfig.cpu())


class ConstantLogit(nn.Module):
    """A generator whose logit is one learnable number everywhere."""

    def __init__(self, logit: float) -> None:
        super().__init__()
        self.logit = nn.Parameter(torch.tensor(logit))

    def forward(self, model_input: torch.Tensor) -> torch.Tensor:
        return self.logit.expand(model_input.shape[0], 1, *model_input.shape[-2:])


def test_logged_loss_is_the_per_observation_mean_bce_on_eval_cells() -> None:
    batch = fixed_batch()
    logit = 0.7
    generator = ConstantLogit(logit)
    optimizer = torch.optim.SGD(generator.parameters(), lr=0.0)
    logged = UNetObjective(UNetConfig.cpu()).training_step(
        {"generator": generator}, {"generator": optimizer}, batch, step=0
    )
    # With a constant logit z, an observation whose eval cells hold a floor fraction p has
    # mean BCE -p log(sigmoid z) - (1 - p) log(1 - sigmoid z).
    probability = 1 / (1 + math.exp(-logit))
    expected = 0.0
    for n in range(4):
        on_eval = batch["floor"][n][batch["eval_mask"][n] > 0]
        p = on_eval.mean().item()
        expected += -(p * math.log(probability) + (1 - p) * math.log(1 - probability)) / 4
    assert logged["loss"] == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("name", ["unet", "pconv_unet"])
def test_loss_and_gradients_ignore_cells_outside_eval_mask(name: str) -> None:
    objective = get_objective(name)(TINY_CONFIGS[name])
    torch.manual_seed(0)
    generator = objective.build_modules()["generator"]
    batch = fixed_batch()
    altered = dict(batch)
    outside = batch["eval_mask"] == 0
    altered["floor"] = torch.where(outside, 1 - batch["floor"], batch["floor"])
    altered["valid"] = torch.where(outside, torch.rand_like(batch["valid"]), batch["valid"])
    results = []
    for current in (batch, altered):
        optimizer = torch.optim.SGD(generator.parameters(), lr=0.0)  # measure, don't move
        loss = objective.training_step(
            {"generator": generator}, {"generator": optimizer}, current, step=0
        )["loss"]
        results.append((loss, [p.grad.clone() for p in generator.parameters()]))
    assert results[0][0] == results[1][0]
    assert all(torch.equal(a, b) for a, b in zip(results[0][1], results[1][1], strict=True))
    # ...while flipping targets on M_eval does change the loss
    flipped = dict(batch, floor=torch.where(outside, batch["floor"], 1 - batch["floor"]))
    optimizer = torch.optim.SGD(generator.parameters(), lr=0.0)
    assert objective.training_step(
        {"generator": generator}, {"generator": optimizer}, flipped, step=0
    )["loss"] != pytest.approx(results[0][0])


@pytest.mark.parametrize("name", ["unet", "pconv_unet"])
def test_a_few_adamw_steps_reduce_the_masked_loss_on_a_fixed_batch(name: str) -> None:
    objective = get_objective(name)(TINY_CONFIGS[name])
    torch.manual_seed(0)
    modules = objective.build_modules()
    optimizer = torch.optim.AdamW(modules["generator"].parameters(), lr=3e-3, weight_decay=1e-2)
    batch = fixed_batch()
    losses = [
        objective.training_step(modules, {"generator": optimizer}, batch, step)["loss"]
        for step in range(25)
    ]
    assert all(math.isfinite(loss) for loss in losses)
    assert losses[-1] < 0.6 * losses[0]


@pytest.mark.parametrize("name", ["unet", "pconv_unet"])
def test_predict_is_the_sigmoid_of_the_logits(name: str) -> None:
    objective = get_objective(name)(TINY_CONFIGS[name])
    torch.manual_seed(0)
    generator = objective.build_modules()["generator"].eval()
    batch = fixed_batch()
    probability = objective.predict(generator, batch["observed_floor"], batch["unobserved"])
    with torch.no_grad():
        logits = generator(model_input(batch["observed_floor"], batch["unobserved"]))
    assert probability.shape == (4, 1, 32, 32) and probability.dtype == torch.float32
    assert not probability.requires_grad
    assert ((probability >= 0) & (probability <= 1)).all()
    torch.testing.assert_close(probability, torch.sigmoid(logits))
