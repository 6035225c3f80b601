"""Deterministic completers trained with masked BCE: ``unet`` and ``pconv_unet``.

Both regress the floor F* on M_eval with binary cross-entropy on the network's logits
(per-observation mean over M_eval, then batch mean: :func:`masked_bce`); inference is the
sigmoid of the logits (thresholding at 0.5 and clamping happen downstream). The optimizer
(AdamW) and its schedule belong to the training stack; a step here only zeroes, backpropagates
and steps the optimizer it is given.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor, nn
from torch.optim import Optimizer

from flatlands.networks import PConvUNet, PConvUNetConfig, UNet, UNetConfig
from flatlands.training.objective import Objective, masked_bce, model_input, register_objective


class MaskedBCEObjective(Objective):
    """One network (``"generator"``) trained with masked BCE on M_eval.

    Subclasses set ``name``, ``config_class`` and ``network_class`` (built as
    ``network_class(model_config)``).
    """

    network_class: ClassVar[type[nn.Module]]

    def build_modules(self) -> dict[str, nn.Module]:
        return {"generator": self.network_class(self.model_config)}

    def training_step(
        self,
        modules: dict[str, nn.Module],
        optimizers: dict[str, Optimizer],
        batch: dict[str, Tensor],
        step: int,
    ) -> dict[str, float]:
        """One AdamW step on the masked BCE of ``batch`` (float32 ``(N, 1, r, r)`` maps).

        Returns ``{"loss": masked BCE before the step (nats)}``.
        """
        generator, optimizer = modules["generator"], optimizers["generator"]
        logits = generator(model_input(batch["observed_floor"], batch["unobserved"]))
        loss = masked_bce(logits, batch["floor"], batch["eval_mask"])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return {"loss": float(loss.detach())}

    def predict(self, generator: nn.Module, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """Floor probability ``sigmoid(logits)``, float32 ``(N, 1, h, w)`` in [0, 1]."""
        with torch.no_grad():
            logits = generator(model_input(observed_floor, unobserved))
        return torch.sigmoid(logits.float())


@register_objective
class UNetObjective(MaskedBCEObjective):
    """U-Net with GroupNorm (:class:`~flatlands.networks.UNet`), masked BCE."""

    name: ClassVar[str] = "unet"
    config_class: ClassVar[type] = UNetConfig
    network_class: ClassVar[type[nn.Module]] = UNet


@register_objective
class PConvUNetObjective(MaskedBCEObjective):
    """PConv-UNet (:class:`~flatlands.networks.PConvUNet`), masked BCE."""

    name: ClassVar[str] = "pconv_unet"
    config_class: ClassVar[type] = PConvUNetConfig
    network_class: ClassVar[type[nn.Module]] = PConvUNet
