"""The deterministic families: ``unet``, ``pconv_unet`` and ``lama``.

Each maps ``[F_obs, U]`` to floor logits with one network (``"generator"``); the floor
probability is their sigmoid (thresholding at 0.5 and clamping happen downstream).
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor, nn

from flatlands.inference.evidence import model_input
from flatlands.inference.family import ModelFamily, register_family
from flatlands.networks import PConvUNet, PConvUNetConfig, UNet, UNetConfig
from flatlands.networks.lama import LamaConfig, LamaGenerator


class SigmoidFamily(ModelFamily):
    """One logit network built as ``network_class(model_config)``; P(floor) = sigmoid."""

    network_class: ClassVar[type[nn.Module]]

    def build_modules(self) -> dict[str, nn.Module]:
        return {"generator": self.network_class(self.model_config)}

    def predict(self, generator: nn.Module, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """Floor probability ``sigmoid(logits)``, float32 ``(N, 1, h, w)`` in [0, 1]."""
        with torch.no_grad():
            logits = generator(model_input(observed_floor, unobserved))
        return torch.sigmoid(logits.float())


@register_family
class UNetFamily(SigmoidFamily):
    """U-Net with GroupNorm (:class:`~flatlands.networks.UNet`)."""

    name: ClassVar[str] = "unet"
    config_class: ClassVar[type] = UNetConfig
    network_class: ClassVar[type[nn.Module]] = UNet


@register_family
class PConvUNetFamily(SigmoidFamily):
    """PConv-UNet (:class:`~flatlands.networks.PConvUNet`, valid = observed cells)."""

    name: ClassVar[str] = "pconv_unet"
    config_class: ClassVar[type] = PConvUNetConfig
    network_class: ClassVar[type[nn.Module]] = PConvUNet


@register_family
class LamaFamily(SigmoidFamily):
    """LaMa's FFC ResNet generator (:class:`~flatlands.networks.lama.LamaGenerator`); the
    discriminator is training's alone."""

    name: ClassVar[str] = "lama"
    config_class: ClassVar[type] = LamaConfig
    network_class: ClassVar[type[nn.Module]] = LamaGenerator
