"""Training ``fm_residual``: flow matching of the residual around a frozen U-Net.

The U-Net (``mean_model``: a trained ``unet`` model or run folder) is loaded once and never
updated; each step draws the OT path point ``r_t = (1 - t) z + t r_1`` of the residual
``r_1 = (2 F* - 1) - m`` around its mean signal ``m`` and regresses the velocity
``r_1 - z`` with the masked MSE on M_eval, as flow matching does for the signal itself
(:mod:`flatlands.training.objectives.generative`). The inference side is
:mod:`flatlands.inference.residual`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from torch import Tensor, nn

from flatlands.errors import FlatLandsDataError
from flatlands.inference.model_folder import load_model
from flatlands.inference.residual import (
    ResidualDenoiser,
    ResidualFlowFamily,
)
from flatlands.training.objective import register_objective
from flatlands.training.objectives.generative import FlowMatchingRecipe, GenerativeRecipe
from flatlands.zoo import folder_or_shipped


@dataclass(frozen=True)
class ResidualFMRecipe(GenerativeRecipe):
    """The residual sampler's training options: the samplers' (:class:`GenerativeRecipe`,
    with the presets' weight averaging) and its mean U-Net.

    Attributes:
        condition_dropout: as the samplers', but 0 by default: the sampler runs unguided,
            so no null model is needed.
        mean_model: the trained ``unet`` whose probability is the mean: a model or run
            folder, or a shipped model id (``flatlands models``); ``flatlands train`` fills
            in the shipped U-Net of the conditioning when it is not given.
    """

    condition_dropout: float = 0.0
    mean_model: str = ""


@register_objective
class ResidualFMObjective(FlowMatchingRecipe, ResidualFlowFamily):
    """Flow matching of the residual around a frozen U-Net; Heun 5 steps, unguided."""

    recipe_class = ResidualFMRecipe
    recipe: ResidualFMRecipe

    def fresh_network(self) -> nn.Module:
        """A :class:`ResidualDenoiser` whose U-Net holds ``mean_model``'s weights (frozen);
        :meth:`build_modules` makes it ``generator`` (with EMA the average) and ``online``.

        Raises:
            ValueError: no ``mean_model``, or one that is not a U-Net of the configured
                architecture.
        """
        network = ResidualDenoiser(self.model_config)
        network.mean.load_state_dict(self.mean_state())  # frozen by ResidualDenoiser
        return network

    def mean_state(self) -> dict[str, Tensor]:
        """The mean U-Net's weights, read from ``mean_model`` and checked against the
        configured architecture."""
        folder = self.recipe.mean_model
        if not folder:
            raise ValueError("fm_residual samples around a trained U-Net: give its model "
                             "folder as --model mean_model=FOLDER")
        folder = folder_or_shipped(folder)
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
