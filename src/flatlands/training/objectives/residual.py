"""Training ``fm_residual``: flow matching of the residual around a frozen U-Net.

The U-Net (``mean_model``: a trained ``unet`` model or run folder) is loaded once and never
updated; each step draws the OT path point ``r_t = (1 - t) z + t r_1`` of the residual
``r_1 = (2 F* - 1) - m`` around its mean signal ``m`` and regresses the velocity
``r_1 - z`` with the masked MSE on M_eval, as flow matching does for the signal itself
(:mod:`flatlands.training.objectives.generative`). The inference side is
:mod:`flatlands.inference.residual`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torch import Tensor, nn

from flatlands.errors import FlatLandsDataError
from flatlands.inference.model_folder import load_model
from flatlands.inference.residual import (
    ResidualDenoiser,
    ResidualFlowFamily,
    residual_condition,
)
from flatlands.sampling import to_signal
from flatlands.training.objective import masked_mse, register_objective
from flatlands.training.objectives.generative import (
    EMA_DECAY,
    FlowMatchingRecipe,
)
from flatlands.zoo import model_by_id, shipped_models


@dataclass(frozen=True)
class ResidualFMRecipe:
    """The residual sampler's training options.

    Attributes:
        mean_model: the trained ``unet`` whose probability is the mean: a model or run
            folder, or a shipped model id (``flatlands models``); ``flatlands train`` fills
            in the shipped U-Net of the conditioning when it is not given.
        condition_dropout: probability that an observation's condition is zeroed (0: the
            sampler runs unguided, so no null model is needed).
        ema_decay: > 0 keeps an exponential moving average of the weights, the network
            that validates, is saved and samples.
    """

    mean_model: str = ""
    condition_dropout: float = 0.0
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.condition_dropout < 1.0:
            raise ValueError(f"condition_dropout must be in [0, 1), got {self.condition_dropout}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")

    @classmethod
    def paper(cls) -> ResidualFMRecipe:
        return cls(ema_decay=EMA_DECAY)

    @classmethod
    def cpu(cls) -> ResidualFMRecipe:
        return cls(ema_decay=EMA_DECAY)


@register_objective
class ResidualFMObjective(FlowMatchingRecipe, ResidualFlowFamily):
    """Flow matching of the residual around a frozen U-Net; Heun 5 steps, unguided."""

    recipe_class = ResidualFMRecipe
    recipe: ResidualFMRecipe

    def build_modules(self) -> dict[str, nn.Module]:
        """``generator`` (with EMA the average) and ``online``, each a
        :class:`ResidualDenoiser` whose U-Net holds ``mean_model``'s weights (frozen).

        Raises:
            ValueError: no ``mean_model``, or one that is not a U-Net of the configured
                architecture.
        """
        network = ResidualDenoiser(self.model_config)
        network.mean.load_state_dict(self.mean_state())
        network.mean.requires_grad_(False)
        if not self.recipe.ema_decay:
            return {"generator": network}
        average = copy.deepcopy(network).requires_grad_(False)
        return {"generator": average, "online": network}

    def mean_state(self) -> dict[str, Tensor]:
        """The mean U-Net's weights, read from ``mean_model`` and checked against the
        configured architecture."""
        folder = self.recipe.mean_model
        if not folder:
            raise ValueError("fm_residual samples around a trained U-Net: give its model "
                             "folder as --model mean_model=FOLDER")
        if not Path(folder).exists() and folder in {model.id for model in shipped_models()}:
            folder = str(model_by_id(folder).folder)
        try:
            loaded = load_model(folder)
        except FlatLandsDataError as error:
            raise ValueError(f"mean_model: {error}") from error
        if loaded.family.name != "unet":
            raise ValueError(f"mean_model {folder} is a {loaded.family.name} model, not a unet")
        if replace(loaded.family.model_config, gradient_checkpointing=False) != \
                replace(self.model_config.mean, gradient_checkpointing=False):
            raise ValueError(f"mean_model {folder} has the U-Net {loaded.family.model_config}, "
                             f"not the configured {self.model_config.mean}")
        return loaded.generator.state_dict()

    def loss(self, generator: nn.Module, batch: dict[str, Tensor]) -> Tensor:
        """The masked MSE of one random path point of the residual per observation."""
        observed_floor, unobserved = batch["observed_floor"], batch["unobserved"]
        module = getattr(generator, "module", generator)  # DDP-wrapped
        mean_signal = module.mean_signal(observed_floor, unobserved)
        condition = residual_condition(observed_floor, unobserved, mean_signal)
        if self.recipe.condition_dropout:
            keep = torch.rand(condition.shape[0], device=condition.device)
            keep = (keep >= self.recipe.condition_dropout).to(condition.dtype)
            condition = condition * keep[:, None, None, None]
        residual = to_signal(batch["floor"]) - mean_signal
        signal, time, target = self.training_pair(residual, torch.randn_like(residual))
        return masked_mse(generator(signal, time, condition), target, batch["eval_mask"])
