"""PatchGAN discriminator of LaMa (pix2pixHD's ``NLayerDiscriminator``).

    Conv 4x4 stride 2 + LeakyReLU(0.2)
    -> (n_layers - 1) x [Conv 4x4 stride 2 + BN + LeakyReLU(0.2)]   (width doubles, <= 512)
    -> Conv 4x4 stride 1 + BN + LeakyReLU(0.2)                       (width doubles, <= 512)
    -> Conv 4x4 stride 1 -> one logit per patch

All convolutions are zero-padded by 2 (``ceil((4 - 1) / 2)``). The forward pass returns the
patch logits and the outputs of the ``n_layers + 1`` hidden stages, which LaMa's
feature-matching loss compares between real and generated maps.

Here the discriminator sees a 1-channel floor map in [0, 1] (LaMa: the RGB image only, no
mask): the real map or the generator's completion (see
:mod:`flatlands.training.objectives.lama` for how both are assembled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from torch import Tensor, nn


@dataclass(frozen=True)
class PatchDiscriminatorConfig:
    """Constructor arguments of :class:`NLayerDiscriminator`.

    Attributes:
        in_channels: channels of the judged map (1: floor probability).
        base_channels: pix2pixHD's ``ndf``, width of the first stage.
        n_layers: stride-2 stages (LaMa: 4).
        max_features: cap on any stage's width (pix2pixHD: 512).
        kernel_size: of every convolution (pix2pixHD: 4).
    """

    in_channels: int = 1
    base_channels: int = 64
    n_layers: int = 4
    max_features: int = 512
    kernel_size: int = 4

    def __post_init__(self) -> None:
        if self.in_channels < 1 or self.base_channels < 1 or self.n_layers < 1:
            raise ValueError(
                "in_channels, base_channels and n_layers must be >= 1, got "
                f"{self.in_channels}, {self.base_channels}, {self.n_layers}"
            )

    @classmethod
    def paper(cls) -> PatchDiscriminatorConfig:
        """LaMa's ``pix2pixhd_nlayer`` discriminator: ndf 64, 4 layers."""
        return cls()

    @classmethod
    def cpu(cls) -> PatchDiscriminatorConfig:
        """Same depth at a quarter of the width (ndf 16)."""
        return cls(base_channels=16)

    def widths(self) -> tuple[int, ...]:
        """Output channels of the ``n_layers + 1`` hidden stages."""
        widths = [self.base_channels]
        for _ in range(self.n_layers):
            widths.append(min(widths[-1] * 2, self.max_features))
        return tuple(widths)


class NLayerDiscriminator(nn.Module):
    """PatchGAN discriminator returning patch logits and its hidden features.

    Args:
        config: the architecture.

    Forward:
        floor_map: float ``(N, in_channels, h, w)``.

        Returns ``(logits, features)``: logits float ``(N, 1, h', w')`` (one per receptive
        field patch; ``h' = h / 2**n_layers + 3`` for ``h`` divisible by ``2**n_layers``)
        and the list of the ``n_layers + 1`` hidden stage outputs, coarsest last.
    """

    def __init__(self, config: PatchDiscriminatorConfig) -> None:
        super().__init__()
        self.config = config
        kernel = config.kernel_size
        padding = math.ceil((kernel - 1) / 2)
        widths = config.widths()

        def stage(c_in: int, c_out: int, stride: int, norm: bool) -> nn.Sequential:
            layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, kernel, stride, padding)]
            if norm:
                layers.append(nn.BatchNorm2d(c_out))
            layers.append(nn.LeakyReLU(0.2, inplace=True))
            return nn.Sequential(*layers)

        stages = [stage(config.in_channels, widths[0], 2, norm=False)]
        for layer in range(1, config.n_layers):
            stages.append(stage(widths[layer - 1], widths[layer], 2, norm=True))
        stages.append(stage(widths[-2], widths[-1], 1, norm=True))
        self.stages = nn.ModuleList(stages)
        self.head = nn.Conv2d(widths[-1], 1, kernel, 1, padding)

    def forward(self, floor_map: Tensor) -> tuple[Tensor, list[Tensor]]:
        if floor_map.ndim != 4 or floor_map.shape[1] != self.config.in_channels:
            raise ValueError(
                f"expected a (N, {self.config.in_channels}, h, w) map, got shape "
                f"{tuple(floor_map.shape)}"
            )
        features: list[Tensor] = []
        hidden = floor_map
        for stage in self.stages:
            hidden = stage(hidden)
            features.append(hidden)
        return self.head(hidden), features


__all__ = ["NLayerDiscriminator", "PatchDiscriminatorConfig"]
