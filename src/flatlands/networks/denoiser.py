"""The time-conditioned U-Net behind the stochastic samplers (Diffusion, Flow Matching,
FM+XAttn).

The network maps a noisy floor signal ``x_t`` (float ``(N, 1, h, w)``), a time ``t`` in
[0, 1] (float ``(N,)``) and the conditioning pair ``c = [F_obs, U]`` (float ``(N, 2, h, w)``
in {0, 1}; all zeros is the classifier-free-guidance null condition) to one output map
``(N, 1, h, w)``: the noise for Diffusion, the velocity for Flow Matching. It knows nothing
about the number of sampling steps or the noise schedule (those belong to
:mod:`flatlands.sampling`).

Architecture (DDPM-style, Ho et al. 2020): ``[x_t, c]`` concatenated channel-wise enters a
3 x 3 stem; each level has residual blocks (GroupNorm -> SiLU -> conv, the time embedding
applied as a per-channel scale and shift between the two convolutions), levels are joined
by stride-2 convolutions (down) and nearest upsampling + conv (up) with one skip per level,
a middle block with self-attention at the coarsest level, and a GroupNorm -> SiLU -> conv
head initialised to zero.

FM+XAttn adds a :class:`ConditionEncoder`: a small convolutional encoder over ``c`` that
produces spatial tokens (with a 2-D sinusoidal position code). Its mean token is added to
the time embedding (a FiLM-like global path through every residual block), and, unless
``cross_attention`` is off (the paper's ablation), the tokens are attended to by
cross-attention layers after the residual blocks of the levels in
``cross_attention_levels`` — downsampling levels 2 and 3, i.e. 64 x 64 and 32 x 32 for a
256 x 256 input (1/4 and 1/8 of any input side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

TIME_SCALE = 1000.0
"""The sinusoidal time code is taken of ``TIME_SCALE * t`` (t in [0, 1]), the DDPM range."""


@dataclass(frozen=True)
class DenoiserUNetConfig:
    """Constructor arguments of :class:`DenoiserUNet` (saved as its ``config.json``).

    Attributes:
        signal_channels: channels of ``x_t`` (1: the floor signal).
        condition_channels: channels of ``c`` (2: F_obs and U).
        out_channels: output channels (1: noise or velocity).
        base_channels: width of level 0; level ``l`` has ``base_channels * multipliers[l]``.
        channel_multipliers: one entry per level; ``len - 1`` stride-2 downsamplings, so
            input sides must be divisible by ``2**(len - 1)``.
        blocks_per_level: residual blocks per level on each side of the U.
        norm_groups: GroupNorm groups (every width must be divisible by it).
        attention_heads: heads of the self- and cross-attention layers.
        dropout: dropout inside the residual blocks.
        condition_encoder: build the :class:`ConditionEncoder` (FM+XAttn).
        cross_attention: inject the encoder's tokens by cross-attention (False = the paper's
            ablation that keeps the encoder's global path only).
        cross_attention_levels: levels (0 = full resolution) that get cross-attention.
        encoder_channels: width of the condition encoder and of its tokens.
        encoder_downsampling: stride-2 stages of the encoder (tokens at 1 / 2**n of the side).
        gradient_checkpointing: recompute residual blocks in the backward pass (training).
    """

    signal_channels: int = 1
    condition_channels: int = 2
    out_channels: int = 1
    base_channels: int = 64
    channel_multipliers: tuple[int, ...] = (1, 2, 4, 8)
    blocks_per_level: int = 2
    norm_groups: int = 32
    attention_heads: int = 4
    dropout: float = 0.0
    condition_encoder: bool = False
    cross_attention: bool = False
    cross_attention_levels: tuple[int, ...] = (2, 3)
    encoder_channels: int = 256
    encoder_downsampling: int = 3
    gradient_checkpointing: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "channel_multipliers", tuple(self.channel_multipliers))
        object.__setattr__(self, "cross_attention_levels", tuple(self.cross_attention_levels))
        if len(self.channel_multipliers) < 2:
            raise ValueError("need at least two levels (channel_multipliers)")
        if self.blocks_per_level < 1 or self.attention_heads < 1:
            raise ValueError("blocks_per_level and attention_heads must be >= 1")
        for width in (*self.widths, self.encoder_channels):
            if width % self.norm_groups or width % self.attention_heads:
                raise ValueError(f"width {width} must be divisible by norm_groups "
                                 f"({self.norm_groups}) and attention_heads "
                                 f"({self.attention_heads})")
        if self.cross_attention and not self.condition_encoder:
            raise ValueError("cross_attention needs the condition_encoder")
        bad = [level for level in self.cross_attention_levels
               if not 0 <= level < len(self.channel_multipliers)]
        if bad:
            raise ValueError(f"cross_attention_levels {bad} outside 0..{self.levels - 1}")
        if self.encoder_downsampling < 0:
            raise ValueError("encoder_downsampling must be >= 0")

    @property
    def levels(self) -> int:
        return len(self.channel_multipliers)

    @property
    def widths(self) -> tuple[int, ...]:
        """Channel width of each level."""
        return tuple(self.base_channels * multiplier for multiplier in self.channel_multipliers)

    @property
    def time_channels(self) -> int:
        """Width of the time embedding (4 x base, as in DDPM)."""
        return 4 * self.base_channels

    @classmethod
    def paper(cls, **overrides) -> DenoiserUNetConfig:
        """256 x 256: widths 64-128-256-512 (levels 256, 128, 64, 32), 2 blocks per level."""
        values = dict(base_channels=64, channel_multipliers=(1, 2, 4, 8), blocks_per_level=2,
                      norm_groups=32, attention_heads=4, encoder_channels=256,
                      encoder_downsampling=3)
        values.update(overrides)
        return cls(**values)

    @classmethod
    def cpu(cls, **overrides) -> DenoiserUNetConfig:
        """64 x 64: widths 16-32-64-128 (levels 64, 32, 16, 8), 1 block per level."""
        values = dict(base_channels=16, channel_multipliers=(1, 2, 4, 8), blocks_per_level=1,
                      norm_groups=8, attention_heads=4, encoder_channels=64,
                      encoder_downsampling=3)
        values.update(overrides)
        return cls(**values)



@dataclass(frozen=True)
class FMXAttnConfig(DenoiserUNetConfig):
    """The FM+XAttn network: the denoiser with the condition encoder and cross-attention on
    by default (``cross_attention=False`` is the paper's ablation that keeps the encoder)."""

    condition_encoder: bool = True
    cross_attention: bool = True


def timestep_embedding(time: Tensor, channels: int) -> Tensor:
    """Sinusoidal code of ``TIME_SCALE * time``: float ``(N,)`` -> ``(N, channels)``
    (cosines then sines, frequencies from 1 to 1/10000)."""
    half = channels // 2
    frequencies = torch.exp(-math.log(10_000.0) * torch.arange(half, device=time.device,
                                                               dtype=torch.float32) / half)
    angles = TIME_SCALE * time.float()[:, None] * frequencies[None]
    code = torch.cat([torch.cos(angles), torch.sin(angles)], dim=1)
    if channels % 2:
        code = F.pad(code, (0, 1))
    return code


def position_code(height: int, width: int, channels: int, device: torch.device) -> Tensor:
    """2-D sinusoidal position code of a ``height x width`` token grid, ``(h w, channels)``:
    half the channels code the row, half the column."""
    quarter = channels // 4
    frequencies = torch.exp(-math.log(10_000.0) * torch.arange(quarter, device=device,
                                                               dtype=torch.float32) / quarter)
    rows = torch.arange(height, device=device, dtype=torch.float32)[:, None] * frequencies
    cols = torch.arange(width, device=device, dtype=torch.float32)[:, None] * frequencies
    row_code = torch.cat([rows.sin(), rows.cos()], dim=1)[:, None].expand(height, width, -1)
    col_code = torch.cat([cols.sin(), cols.cos()], dim=1)[None].expand(height, width, -1)
    code = torch.cat([row_code, col_code], dim=-1).reshape(height * width, -1)
    return F.pad(code, (0, channels - code.shape[1]))


class ResidualBlock(nn.Module):
    """GroupNorm -> SiLU -> conv -> GroupNorm * (1 + scale) + shift -> SiLU -> dropout ->
    conv, plus a (1 x 1 when widths differ) skip; ``(scale, shift)`` from the embedding."""

    def __init__(self, in_channels: int, out_channels: int, embedding_channels: int,
                 groups: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(groups, in_channels)
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, padding=1)
        self.embedding = nn.Linear(embedding_channels, 2 * out_channels)
        self.norm2 = nn.GroupNorm(groups, out_channels)
        self.dropout = nn.Dropout(dropout)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1)
        nn.init.zeros_(self.conv2.weight)  # each block starts as the identity
        nn.init.zeros_(self.conv2.bias)
        self.skip = (nn.Identity() if in_channels == out_channels
                     else nn.Conv2d(in_channels, out_channels, 1))

    def forward(self, features: Tensor, embedding: Tensor) -> Tensor:
        hidden = self.conv1(F.silu(self.norm1(features)))
        scale, shift = self.embedding(F.silu(embedding))[:, :, None, None].chunk(2, dim=1)
        hidden = self.norm2(hidden) * (1 + scale) + shift
        hidden = self.conv2(self.dropout(F.silu(hidden)))
        return self.skip(features) + hidden


class Attention(nn.Module):
    """Multi-head (self- or cross-) attention over a feature map with a residual.

    Queries come from the GroupNorm-ed map ``(N, C, h, w)``; keys and values from the same
    map (self-attention) or from ``context`` tokens ``(N, L, context_channels)``.
    """

    def __init__(self, channels: int, heads: int, groups: int,
                 context_channels: int | None = None) -> None:
        super().__init__()
        self.heads = heads
        self.norm = nn.GroupNorm(groups, channels)
        self.context_norm = nn.LayerNorm(context_channels) if context_channels else None
        self.query = nn.Linear(channels, channels)
        self.key_value = nn.Linear(context_channels or channels, 2 * channels)
        self.out = nn.Linear(channels, channels)
        nn.init.zeros_(self.out.weight)  # starts as the identity
        nn.init.zeros_(self.out.bias)

    def forward(self, features: Tensor, context: Tensor | None = None) -> Tensor:
        batch, channels, height, width = features.shape
        tokens = self.norm(features).flatten(2).transpose(1, 2)  # (N, h w, C)
        if context is None:
            source = tokens
        else:
            assert self.context_norm is not None
            source = self.context_norm(context)
        query = self.query(tokens)
        key, value = self.key_value(source).chunk(2, dim=-1)

        def split(values: Tensor) -> Tensor:
            return values.unflatten(-1, (self.heads, -1)).transpose(1, 2)

        attended = F.scaled_dot_product_attention(split(query), split(key), split(value))
        attended = self.out(attended.transpose(1, 2).flatten(2))
        return features + attended.transpose(1, 2).reshape(batch, channels, height, width)


class ConditionEncoder(nn.Module):
    """Convolutional encoder of ``c = [F_obs, U]`` into spatial tokens.

    Forward: ``(N, condition_channels, h, w)`` -> tokens ``(N, (h / 2**n) (w / 2**n), C)``
    with a 2-D sinusoidal position code added (``n = encoder_downsampling``).
    """

    def __init__(self, config: DenoiserUNetConfig) -> None:
        super().__init__()
        width, groups = config.encoder_channels, config.norm_groups
        layers: list[nn.Module] = [nn.Conv2d(config.condition_channels, width, 3, padding=1)]
        for _ in range(config.encoder_downsampling):
            layers += [nn.GroupNorm(groups, width), nn.SiLU(),
                       nn.Conv2d(width, width, 3, stride=2, padding=1)]
        layers += [nn.GroupNorm(groups, width), nn.SiLU(), nn.Conv2d(width, width, 3, padding=1)]
        self.layers = nn.Sequential(*layers)

    def forward(self, condition: Tensor) -> Tensor:
        features = self.layers(condition)
        height, width = features.shape[-2:]
        tokens = features.flatten(2).transpose(1, 2)
        return tokens + position_code(height, width, tokens.shape[-1], tokens.device)


class Level(nn.Module):
    """The residual blocks of one level (with cross-attention after each when enabled)."""

    def __init__(self, in_channels: int, out_channels: int, config: DenoiserUNetConfig,
                 cross_attention: bool) -> None:
        super().__init__()
        groups = config.norm_groups
        self.blocks = nn.ModuleList()
        self.attentions = nn.ModuleList()
        for index in range(config.blocks_per_level):
            self.blocks.append(ResidualBlock(in_channels if index == 0 else out_channels,
                                             out_channels, config.time_channels, groups,
                                             config.dropout))
            self.attentions.append(
                Attention(out_channels, config.attention_heads, groups, config.encoder_channels)
                if cross_attention else nn.Identity())
        self.cross_attention = cross_attention
        self.gradient_checkpointing = config.gradient_checkpointing

    def forward(self, features: Tensor, embedding: Tensor, tokens: Tensor | None) -> Tensor:
        for block, attention in zip(self.blocks, self.attentions, strict=True):
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                features = checkpoint(block, features, embedding, use_reentrant=False)
            else:
                features = block(features, embedding)
            if self.cross_attention:
                features = attention(features, tokens)
        return features


class DenoiserUNet(nn.Module):
    """Time-conditioned U-Net: ``(x_t, t, c) -> (N, out_channels, h, w)``.

    Args:
        config: the architecture; ``DenoiserUNet(config)`` rebuilds a saved model exactly.

    Forward:
        signal: ``x_t``, float ``(N, signal_channels, h, w)``, sides divisible by
            ``2**(levels - 1)`` (and by ``2**encoder_downsampling`` with the encoder).
        time: float ``(N,)`` in [0, 1] (or a scalar for the whole batch).
        condition: float ``(N, condition_channels, h, w)``; zeros = the null condition.
    """

    def __init__(self, config: DenoiserUNetConfig) -> None:
        super().__init__()
        self.config = config
        widths, groups, time_channels = config.widths, config.norm_groups, config.time_channels
        self.time_mlp = nn.Sequential(nn.Linear(config.base_channels, time_channels), nn.SiLU(),
                                      nn.Linear(time_channels, time_channels))
        self.encoder = ConditionEncoder(config) if config.condition_encoder else None
        self.condition_embedding = (
            nn.Sequential(nn.Linear(config.encoder_channels, time_channels), nn.SiLU(),
                          nn.Linear(time_channels, time_channels))
            if config.condition_encoder else None)
        self.stem = nn.Conv2d(config.signal_channels + config.condition_channels, widths[0], 3,
                              padding=1)
        attend = {level: config.cross_attention and level in config.cross_attention_levels
                  for level in range(config.levels)}
        self.down_levels = nn.ModuleList()
        self.downsamples = nn.ModuleList()
        for level in range(config.levels):
            previous = widths[level - 1] if level else widths[0]
            self.down_levels.append(Level(previous, widths[level], config, attend[level]))
            if level < config.levels - 1:
                self.downsamples.append(nn.Conv2d(widths[level], widths[level], 3, stride=2,
                                                  padding=1))
        deepest = widths[-1]
        self.middle_in = ResidualBlock(deepest, deepest, time_channels, groups, config.dropout)
        self.middle_attention = Attention(deepest, config.attention_heads, groups)
        self.middle_out = ResidualBlock(deepest, deepest, time_channels, groups, config.dropout)
        # Decoder lists run from the deepest level up to level 0.
        self.up_levels = nn.ModuleList()
        self.upsamples = nn.ModuleList()
        for level in range(config.levels - 1, -1, -1):
            # the middle block or the previous level's upsampling gives widths[level]
            self.up_levels.append(Level(2 * widths[level], widths[level], config,
                                        attend[level]))
            if level > 0:
                self.upsamples.append(nn.Conv2d(widths[level], widths[level - 1], 3, padding=1))
        self.head = nn.Sequential(nn.GroupNorm(groups, widths[0]), nn.SiLU(),
                                  nn.Conv2d(widths[0], config.out_channels, 3, padding=1))
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, signal: Tensor, time: Tensor, condition: Tensor) -> Tensor:
        config = self.config
        self._check(signal, condition)
        time = torch.as_tensor(time, dtype=torch.float32, device=signal.device)
        if time.ndim == 0:
            time = time.expand(signal.shape[0])
        embedding = self.time_mlp(timestep_embedding(time, config.base_channels))
        tokens = None
        if self.encoder is not None:
            assert self.condition_embedding is not None
            tokens = self.encoder(condition)
            embedding = embedding + self.condition_embedding(tokens.mean(dim=1))
        features = self.stem(torch.cat([signal, condition], dim=1))
        skips: list[Tensor] = []
        for level, block in enumerate(self.down_levels):
            features = block(features, embedding, tokens)
            skips.append(features)
            if level < config.levels - 1:
                features = self.downsamples[level](features)
        features = self.middle_in(features, embedding)
        features = self.middle_attention(features)
        features = self.middle_out(features, embedding)
        for index, block in enumerate(self.up_levels):
            features = block(torch.cat([features, skips.pop()], dim=1), embedding, tokens)
            if index < config.levels - 1:
                features = F.interpolate(features, scale_factor=2.0, mode="nearest")
                features = self.upsamples[index](features)
        return self.head(features)

    def _check(self, signal: Tensor, condition: Tensor) -> None:
        config = self.config
        if signal.ndim != 4 or signal.shape[1] != config.signal_channels:
            raise ValueError(f"expected x_t of shape (N, {config.signal_channels}, h, w), got "
                             f"{tuple(signal.shape)}")
        expected = (signal.shape[0], config.condition_channels, *signal.shape[-2:])
        if tuple(condition.shape) != expected:
            raise ValueError(f"expected a condition of shape {expected}, got "
                             f"{tuple(condition.shape)}")
        multiple = 2 ** max(config.levels - 1,
                            config.encoder_downsampling if config.condition_encoder else 0)
        height, width = signal.shape[-2:]
        if height % multiple or width % multiple:
            raise ValueError(f"input sides ({height}, {width}) must be divisible by {multiple}")
