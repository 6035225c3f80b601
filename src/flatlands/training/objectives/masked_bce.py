"""Deterministic completers trained with masked BCE: ``unet`` and ``pconv_unet``.

Both regress the floor F* on M_eval with binary cross-entropy on the network's logits
(per-observation mean over M_eval, then batch mean: :func:`masked_bce`); inference is the
sigmoid of the logits (thresholding at 0.5 and clamping happen downstream). The optimizer
(AdamW) and its schedule belong to the training stack; a step here only zeroes, backpropagates
and steps the optimizer it is given.
"""

from __future__ import annotations

from torch import Tensor, nn
from torch.optim import Optimizer

from flatlands.inference.deterministic import PConvUNetFamily, UNetFamily
from flatlands.inference.evidence import model_input
from flatlands.training.objective import Objective, masked_bce, register_objective


class MaskedBCEObjective(Objective):
    """One network (``"generator"``) trained with masked BCE on M_eval, mixed into a
    :class:`~flatlands.inference.deterministic.SigmoidFamily` (network and inference)."""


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



@register_objective
class UNetObjective(MaskedBCEObjective, UNetFamily):
    """U-Net with GroupNorm (:class:`~flatlands.networks.UNet`), masked BCE."""


@register_objective
class PConvUNetObjective(MaskedBCEObjective, PConvUNetFamily):
    """PConv-UNet (:class:`~flatlands.networks.PConvUNet`), masked BCE."""
