"""LaMa's training objective as the paper adapts it to binary floor completion: ``lama``.

Generator loss (weights from :class:`LamaRecipe`, paper 10 / 10 / 250)::

    L_G = lambda_rec * L1_Meval(sigmoid(logits), F*)        masked L1 (shared masked_l1)
        + lambda_adv * (-mean D(fake))                       hinge generator loss
        + lambda_fm  * mean_l MSE(D_l(fake), D_l(real))      LaMa's feature_matching_loss

With ``adversarial_start = S > 0`` the generator's first S steps use the reconstruction
term alone (the adversarial and feature-matching weights are 0 before step S), while the
discriminator trains on every step: a reconstruction warm-up before the GAN terms, as
GAN super-resolution recipes (ESRGAN's PSNR-oriented start) do. The paper's recipe is
``S = 0``.

Discriminator loss (hinge, unweighted as in LaMa)::

    L_D = mean relu(1 - D(real)) + mean relu(1 + D(fake))

LaMa's VGG and ResNet perceptual losses assume 3-channel natural images and are disabled
(weight 0), as the paper states. The paper names a hinge adversarial loss, which replaces
big-lama's non-saturating loss with R1 penalty (no gradient penalty is added). Feature
matching is LaMa's: the mean over the discriminator's hidden stages of the mean squared
difference, real features as a fixed target.

What the discriminator sees. LaMa feeds it the raw prediction, with ``mask_as_fake_target``
so the known region of a fake counts as real, because its L1 supervises the known pixels.
Here the L1 covers M_eval only and every output is clamped to the evidence before scoring,
so the discriminator judges completions assembled the way the evaluator assembles them
(LaMa's ``inpainted`` composite, with the supervision mask M_eval):

    real = M_eval * F*      + (1 - M_eval) * F_obs
    fake = M_eval * sigmoid + (1 - M_eval) * F_obs

Outside M_eval both are the observed evidence, so every loss depends on the target F* and on
the prediction only through M_eval cells. At 256 x 256 ``real`` is F* itself (outside M_eval
F* = F_obs: observed cells carry the truth, invalid ones are 0 in both); at a pooled
resolution it can differ from F*_r in blocks that are partly unobserved.

One :meth:`LamaObjective.training_step` is a generator step then a discriminator step on the
same batch; the discriminator step judges the prediction made before the generator's update
(pix2pixHD's order).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.optim import Optimizer

from flatlands.inference.deterministic import LamaFamily
from flatlands.inference.evidence import model_input
from flatlands.networks.discriminator import NLayerDiscriminator
from flatlands.networks.lama import LamaConfig, LamaGenerator
from flatlands.training.objective import Objective, masked_l1, register_objective


@dataclass(frozen=True)
class LamaRecipe:
    """LaMa's training options (the paper's values are the defaults).

    Attributes:
        reconstruction_weight: lambda_rec, weight of the masked L1 loss on M_eval.
        adversarial_weight: lambda_adv, weight of the hinge generator loss.
        feature_matching_weight: lambda_fm, weight of discriminator feature matching.
        discriminator_lr_scale: discriminator learning rate as a multiple of the generator's
            (1 in the paper's shared schedule; LaMa's own recipe uses 0.1).
        adversarial_start: the step from which the generator's adversarial and feature
            matching terms count (0, the paper's: from the start).
    """

    reconstruction_weight: float = 10.0
    adversarial_weight: float = 10.0
    feature_matching_weight: float = 250.0
    discriminator_lr_scale: float = 1.0
    adversarial_start: int = 0

    def __post_init__(self) -> None:
        for name in ("reconstruction_weight", "adversarial_weight", "feature_matching_weight",
                     "discriminator_lr_scale", "adversarial_start"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


def hinge_generator_loss(fake_logits: Tensor) -> Tensor:
    """``-mean D(fake)`` over batch and patches (scalar)."""
    return -fake_logits.mean()


def hinge_discriminator_loss(real_logits: Tensor, fake_logits: Tensor) -> Tensor:
    """``mean relu(1 - D(real)) + mean relu(1 + D(fake))`` (scalar)."""
    return F.relu(1.0 - real_logits).mean() + F.relu(1.0 + fake_logits).mean()


def feature_matching_loss(fake_features: list[Tensor], real_features: list[Tensor]) -> Tensor:
    """LaMa's feature matching: mean over stages of the mean squared feature difference.

    Args:
        fake_features, real_features: the discriminator's hidden stage outputs, pairwise of
            one shape; the real ones are a target (detached).
    """
    if len(fake_features) != len(real_features) or not fake_features:
        raise ValueError("feature lists must be non-empty and of one length")
    return torch.stack(
        [
            F.mse_loss(fake, real.detach())
            for fake, real in zip(fake_features, real_features, strict=True)
        ]
    ).mean()


def composite(eval_mask: Tensor, inside: Tensor, observed_floor: Tensor) -> Tensor:
    """``eval_mask * inside + (1 - eval_mask) * observed_floor`` (float ``(N, 1, h, w)``)."""
    mask = eval_mask.to(inside.dtype)
    return mask * inside + (1.0 - mask) * observed_floor.to(inside.dtype)


@register_objective
class LamaObjective(Objective, LamaFamily):
    """LaMa: FFC generator + PatchGAN discriminator, masked L1 + hinge + feature matching.

    Modules: ``"generator"`` (:class:`LamaGenerator`) and ``"discriminator"``
    (:class:`NLayerDiscriminator` on 1-channel floor maps); one optimizer each.
    """

    recipe_class = LamaRecipe
    recipe: LamaRecipe

    def build_modules(self) -> dict[str, nn.Module]:
        config: LamaConfig = self.model_config
        return {
            "generator": LamaGenerator(config),
            "discriminator": NLayerDiscriminator(config.discriminator_config()),
        }

    def optimizer_modules(self) -> dict[str, list[str]]:
        return {"generator": ["generator"], "discriminator": ["discriminator"]}

    def optimizer_options(self) -> dict[str, dict[str, float]]:
        """The discriminator's learning rate is ``discriminator_lr_scale`` times the
        generator's (1 in the paper's shared schedule; LaMa's own recipe uses 0.1)."""
        return {"discriminator": {"lr_scale": self.recipe.discriminator_lr_scale}}

    def generator_losses(
        self, generator: nn.Module, discriminator: nn.Module, batch: dict[str, Tensor],
        adversarial: bool = True,
    ) -> dict[str, Tensor]:
        """The generator's loss terms on ``batch`` (float32 ``(N, 1, r, r)`` maps).

        ``adversarial`` False leaves the adversarial and feature-matching terms out of the
        total (they are still computed and logged): the warm-up before ``adversarial_start``.

        Returns:
            scalars ``"loss"`` (weighted total), ``"l1"``, ``"adv_g"``, ``"fm"`` (unweighted
            terms), and the tensors ``"real"`` and ``"fake"`` the discriminator judged
            (``fake`` still attached to the generator's graph).
        """
        recipe = self.recipe
        observed_floor, eval_mask = batch["observed_floor"], batch["eval_mask"]
        logits = generator(model_input(observed_floor, batch["unobserved"]))
        probability = torch.sigmoid(logits)
        l1 = masked_l1(probability, batch["floor"], eval_mask)
        real = composite(eval_mask, batch["floor"].to(probability.dtype), observed_floor)
        fake = composite(eval_mask, probability, observed_floor)
        fake_logits, fake_features = discriminator(fake)
        with torch.no_grad():  # the real features are a fixed target for the generator
            _, real_features = discriminator(real)
        adv_g = hinge_generator_loss(fake_logits)
        fm = feature_matching_loss(fake_features, real_features)
        gan = 1.0 if adversarial else 0.0
        loss = (
            recipe.reconstruction_weight * l1
            + gan * recipe.adversarial_weight * adv_g
            + gan * recipe.feature_matching_weight * fm
        )
        return {"loss": loss, "l1": l1, "adv_g": adv_g, "fm": fm, "real": real, "fake": fake}

    @staticmethod
    def discriminator_loss(discriminator: nn.Module, real: Tensor, fake: Tensor) -> Tensor:
        """Hinge loss of ``discriminator`` on real and (detached) fake maps ``(N, 1, r, r)``."""
        real_logits, _ = discriminator(real)
        fake_logits, _ = discriminator(fake.detach())
        return hinge_discriminator_loss(real_logits, fake_logits)

    def training_step(
        self,
        modules: dict[str, nn.Module],
        optimizers: dict[str, Optimizer],
        batch: dict[str, Tensor],
        step: int,
    ) -> dict[str, float]:
        """A generator step, then a discriminator step, on ``batch``.

        Returns:
            ``"loss"`` (generator total before its step), ``"l1"``, ``"adv_g"``, ``"fm"``
            (unweighted), ``"d_loss"`` (discriminator hinge loss before its step).
        """
        generator, discriminator = modules["generator"], modules["discriminator"]
        terms = self.generator_losses(generator, discriminator, batch,
                                      adversarial=step >= self.recipe.adversarial_start)
        optimizers["generator"].zero_grad(set_to_none=True)
        terms["loss"].backward()
        optimizers["generator"].step()

        # the generator step's backward also reached the discriminator: clear it first
        optimizers["discriminator"].zero_grad(set_to_none=True)
        d_loss = self.discriminator_loss(discriminator, terms["real"], terms["fake"])
        d_loss.backward()
        optimizers["discriminator"].step()
        logged = {key: float(terms[key].detach()) for key in ("loss", "l1", "adv_g", "fm")}
        logged["d_loss"] = float(d_loss.detach())
        return logged



__all__ = [
    "LamaObjective",
    "composite",
    "feature_matching_loss",
    "hinge_discriminator_loss",
    "hinge_generator_loss",
]
