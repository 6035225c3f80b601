"""Masked losses, the network input and the pooling of evidence and targets."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torch import nn

from flatlands.grid import area_pool_binary
from flatlands.inference.evidence import model_input, pool_evidence, pool_targets
from flatlands.training.objective import (
    Objective,
    get_objective,
    masked_bce,
    masked_l1,
    register_objective,
)

# ----------------------------------------------------------------------------- masked losses


def test_masked_l1_is_the_mean_of_per_observation_means():
    # obs 0: one M_eval cell with error 0.5; obs 1: three cells with errors 0.1, 0.2, 0.3
    # (mean 0.2); obs 2: empty M_eval (not counted). Per-observation: (0.5 + 0.2) / 2 = 0.35,
    # whereas pooling all cells would give 1.1 / 4 = 0.275.
    prediction = torch.zeros(3, 1, 2, 2)
    target = torch.zeros(3, 1, 2, 2)
    mask = torch.zeros(3, 1, 2, 2, dtype=torch.bool)
    prediction[0, 0, 0, 0], mask[0, 0, 0, 0] = 0.5, True
    prediction[1, 0, 0, :] = torch.tensor([0.1, 0.2])
    target[1, 0, 1, 0], prediction[1, 0, 1, 0] = 1.0, 0.7
    mask[1, 0, 0, :], mask[1, 0, 1, 0] = True, True
    prediction[2] = 0.9  # large errors, but nothing of obs 2 is in M_eval
    assert masked_l1(prediction, target, mask).item() == pytest.approx(0.35, abs=1e-7)


def test_masked_bce_hand_worked():
    # logit 0, target 1: ln 2; logit ln 3, target 1: -ln(3/4) = ln(4/3); logit ln 3, target 0:
    # -ln(1/4) = ln 4. obs 0 = {ln 2}, obs 1 = {ln(4/3), ln 4} -> mean ln(16/3) / 2.
    logits = torch.tensor([[0.0, 5.0], [math.log(3.0), math.log(3.0)]]).reshape(2, 1, 1, 2)
    target = torch.tensor([[1.0, 0.0], [1.0, 0.0]]).reshape(2, 1, 1, 2)
    mask = torch.tensor([[True, False], [True, True]]).reshape(2, 1, 1, 2)
    expected = (math.log(2.0) + math.log(16.0 / 3.0) / 2.0) / 2.0
    assert masked_bce(logits, target, mask).item() == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("loss", [masked_bce, masked_l1])
def test_masked_losses_ignore_cells_outside_eval_mask(loss):
    generator = torch.Generator().manual_seed(0)
    values = torch.randn(4, 1, 8, 8, generator=generator)
    target = torch.rand(4, 1, 8, 8, generator=generator) > 0.5
    mask = torch.rand(4, 1, 8, 8, generator=generator) > 0.6
    reference = loss(values, target, mask)
    # anything outside M_eval (even inf / NaN) changes neither the loss nor its gradient there
    changed_values = torch.where(mask, values, torch.full_like(values, float("inf")))
    changed_values[~mask & (torch.rand(4, 1, 8, 8, generator=generator) > 0.5)] = float("nan")
    changed_target = torch.where(mask, target, ~target)
    assert torch.equal(loss(changed_values, changed_target, mask), reference)
    leaf = values.clone().requires_grad_(True)
    loss(leaf, target, mask).backward()
    assert torch.all(leaf.grad[~mask] == 0)
    assert torch.any(leaf.grad[mask] != 0)


@pytest.mark.parametrize("loss", [masked_bce, masked_l1])
def test_masked_losses_of_an_all_empty_batch_are_zero_and_differentiable(loss):
    values = torch.randn(2, 1, 4, 4, requires_grad=True)
    result = loss(values, torch.ones(2, 1, 4, 4), torch.zeros(2, 1, 4, 4, dtype=torch.bool))
    result.backward()
    assert result.item() == 0.0
    assert torch.all(values.grad == 0)


def test_masked_loss_equals_mean_of_single_observation_losses():
    # the normalisation that makes DDP averaging over equal slices equal the global batch
    generator = torch.Generator().manual_seed(1)
    logits = torch.randn(6, 1, 5, 5, generator=generator)
    target = torch.rand(6, 1, 5, 5, generator=generator) > 0.5
    mask = torch.rand(6, 1, 5, 5, generator=generator) > 0.3
    halves = (masked_bce(logits[:3], target[:3], mask[:3])
              + masked_bce(logits[3:], target[3:], mask[3:])) / 2
    assert masked_bce(logits, target, mask).item() == pytest.approx(halves.item(), rel=1e-6)


def test_model_input_stacks_observed_floor_then_unobserved():
    observed = torch.tensor([[[True, False], [False, False]]])
    unobserved = torch.tensor([[[False, True], [True, False]]])
    stacked = model_input(observed, unobserved)
    assert stacked.shape == (1, 2, 2, 2) and stacked.dtype == torch.float32
    assert torch.equal(stacked[0, 0], observed[0].float())
    assert torch.equal(stacked[0, 1], unobserved[0].float())
    assert torch.equal(model_input(observed[:, None], unobserved[:, None]), stacked)
    with pytest.raises(ValueError):
        model_input(observed, unobserved[:, :1])


# ----------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class _Config:
    width: int = 1


def test_objective_registry_round_trip_and_type_check():
    @register_objective
    class Recipe(Objective):
        name = "registry_test_recipe"
        config_class = _Config

        def build_modules(self):
            return {"generator": nn.Conv2d(2, 1, 1)}

        def training_step(self, modules, optimizers, batch, step):
            return {"loss": 0.0}

        def predict(self, generator, observed_floor, unobserved):
            return torch.sigmoid(generator(model_input(observed_floor, unobserved)))

    assert get_objective("registry_test_recipe") is Recipe
    assert Recipe(_Config()).optimizer_modules() == {"generator": ["generator"]}
    with pytest.raises(TypeError):
        Recipe({"width": 1})
    with pytest.raises(KeyError, match="registry_test_missing"):
        get_objective("registry_test_missing")


def test_builtin_objectives_are_found_by_name():
    for name in ("unet", "pconv_unet", "lama"):
        assert get_objective(name).name == name


# ----------------------------------------------------------------------------- pooling


def _grid(rows: list[str]) -> torch.Tensor:
    return torch.tensor([[char == "1" for char in row] for row in rows])[None, None]


def test_pool_evidence_hand_worked():
    # 4 x 4 -> 2 x 2 by factor 2. Blocks (top-left, top-right, bottom-left, bottom-right):
    #   U:     4/4, 0/4, 2/4 (a tie counts as U), 1/4
    #   F_obs: 0/4, 3/4, 2/4 (a tie, but U_r wins), 2/4 (a tie counts as floor)
    unobserved = _grid(["1100",
                        "1100",
                        "1100",
                        "0001"])
    observed_floor = _grid(["0011",
                            "0001",
                            "0011",
                            "1100"])
    assert not (observed_floor & unobserved).any()
    observed_r, unobserved_r = pool_evidence(observed_floor, unobserved, 2)
    assert torch.equal(unobserved_r, _grid(["10", "10"]))
    assert torch.equal(observed_r, _grid(["01", "01"]))
    assert observed_r.dtype == torch.bool and observed_r.shape == (1, 1, 2, 2)
    # float inputs and 3-d inputs give the same maps
    observed_3d, unobserved_3d = pool_evidence(observed_floor[:, 0].float(),
                                               unobserved[:, 0].float(), 2)
    assert torch.equal(observed_3d, observed_r[:, 0])
    assert torch.equal(unobserved_3d, unobserved_r[:, 0])


def test_pool_targets_hand_worked():
    floor = _grid(["1011",
                   "0001",
                   "1000",
                   "0000"])
    valid = _grid(["1111",
                   "0011",
                   "1111",
                   "1111"])
    unobserved = _grid(["0011",
                        "0011",
                        "1100",
                        "0000"])
    floor_r, valid_r, eval_mask_r = pool_targets(floor, valid, unobserved, 2)
    assert torch.equal(valid_r, _grid(["11", "11"]))  # top-left 2/4 is a tie -> valid
    assert torch.equal(floor_r, _grid(["01", "00"]))  # floor 1/4, 3/4, 1/4, 0/4
    assert torch.equal(eval_mask_r, _grid(["01", "10"]))  # U 0/4, 4/4, 2/4, 0/4


def _random_observations(count: int, size: int, seed: int) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    valid = rng.random((count, size, size)) > 0.2
    floor = (rng.random((count, size, size)) > 0.4) & valid
    observed = (rng.random((count, size, size)) > 0.5) & valid
    return {"floor": torch.from_numpy(floor), "valid": torch.from_numpy(valid),
            "observed_floor": torch.from_numpy(floor & observed),
            "unobserved": torch.from_numpy(valid & ~observed)}


@pytest.mark.parametrize("factor", [1, 2, 4, 8])
def test_pooling_invariants_and_numpy_reference(factor):
    maps = _random_observations(5, 32, seed=factor)
    observed_r, unobserved_r = pool_evidence(maps["observed_floor"], maps["unobserved"], factor)
    floor_r, valid_r, eval_mask_r = pool_targets(maps["floor"], maps["valid"],
                                                 maps["unobserved"], factor)
    assert not (observed_r & unobserved_r).any()  # F_obs_r & U_r = empty
    assert not (observed_r & ~floor_r).any()  # F_obs <= F* survives pooling
    assert not (floor_r & ~valid_r).any()
    assert torch.equal(eval_mask_r, unobserved_r & valid_r)
    # the NumPy area pooling of flatlands.grid is an independent implementation
    reference_u = area_pool_binary(maps["unobserved"].numpy(), factor)
    reference_f = area_pool_binary(maps["observed_floor"].numpy(), factor) & ~reference_u
    assert np.array_equal(unobserved_r.numpy(), reference_u)
    assert np.array_equal(observed_r.numpy(), reference_f)
    reference_v = area_pool_binary(maps["valid"].numpy(), factor)
    assert np.array_equal(valid_r.numpy(), reference_v)
    assert np.array_equal(floor_r.numpy(),
                          area_pool_binary(maps["floor"].numpy(), factor) & reference_v)


def test_pooling_rejects_bad_factors():
    maps = _random_observations(1, 12, seed=0)
    with pytest.raises(ValueError):
        pool_evidence(maps["observed_floor"], maps["unobserved"], 5)
    with pytest.raises(ValueError):
        pool_evidence(maps["observed_floor"], maps["unobserved"][:, :6], 2)
