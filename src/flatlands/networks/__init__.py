"""Network backbones of the learned completers: each maps the model input ``[F_obs, U]``
(float ``(N, 2, h, w)``) to floor logits ``(N, 1, h, w)`` and is built from one frozen config
dataclass (its saved ``config.json``) with ``paper`` and ``cpu`` presets."""

from flatlands.networks.partial_conv import PartialConv2d
from flatlands.networks.pconv_unet import PConvUNet, PConvUNetConfig
from flatlands.networks.unet import UNet, UNetConfig

__all__ = ["PConvUNet", "PConvUNetConfig", "PartialConv2d", "UNet", "UNetConfig"]
