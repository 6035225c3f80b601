"""PConv-UNet (Liu et al. 2018) for floor completion.

The network takes the model input ``[F_obs, U]`` (float ``(N, 2, h, w)`` in {0, 1}) and
builds its validity mask from the U channel: valid = observed = ``1 - U``. Both channels are
the input features; since partial convolutions ignore features where the mask is 0, the
unobserved region enters through the mask alone, and the output does not depend on the
feature values under U.

Architecture (Liu et al.'s, depth configurable):
- Encoder: ``depth`` stride-2 partial convolutions, kernels 7-5-5-3-3-3-3-3 and widths
  64-128-256-512-512-512-512-512 at the paper preset (8 levels: 256 x 256 reaches 1 x 1),
  each followed by normalisation (not the first) and ReLU.
- Decoder: at each level, nearest 2x upsampling of features and mask, concatenation with the
  encoder features and mask of the level above (the input itself at the top), a 3 x 3
  partial convolution to that level's width, normalisation and LeakyReLU(0.2); the last
  layer outputs the logits, without normalisation or activation.
- Normalisation: GroupNorm instead of the paper's BatchNorm. BatchNorm statistics depend on
  how a batch is split across DDP ranks (so multi-process training would not equal
  single-process training on the global batch), differ between training and evaluation,
  and would be updated twice per step under activation checkpointing; GroupNorm has none of
  these problems. Positions with no valid input are exactly 0 before normalisation, so the
  statistics depend on the mask but not on the features under it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from flatlands.networks.partial_conv import PartialConv2d
from flatlands.networks.unet import check_model_input

PAPER_WIDTHS = (64, 128, 256, 512, 512, 512, 512, 512)
PAPER_KERNEL_SIZES = (7, 5, 5, 3, 3, 3, 3, 3)
CPU_WIDTHS = (16, 32, 64, 128, 128)
CPU_KERNEL_SIZES = (7, 5, 5, 3, 3)


@dataclass(frozen=True)
class PConvUNetConfig:
    """Constructor arguments of :class:`PConvUNet` (saved as its ``config.json``).

    Attributes:
        in_channels: input channels (2: F_obs and U; the U channel, index
            ``unobserved_channel``, also defines the mask).
        out_channels: output channels (1: floor logit).
        widths: encoder width per level; ``depth = len(widths)`` stride-2 levels, so inputs
            need sides divisible by ``2**depth``.
        kernel_sizes: encoder kernel size per level (odd); the decoder uses 3 x 3.
        norm_groups: GroupNorm groups; every width must be divisible by it.
        unobserved_channel: index of U in the input.
        gradient_checkpointing: recompute each level in the backward pass instead of
            storing its activations; training only.
    """

    in_channels: int = 2
    out_channels: int = 1
    widths: tuple[int, ...] = PAPER_WIDTHS
    kernel_sizes: tuple[int, ...] = PAPER_KERNEL_SIZES
    norm_groups: int = 32
    unobserved_channel: int = 1
    gradient_checkpointing: bool = False

    def __post_init__(self) -> None:
        # JSON gives lists back; keep the config hashable and equal to the saved one.
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        object.__setattr__(self, "kernel_sizes", tuple(int(k) for k in self.kernel_sizes))
        if not self.widths or len(self.widths) != len(self.kernel_sizes):
            raise ValueError("widths and kernel_sizes must be non-empty and of equal length")
        if any(k < 1 or k % 2 == 0 for k in self.kernel_sizes):
            raise ValueError(f"kernel sizes must be odd, got {self.kernel_sizes}")
        if self.norm_groups < 1 or any(w % self.norm_groups for w in self.widths):
            raise ValueError(
                f"every width {self.widths} must be a multiple of norm_groups ({self.norm_groups})"
            )
        if not 0 <= self.unobserved_channel < self.in_channels:
            raise ValueError("unobserved_channel must index an input channel")

    @property
    def depth(self) -> int:
        """Number of stride-2 encoder levels."""
        return len(self.widths)

    @classmethod
    def paper(cls, depth: int = 8) -> PConvUNetConfig:
        """Liu et al.'s encoder/decoder; ``depth`` < 8 keeps the first levels (for 64 or 128
        inputs: depth 6 or 7 reaches 1 x 1)."""
        if not 1 <= depth <= len(PAPER_WIDTHS):
            raise ValueError(f"paper depth must be in 1..{len(PAPER_WIDTHS)}, got {depth}")
        return cls(
            widths=PAPER_WIDTHS[:depth], kernel_sizes=PAPER_KERNEL_SIZES[:depth], norm_groups=32
        )

    @classmethod
    def cpu(cls) -> PConvUNetConfig:
        """Five levels (7-5-5-3-3) of widths 16-32-64-128-128, GroupNorm 8; any side divisible
        by 32."""
        return cls(widths=CPU_WIDTHS, kernel_sizes=CPU_KERNEL_SIZES, norm_groups=8)


class PartialConvLayer(nn.Module):
    """Partial convolution -> optional GroupNorm -> optional activation.

    Forward: ``(features, mask)`` as for :class:`PartialConv2d` (a tensor or channel parts)
    -> ``(features (N, C_out, h', w'), mask (N, 1, h', w'))``.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        stride: int,
        norm_groups: int | None,
        activation: nn.Module | None,
    ) -> None:
        super().__init__()
        # A bias before a normalisation is redundant (the norm has its own shift).
        self.conv = PartialConv2d(
            in_channels,
            out_channels,
            kernel_size,
            stride=stride,
            padding=kernel_size // 2,
            bias=norm_groups is None,
        )
        self.norm = nn.GroupNorm(norm_groups, out_channels) if norm_groups else nn.Identity()
        self.activation = activation if activation is not None else nn.Identity()

    def forward(
        self, features: Tensor | Sequence[Tensor], mask: Tensor | Sequence[Tensor]
    ) -> tuple[Tensor, Tensor]:
        features, mask = self.conv(features, mask)
        return self.activation(self.norm(features)), mask


class PConvUNet(nn.Module):
    """Partial-convolution U-Net returning floor logits.

    Args:
        config: the architecture; ``PConvUNet(config)`` rebuilds a saved model exactly.

    Forward:
        model_input: float ``(N, in_channels, h, w)`` in {0, 1}, ``h`` and ``w`` divisible by
            ``2**config.depth``; channel ``config.unobserved_channel`` is U.

        Returns float ``(N, out_channels, h, w)`` logits.
    """

    def __init__(self, config: PConvUNetConfig) -> None:
        super().__init__()
        self.config = config
        groups = config.norm_groups
        widths = (config.in_channels, *config.widths)
        self.encoder = nn.ModuleList(
            PartialConvLayer(
                widths[level - 1],
                widths[level],
                config.kernel_sizes[level - 1],
                stride=2,
                norm_groups=groups if level > 1 else None,
                activation=nn.ReLU(inplace=True),
            )
            for level in range(1, config.depth + 1)
        )
        # Decoder from the deepest level up: level l merges the upsampled level-l output
        # with the level-(l-1) encoder output (the input at l = 1).
        self.decoder = nn.ModuleList(
            PartialConvLayer(
                widths[level] + widths[level - 1],
                widths[level - 1] if level > 1 else config.out_channels,
                3,
                stride=1,
                norm_groups=groups if level > 1 else None,
                activation=nn.LeakyReLU(0.2, inplace=True) if level > 1 else None,
            )
            for level in range(config.depth, 0, -1)
        )

    def input_mask(self, model_input: Tensor) -> Tensor:
        """Validity mask ``1 - U``, ``(N, 1, h, w)`` in the input's dtype."""
        channel = self.config.unobserved_channel
        return 1.0 - model_input[:, channel : channel + 1]

    def _layer(
        self,
        layer: nn.Module,
        features: Tensor | tuple[Tensor, ...],
        mask: Tensor | tuple[Tensor, ...],
    ) -> tuple[Tensor, Tensor]:
        if self.config.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return checkpoint(layer, features, mask, use_reentrant=False)
        return layer(features, mask)

    def forward(self, model_input: Tensor) -> Tensor:
        check_model_input(model_input, self.config.in_channels, 2**self.config.depth)
        features, mask = model_input, self.input_mask(model_input)
        skips = [(features, mask)]
        for layer in self.encoder:
            features, mask = self._layer(layer, features, mask)
            skips.append((features, mask))
        skips.pop()  # the bottleneck is not a skip
        for layer in self.decoder:
            skip_features, skip_mask = skips.pop()
            features = F.interpolate(features, scale_factor=2.0, mode="nearest")
            mask = F.interpolate(mask, scale_factor=2.0, mode="nearest")
            # Each concatenated part keeps its own mask (partial conv over the parts).
            features, mask = self._layer(layer, (features, skip_features), (mask, skip_mask))
        return features
