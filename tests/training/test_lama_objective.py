"""LaMa's objective: hinge and feature-matching losses by hand, weights, the M_eval-only
dependence on the target, and that training steps fit a fixed batch."""

from __future__ import annotations

import copy

import pytest
import torch

from flatlands.networks.lama import LamaConfig
from flatlands.training.objective import get_objective, masked_l1
from flatlands.training.objectives.lama import (
    LamaObjective,
    LamaRecipe,
    composite,
    feature_matching_loss,
    hinge_discriminator_loss,
    hinge_generator_loss,
)


def tiny_config(**overrides) -> LamaConfig:
    values = {
        "base_channels": 8, "n_downsampling": 2, "n_blocks": 1, "discriminator_channels": 8,
        "discriminator_layers": 2, **overrides,
    }
    return LamaConfig(**values)


def fixed_batch(count: int = 4, size: int = 32, seed: int = 0) -> dict[str, torch.Tensor]:
    """Rooms of random rectangles; the camera sees the bottom half; the top-left corner is
    invalid (outside the scan). Maps are float (N, 1, size, size) as the training stack gives."""
    generator = torch.Generator().manual_seed(seed)
    floor = torch.zeros(count, 1, size, size)
    for i in range(count):
        top, left = torch.randint(0, size // 2, (2,), generator=generator).tolist()
        floor[i, 0, top : top + size // 2, left : left + size // 2] = 1.0
    valid = torch.ones_like(floor)
    valid[:, :, : size // 4, : size // 4] = 0.0
    floor = floor * valid
    unobserved = torch.zeros_like(floor)
    unobserved[:, :, : size // 2] = 1.0
    unobserved = unobserved * valid
    observed_floor = floor * (1 - unobserved) * valid
    return {
        "observed_floor": observed_floor, "unobserved": unobserved, "floor": floor,
        "valid": valid, "eval_mask": unobserved * valid,
    }


def make_optimizers(objective: LamaObjective, modules, lr: float = 1e-3):
    return {
        name: torch.optim.AdamW(
            [p for module in names for p in modules[module].parameters()], lr=lr
        )
        for name, names in objective.optimizer_modules().items()
    }


def test_lama_objective_is_registered_with_a_generator_and_a_discriminator() -> None:
    assert get_objective("lama") is LamaObjective
    objective = LamaObjective(tiny_config())
    modules = objective.build_modules()
    assert set(modules) == {"generator", "discriminator"}
    assert objective.optimizer_modules() == {
        "generator": ["generator"], "discriminator": ["discriminator"]
    }


def test_hinge_losses_on_hand_worked_logits() -> None:
    real = torch.tensor([2.0, 0.5])
    fake = torch.tensor([-2.0, 0.3])
    # D: mean(relu(1 - [2, 0.5])) + mean(relu(1 + [-2, 0.3])) = 0.25 + 0.65
    assert hinge_discriminator_loss(real, fake).item() == pytest.approx(0.9)
    # G: -mean([-2, 0.3]) = 0.85
    assert hinge_generator_loss(fake).item() == pytest.approx(0.85)


def test_feature_matching_is_the_mean_over_stages_of_the_mean_squared_difference() -> None:
    fake = [torch.ones(1, 2, 2, 2), torch.full((1, 1, 1, 1), 3.0)]
    real = [torch.zeros(1, 2, 2, 2), torch.ones(1, 1, 1, 1)]
    assert feature_matching_loss(fake, real).item() == pytest.approx((1.0 + 4.0) / 2)


def test_discriminator_sees_the_evidence_outside_m_eval_in_real_and_fake() -> None:
    batch = fixed_batch()
    prediction = torch.full_like(batch["floor"], 0.3)
    fake = composite(batch["eval_mask"], prediction, batch["observed_floor"])
    real = composite(batch["eval_mask"], batch["floor"], batch["observed_floor"])
    outside = batch["eval_mask"] == 0
    assert torch.equal(fake[outside], batch["observed_floor"][outside])
    assert torch.equal(real[outside], fake[outside])
    assert torch.all(fake[~outside] == 0.3)
    assert torch.equal(real, batch["floor"])  # this batch's F* equals F_obs outside M_eval


def losses(objective: LamaObjective, modules, batch) -> dict[str, float]:
    generator, discriminator = modules["generator"], modules["discriminator"]
    terms = objective.generator_losses(generator, discriminator, batch)
    d_loss = objective.discriminator_loss(discriminator, terms["real"], terms["fake"])
    return {**{k: terms[k].item() for k in ("loss", "l1", "adv_g", "fm")}, "d_loss": d_loss.item()}


def test_losses_ignore_target_cells_outside_m_eval() -> None:
    torch.manual_seed(0)
    objective = LamaObjective(tiny_config())
    modules = objective.build_modules()
    batch = fixed_batch()
    changed = dict(batch)
    outside = batch["eval_mask"] == 0
    changed["floor"] = torch.where(outside, 1.0 - batch["floor"], batch["floor"])
    assert not torch.equal(changed["floor"], batch["floor"])
    first = losses(objective, copy.deepcopy(modules), batch)
    second = losses(objective, copy.deepcopy(modules), changed)
    assert first == second
    # and a change inside M_eval does matter
    inside = dict(batch)
    inside["floor"] = torch.where(outside, batch["floor"], 1.0 - batch["floor"])
    assert losses(objective, copy.deepcopy(modules), inside)["l1"] != first["l1"]


@pytest.mark.parametrize(
    ("rec", "adv", "fm"), [(10.0, 10.0, 0.0), (10.0, 10.0, 250.0), (1.5, 0.0, 7.0)]
)
def test_generator_total_is_the_configured_weighted_sum(rec: float, adv: float, fm: float) -> None:
    torch.manual_seed(0)
    recipe = LamaRecipe(
        reconstruction_weight=rec, adversarial_weight=adv, feature_matching_weight=fm
    )
    objective = LamaObjective(tiny_config(), recipe)
    modules = objective.build_modules()
    batch = fixed_batch()
    terms = objective.generator_losses(modules["generator"], modules["discriminator"], batch)
    expected = rec * terms["l1"] + adv * terms["adv_g"] + fm * terms["fm"]
    assert terms["loss"].item() == pytest.approx(expected.item(), rel=1e-6, abs=1e-6)
    # the L1 term is the shared masked L1 of the floor probability on M_eval
    with torch.no_grad():
        logits = modules["generator"](torch.cat([batch["observed_floor"],
                                                 batch["unobserved"]], dim=1))
    reference = masked_l1(torch.sigmoid(logits), batch["floor"], batch["eval_mask"])
    assert terms["l1"].item() == pytest.approx(reference.item(), rel=1e-5)


def test_before_adversarial_start_the_generator_learns_from_the_l1_alone() -> None:
    torch.manual_seed(0)
    objective = LamaObjective(tiny_config(), LamaRecipe(adversarial_start=3))
    modules = objective.build_modules()
    batch = fixed_batch()
    warm = objective.generator_losses(modules["generator"], modules["discriminator"], batch,
                                      adversarial=False)
    assert warm["loss"].item() == pytest.approx(10.0 * warm["l1"].item(), rel=1e-6)
    # the training step switches the GAN terms on at step 3, not before
    seen = []
    original = objective.generator_losses

    def spy(*args, adversarial=True):
        seen.append(adversarial)
        return original(*args, adversarial=adversarial)

    objective.generator_losses = spy
    optimizers = make_optimizers(objective, modules, lr=1e-3)
    for step in range(5):
        objective.training_step(modules, optimizers, batch, step)
    assert seen == [False, False, False, True, True]
    with pytest.raises(ValueError, match="adversarial_start"):
        LamaRecipe(adversarial_start=-1)


def test_training_steps_update_both_networks_and_reduce_the_masked_l1() -> None:
    torch.manual_seed(0)
    objective = LamaObjective(tiny_config())
    modules = objective.build_modules()
    optimizers = make_optimizers(objective, modules, lr=3e-3)
    batch = fixed_batch()
    before = {name: copy.deepcopy(module.state_dict()) for name, module in modules.items()}
    logs = [objective.training_step(modules, optimizers, batch, step) for step in range(12)]
    assert set(logs[0]) == {"loss", "l1", "adv_g", "fm", "d_loss"}
    assert all(torch.isfinite(torch.tensor(list(log.values()))).all() for log in logs)
    for name, module in modules.items():
        changed = [
            not torch.equal(value, before[name][key])
            for key, value in module.state_dict().items()
            if value.is_floating_point()
        ]
        assert any(changed), name
    assert logs[-1]["l1"] < 0.75 * logs[0]["l1"]


def test_predict_is_the_sigmoid_of_the_logits() -> None:
    torch.manual_seed(0)
    objective = LamaObjective(tiny_config())
    generator = objective.build_modules()["generator"].eval()
    batch = fixed_batch(count=2)
    probability = objective.predict(generator, batch["observed_floor"], batch["unobserved"])
    assert probability.shape == (2, 1, 32, 32) and probability.dtype == torch.float32
    assert ((probability >= 0) & (probability <= 1)).all()
    with torch.no_grad():
        logits = generator(torch.cat([batch["observed_floor"], batch["unobserved"]], dim=1))
    assert torch.allclose(probability, torch.sigmoid(logits))


def test_discriminator_learning_rate_scale_reaches_its_optimizer():
    from flatlands.training.config import TrainConfig
    from flatlands.training.loop import build_objective, build_optimizers

    base = TrainConfig.cpu("lama")
    config = base.replace(lr=1e-3, model={**base.model, "discriminator_lr_scale": 0.1,
                                          "base_channels": 4, "n_blocks": 1,
                                          "discriminator_channels": 4})
    objective = build_objective(config)
    optimizers, _ = build_optimizers(objective, objective.build_modules(), config)
    assert optimizers["generator"].param_groups[0]["lr"] == pytest.approx(1e-3)
    assert optimizers["discriminator"].param_groups[0]["lr"] == pytest.approx(1e-4)
    assert objective.recipe.discriminator_lr_scale == 0.1
    assert LamaObjective.preset_recipe("paper").discriminator_lr_scale == 1.0  # shared schedule


def test_the_recipe_holds_the_papers_loss_weights_apart_from_the_network():
    recipe = LamaObjective.preset_recipe("paper")
    assert (recipe.reconstruction_weight, recipe.adversarial_weight,
            recipe.feature_matching_weight) == (10.0, 10.0, 250.0)
    assert LamaObjective.preset_recipe("cpu") == recipe  # the cpu preset only shrinks widths
    with pytest.raises(ValueError, match="adversarial_weight"):
        LamaRecipe(adversarial_weight=-1.0)
    with pytest.raises(TypeError, match="LamaRecipe"):
        LamaObjective(tiny_config(), {"adversarial_weight": 1.0})
    saved = LamaObjective(tiny_config(), LamaRecipe(feature_matching_weight=3.0)).saved_model()
    assert saved["feature_matching_weight"] == 3.0 and saved["base_channels"] == 8
    again = LamaObjective.from_saved(saved)  # one flat object, split back into both parts
    assert again.model_config == tiny_config() and again.recipe.feature_matching_weight == 3.0
    with pytest.raises(ValueError, match=r"neither LamaConfig nor LamaRecipe .*'typo'"):
        LamaObjective.from_saved({**saved, "typo": 1})
