"""U-Net (Ronneberger et al. 2015) with GroupNorm (Wu & He 2018) for floor completion.

The network maps the model input ``[F_obs, U]`` (float ``(N, 2, h, w)``, values in {0, 1})
to floor logits ``(N, 1, h, w)``. The backbone is the original U-Net: a contracting path of
double-conv blocks separated by 2 x 2 max pooling (widths 64-128-256-512-1024 at the paper
preset), an expanding path of 2 x 2 transposed convolutions ("up-convolutions" that halve the
width, as in the original) each followed by a skip concatenation and a double-conv block,
and a 1 x 1 head. Two adaptations: convolutions are padded ("same") so the output grid is the
input grid (a dense per-cell prediction, no cropping), and each convolution is followed by
GroupNorm, which, unlike BatchNorm, does not depend on the per-device batch (DDP splits) and
behaves identically in training and evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint


@dataclass(frozen=True)
class UNetConfig:
    """Constructor arguments of :class:`UNet` (saved as its ``config.json``).

    Attributes:
        in_channels: input channels (2: F_obs and U).
        out_channels: output channels (1: floor logit).
        base_channels: width of the first level; level ``i`` has ``base_channels * 2**i``.
        depth: number of 2 x 2 downsamplings (4 in the original U-Net); inputs must have
            sides divisible by ``2**depth``.
        norm_groups: GroupNorm groups; every level's width must be divisible by it.
        gradient_checkpointing: recompute each double-conv block in the backward pass
            (``torch.utils.checkpoint``) instead of storing its activations; training only.
    """

    in_channels: int = 2
    out_channels: int = 1
    base_channels: int = 64
    depth: int = 4
    norm_groups: int = 32
    gradient_checkpointing: bool = False

    def __post_init__(self) -> None:
        if self.in_channels < 1 or self.out_channels < 1:
            raise ValueError("in_channels and out_channels must be >= 1")
        if self.depth < 1:
            raise ValueError(f"depth must be >= 1, got {self.depth}")
        if self.norm_groups < 1 or self.base_channels < 1 or self.base_channels % self.norm_groups:
            raise ValueError(
                f"base_channels ({self.base_channels}) must be a positive multiple of "
                f"norm_groups ({self.norm_groups})"
            )

    @classmethod
    def paper(cls) -> UNetConfig:
        """The original U-Net widths 64-128-256-512-1024 (4 downsamplings), GroupNorm 32."""
        return cls(base_channels=64, depth=4, norm_groups=32)

    @classmethod
    def cpu(cls) -> UNetConfig:
        """Same topology at a quarter of the widths (16-32-64-128-256), GroupNorm 8."""
        return cls(base_channels=16, depth=4, norm_groups=8)

    @property
    def widths(self) -> tuple[int, ...]:
        """Channel width of each level, ``depth + 1`` entries (the last is the bottleneck)."""
        return tuple(self.base_channels * 2**level for level in range(self.depth + 1))


class DoubleConv(nn.Sequential):
    """(conv 3 x 3 -> GroupNorm -> ReLU) x 2; spatial size preserved.

    Convolutions carry no bias: the GroupNorm that follows each one has its own shift.
    """

    def __init__(self, in_channels: int, out_channels: int, norm_groups: int) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
            nn.GroupNorm(norm_groups, out_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
            nn.GroupNorm(norm_groups, out_channels),
            nn.ReLU(inplace=True),
        )


class UNet(nn.Module):
    """U-Net with GroupNorm returning floor logits.

    Args:
        config: the architecture; ``UNet(config)`` rebuilds a saved model exactly.

    Forward:
        model_input: float ``(N, in_channels, h, w)`` with ``h`` and ``w`` divisible by
            ``2**config.depth`` (any such resolution, e.g. 64, 128, 256).

        Returns float ``(N, out_channels, h, w)`` logits.
    """

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        widths = config.widths
        groups = config.norm_groups
        self.stem = DoubleConv(config.in_channels, widths[0], groups)
        self.pool = nn.MaxPool2d(2)
        self.down_blocks = nn.ModuleList(
            DoubleConv(widths[level - 1], widths[level], groups)
            for level in range(1, config.depth + 1)
        )
        # Decoder lists run from the deepest level up to level 1.
        self.up_convs = nn.ModuleList(
            nn.ConvTranspose2d(widths[level], widths[level - 1], 2, stride=2)
            for level in range(config.depth, 0, -1)
        )
        self.up_blocks = nn.ModuleList(
            DoubleConv(2 * widths[level - 1], widths[level - 1], groups)
            for level in range(config.depth, 0, -1)
        )
        self.head = nn.Conv2d(widths[0], config.out_channels, 1)

    def _block(self, block: nn.Module, features: Tensor) -> Tensor:
        if self.config.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return checkpoint(block, features, use_reentrant=False)
        return block(features)

    def forward(self, model_input: Tensor) -> Tensor:
        check_model_input(model_input, self.config.in_channels, 2**self.config.depth)
        features = self._block(self.stem, model_input)
        skips = [features]
        for block in self.down_blocks:
            features = self._block(block, self.pool(features))
            skips.append(features)
        skips.pop()  # the bottleneck is not a skip
        for up_conv, block in zip(self.up_convs, self.up_blocks, strict=True):
            features = torch.cat([up_conv(features), skips.pop()], dim=1)
            features = self._block(block, features)
        return self.head(features)


def check_model_input(model_input: Tensor, channels: int, multiple: int) -> None:
    """Raise ``ValueError`` unless ``model_input`` is ``(N, channels, h, w)`` with ``h`` and
    ``w`` divisible by ``multiple`` (the network's total downsampling factor)."""
    if model_input.ndim != 4 or model_input.shape[1] != channels:
        raise ValueError(
            f"expected a (N, {channels}, h, w) input, got shape {tuple(model_input.shape)}"
        )
    height, width = model_input.shape[-2:]
    if height % multiple or width % multiple:
        raise ValueError(
            f"input sides ({height}, {width}) must be divisible by {multiple} "
            f"(2**depth for this network)"
        )
