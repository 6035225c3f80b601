"""LaMa's Fourier-convolution generator (Suvorov et al. 2022) for floor completion.

The backbone is LaMa's ``FFCResNetGenerator`` at its ``ffc_resnet_075`` configuration:

    ReflectionPad(3) -> FFC 7x7 (all local) + BN + ReLU
    -> n_downsampling x [FFC 3x3 stride 2 + BN + ReLU]   (all local; the last one splits its
                                                          output 25 % local / 75 % global)
    -> n_blocks x FFCResnetBlock (global ratio 0.75, reflect padding)
    -> concat(local, global)
    -> n_downsampling x [ConvTranspose 3x3 stride 2 + BN + ReLU]
    -> ReflectionPad(3) -> Conv 7x7 -> logits

Widths double at each downsampling (``base_channels * 2**i``, capped at ``max_features``).
Adaptations to binary floor completion (paper, "LaMa and LaMa-Ensemble"): the input is the
2-channel ``[F_obs, U]`` (LaMa: masked RGB + mask, 4 channels) and the output 1 channel. The
network returns *logits*: LaMa's final sigmoid is applied by the objective
(:mod:`flatlands.training.objectives.lama`) for its L1 loss, the discriminator and
prediction, so the network's output layer matches the other backbones'.

:class:`LamaConfig` holds both networks' architecture (the generator's and the PatchGAN
discriminator's); the loss weights are the training recipe's
(:class:`flatlands.training.objectives.lama.LamaRecipe`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from flatlands.networks.discriminator import PatchDiscriminatorConfig
from flatlands.networks.ffc import FFC_BN_ACT, FeaturePair, FFCResnetBlock, concat_pair


@dataclass(frozen=True)
class LamaConfig:
    """Constructor arguments of :class:`LamaGenerator` and of its PatchGAN discriminator
    (saved in the model's ``config.json``).

    Attributes:
        in_channels: generator input channels (2: F_obs and U).
        out_channels: generator output channels (1: floor logit).
        base_channels: LaMa's ``ngf``, width after the 7x7 stem.
        n_downsampling: stride-2 stages (and as many transposed-convolution stages); input
            sides must be divisible by ``2**n_downsampling``.
        n_blocks: FFC ResNet blocks at the bottleneck.
        ratio_global: global share of the bottleneck channels (LaMa's ``ratio_gin`` =
            ``ratio_gout`` of ``resnet_conv_kwargs``); the stem and downsampling are local.
        max_features: cap on any stage's width (LaMa's ``max_features``).
        enable_lfu: local Fourier unit in the spectral transforms (off in ffc_resnet_075).
        gradient_checkpointing: recompute each ResNet block in the backward pass instead of
            storing its activations (training only; BatchNorm running statistics are updated
            once per step, as without checkpointing).
        discriminator_channels: PatchGAN discriminator ``ndf``.
        discriminator_layers: PatchGAN discriminator ``n_layers``.
    """

    in_channels: int = 2
    out_channels: int = 1
    base_channels: int = 64
    n_downsampling: int = 3
    n_blocks: int = 9
    ratio_global: float = 0.75
    max_features: int = 1024
    enable_lfu: bool = False
    gradient_checkpointing: bool = False
    discriminator_channels: int = 64
    discriminator_layers: int = 4

    def __post_init__(self) -> None:
        if self.in_channels < 1 or self.out_channels < 1:
            raise ValueError("in_channels and out_channels must be >= 1")
        if self.base_channels < 1 or self.n_downsampling < 1 or self.n_blocks < 0:
            raise ValueError(
                "base_channels and n_downsampling must be >= 1 and n_blocks >= 0, got "
                f"{self.base_channels}, {self.n_downsampling}, {self.n_blocks}"
            )
        if not 0.0 <= self.ratio_global <= 1.0:
            raise ValueError(f"ratio_global must lie in [0, 1], got {self.ratio_global}")

    @classmethod
    def paper(cls) -> LamaConfig:
        """LaMa's ``ffc_resnet_075`` generator (ngf 64, 3 downsamplings, 9 blocks, ratio
        0.75, no LFU) and its pix2pixHD discriminator (ndf 64, 4 layers)."""
        return cls()

    @classmethod
    def cpu(cls) -> LamaConfig:
        """Same topology at a quarter of the widths and 3 ResNet blocks."""
        return cls(base_channels=16, n_blocks=3, discriminator_channels=16)

    @property
    def downsampling_factor(self) -> int:
        """``2**n_downsampling``: the input sides must be multiples of it."""
        return 2**self.n_downsampling

    def width(self, stage: int) -> int:
        """Channels after downsampling stage ``stage`` (0 = the stem)."""
        return min(self.max_features, self.base_channels * 2**stage)

    def discriminator_config(self) -> PatchDiscriminatorConfig:
        """The discriminator's config: it sees the 1-channel completed floor map."""
        return PatchDiscriminatorConfig(
            in_channels=self.out_channels,
            base_channels=self.discriminator_channels,
            n_layers=self.discriminator_layers,
        )


class LamaGenerator(nn.Module):
    """LaMa's FFC ResNet generator returning floor logits.

    Args:
        config: the architecture; ``LamaGenerator(config)`` rebuilds a saved model exactly.

    Forward:
        model_input: float ``(N, in_channels, h, w)`` with ``h`` and ``w`` divisible by
            ``2**config.n_downsampling`` (e.g. 64, 128, 256).

        Returns float ``(N, out_channels, h, w)`` logits (float32 for float32 input).
    """

    def __init__(self, config: LamaConfig) -> None:
        super().__init__()
        self.config = config
        self.stem_pad = nn.ReflectionPad2d(3)
        self.stem = FFC_BN_ACT(
            config.in_channels, config.base_channels, kernel_size=7, ratio_gin=0.0,
            ratio_gout=0.0, enable_lfu=config.enable_lfu,
        )
        last = config.n_downsampling - 1
        self.down = nn.ModuleList(
            FFC_BN_ACT(
                config.width(stage), config.width(stage + 1), kernel_size=3, ratio_gin=0.0,
                ratio_gout=config.ratio_global if stage == last else 0.0, stride=2, padding=1,
                enable_lfu=config.enable_lfu,
            )
            for stage in range(config.n_downsampling)
        )
        bottleneck = config.width(config.n_downsampling)
        self.blocks = nn.ModuleList(
            FFCResnetBlock(bottleneck, config.ratio_global, enable_lfu=config.enable_lfu)
            for _ in range(config.n_blocks)
        )
        up: list[nn.Module] = []
        for stage in range(config.n_downsampling, 0, -1):
            # LaMa halves int(ngf * mult / 2), capped, which equals width(stage - 1)
            up += [
                nn.ConvTranspose2d(
                    config.width(stage), config.width(stage - 1), kernel_size=3, stride=2,
                    padding=1, output_padding=1,
                ),
                nn.BatchNorm2d(config.width(stage - 1)),
                nn.ReLU(inplace=True),
            ]
        self.up = nn.Sequential(*up)
        self.head = nn.Sequential(
            nn.ReflectionPad2d(3), nn.Conv2d(config.base_channels, config.out_channels, 7)
        )

    def forward(self, model_input: Tensor) -> Tensor:
        factor = self.config.downsampling_factor
        if model_input.ndim != 4 or model_input.shape[1] != self.config.in_channels:
            raise ValueError(
                f"expected a (N, {self.config.in_channels}, h, w) input, got shape "
                f"{tuple(model_input.shape)}"
            )
        if model_input.shape[-2] % factor or model_input.shape[-1] % factor:
            raise ValueError(
                f"input sides {tuple(model_input.shape[-2:])} must be divisible by {factor} "
                f"(2**n_downsampling)"
            )
        features: FeaturePair = self.stem(self.stem_pad(model_input))
        for layer in self.down:
            features = layer(features)
        use_checkpoint = (
            self.config.gradient_checkpointing and self.training and torch.is_grad_enabled()
        )
        for block in self.blocks:
            features = _checkpointed(block, features) if use_checkpoint else block(features)
        return self.head(self.up(concat_pair(features)))


def _checkpointed(block: nn.Module, features: FeaturePair) -> FeaturePair:
    """Run ``block`` under activation checkpointing, its BatchNorm statistics updated once.

    The backward pass re-runs the block's forward in training mode, which would update the
    running statistics a second time; the re-run keeps them frozen instead.
    """
    recomputing = False

    def run(local: Tensor | None, global_: Tensor | None) -> FeaturePair:
        nonlocal recomputing
        if recomputing:
            with _frozen_batchnorm_statistics(block):
                return block((local, global_))
        recomputing = True
        return block((local, global_))

    return checkpoint(run, *features, use_reentrant=False)


@contextmanager
def _frozen_batchnorm_statistics(module: nn.Module) -> Iterator[None]:
    """Within the block, BatchNorm layers normalise with batch statistics as usual but leave
    ``running_mean`` / ``running_var`` / ``num_batches_tracked`` unchanged (momentum 0)."""
    norms = [
        layer
        for layer in module.modules()
        if isinstance(layer, nn.modules.batchnorm._BatchNorm) and layer.track_running_stats
    ]
    saved = [(layer.momentum, layer.num_batches_tracked.clone()) for layer in norms]
    for layer in norms:
        layer.momentum = 0.0
    try:
        yield
    finally:
        for layer, (momentum, tracked) in zip(norms, saved, strict=True):
            layer.momentum = momentum
            layer.num_batches_tracked.copy_(tracked)


__all__ = ["LamaConfig", "LamaGenerator"]
