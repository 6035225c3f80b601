"""Fast Fourier Convolution (FFC) building blocks of LaMa's generator.

Learned from LaMa's ``saicinpainting/training/modules/ffc.py`` (Suvorov et al. 2022, after
Chi et al. 2020). An FFC splits its channels into a *local* part (ordinary convolutions)
and a *global* part whose global-to-global path is a :class:`SpectralTransform`: a 1x1
convolution applied to the 2-d spectrum of the feature map, so one layer has an
image-wide receptive field.

Feature maps travel between FFC layers as a pair ``(local, global)`` of float tensors
``(N, C_l, h, w)`` and ``(N, C_g, h, w)``; a part with no channels is ``None``. The
channel split of a layer with ``C`` channels and global ratio ``r`` is
``C_g = int(C * r)``, ``C_l = C - C_g`` (LaMa's rounding).

The Fourier transforms (and the spectral 1x1 convolution between them) always run in
float32 with autocast disabled: low-precision FFTs lose the large DC term's neighbours and
cuFFT's half precision only supports power-of-two sizes.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

FeaturePair = tuple[Tensor | None, Tensor | None]
"""``(local, global)`` feature maps; a part with zero channels is ``None``."""


def split_channels(channels: int, ratio_global: float) -> tuple[int, int]:
    """The ``(local, global)`` channel counts of ``channels`` at global ratio ``ratio_global``.

    ``global = int(channels * ratio_global)`` (truncation, as LaMa), ``local`` the rest.
    """
    if not 0.0 <= ratio_global <= 1.0:
        raise ValueError(f"global ratio must lie in [0, 1], got {ratio_global}")
    global_channels = int(channels * ratio_global)
    return channels - global_channels, global_channels


class FourierUnit(nn.Module):
    """Pointwise convolution in the frequency domain.

    ``rfft2`` over the two spatial axes (``norm="ortho"``), real and imaginary parts
    stacked as channels (``[c0.re, c0.im, c1.re, ...]``), 1x1 convolution (no bias) +
    BatchNorm + ReLU on that ``(N, 2C, h, w // 2 + 1)`` spectrum, then ``irfft2`` back to
    ``(h, w)``. Runs in float32 (float64 for float64 input) under any autocast; the output
    has the input's dtype.

    Args:
        in_channels: C_in of the spatial input.
        out_channels: C_out of the spatial output.
    """

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2 * in_channels, 2 * out_channels, kernel_size=1, bias=False)
        self.bn = nn.BatchNorm2d(2 * out_channels)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        """``(N, C_in, h, w)`` -> ``(N, C_out, h, w)``, same dtype as ``x``."""
        height, width = x.shape[-2:]
        # at least float32 (a float64 model stays float64)
        precision = torch.float64 if x.dtype == torch.float64 else torch.float32
        with torch.autocast(device_type=x.device.type, enabled=False):
            spectrum = torch.fft.rfft2(x.to(precision), norm="ortho")  # (N, C, h, w//2+1)
            stacked = torch.stack((spectrum.real, spectrum.imag), dim=2).flatten(1, 2)
            stacked = self.relu(self.bn(self.conv(stacked)))
            real, imag = stacked.unflatten(1, (-1, 2)).unbind(dim=2)
            out = torch.fft.irfft2(torch.complex(real, imag), s=(height, width), norm="ortho")
        return out.to(x.dtype)


class SpectralTransform(nn.Module):
    """The global-to-global path of an FFC.

    ``x -> [AvgPool 2x2 if stride 2] -> 1x1 conv (C_in -> C_out/2) + BN + ReLU = y``, then
    ``1x1 conv (C_out/2 -> C_out)`` of ``y + FourierUnit(y) [+ LFU(y)]``. The optional local
    Fourier unit (LFU) applies a Fourier unit to the 2 x 2 spatial quadrants of the first
    quarter of ``y``'s channels stacked as channels, and tiles its output back 2 x 2.

    Args:
        in_channels, out_channels: C_in, C_out (C_out even; divisible by 8 with LFU).
        stride: 1 or 2.
        enable_lfu: add the local Fourier unit (LaMa's ``ffc_resnet_075`` has it off).
    """

    def __init__(
        self, in_channels: int, out_channels: int, stride: int = 1, enable_lfu: bool = False
    ) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"stride must be 1 or 2, got {stride}")
        if out_channels % 2 or (enable_lfu and out_channels % 8):
            raise ValueError(
                f"out_channels {out_channels} must be even (a multiple of 8 with the LFU)"
            )
        hidden = out_channels // 2
        self.enable_lfu = enable_lfu
        self.downsample = nn.AvgPool2d(kernel_size=2, stride=2) if stride == 2 else nn.Identity()
        self.conv1 = nn.Sequential(
            nn.Conv2d(in_channels, hidden, kernel_size=1, bias=False),
            nn.BatchNorm2d(hidden),
            nn.ReLU(inplace=True),
        )
        self.fu = FourierUnit(hidden, hidden)
        self.lfu = FourierUnit(hidden, hidden) if enable_lfu else None
        self.conv2 = nn.Conv2d(hidden, out_channels, kernel_size=1, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        """``(N, C_in, h, w)`` -> ``(N, C_out, h / stride, w / stride)``."""
        y = self.conv1(self.downsample(x))
        out = y + self.fu(y)
        if self.lfu is not None:
            height, width = y.shape[-2:]
            if height % 2 or width % 2:
                raise ValueError(f"the LFU needs even spatial sizes, got {height} x {width}")
            quarter = y[:, : y.shape[1] // 4]
            rows = torch.cat(torch.split(quarter, height // 2, dim=-2), dim=1)
            quadrants = torch.cat(torch.split(rows, width // 2, dim=-1), dim=1)
            out = out + self.lfu(quadrants).repeat(1, 1, 2, 2)
        return self.conv2(out)


class FFC(nn.Module):
    """Fast Fourier convolution: four paths between the local and global channel groups.

    ``out_local = conv_l2l(x_local) + conv_g2l(x_global)`` and
    ``out_global = conv_l2g(x_local) + spectral_g2g(x_global)``, where the three ``conv_*``
    are ordinary ``kernel_size`` convolutions (``padding_mode``, no bias by default) and
    ``spectral_g2g`` is a :class:`SpectralTransform`. A path whose input or output group
    is empty does not exist.

    Args:
        in_channels, out_channels: total channels (local + global).
        kernel_size, stride, padding, dilation, bias: of the spatial convolutions.
        ratio_gin, ratio_gout: global share of the input / output channels.
        enable_lfu: LFU in the spectral path.
        padding_mode: of the spatial convolutions (LaMa: ``"reflect"``).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        ratio_gin: float,
        ratio_gout: float,
        stride: int = 1,
        padding: int = 0,
        dilation: int = 1,
        bias: bool = False,
        enable_lfu: bool = False,
        padding_mode: str = "reflect",
    ) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"stride must be 1 or 2, got {stride}")
        in_local, in_global = split_channels(in_channels, ratio_gin)
        out_local, out_global = split_channels(out_channels, ratio_gout)
        self.in_split = (in_local, in_global)
        self.out_split = (out_local, out_global)

        def spatial(c_in: int, c_out: int) -> nn.Conv2d | None:
            if c_in == 0 or c_out == 0:
                return None
            return nn.Conv2d(
                c_in, c_out, kernel_size, stride, padding, dilation,
                bias=bias, padding_mode=padding_mode,
            )

        self.conv_l2l = spatial(in_local, out_local)
        self.conv_l2g = spatial(in_local, out_global)
        self.conv_g2l = spatial(in_global, out_local)
        self.spectral_g2g = (
            SpectralTransform(in_global, out_global, stride, enable_lfu)
            if in_global and out_global
            else None
        )

    def forward(self, x: FeaturePair | Tensor) -> FeaturePair:
        """``(local, global)`` (or a plain tensor = all local) -> ``(local, global)``."""
        x_local, x_global = x if isinstance(x, tuple) else (x, None)
        out_local = _sum(_apply(self.conv_l2l, x_local), _apply(self.conv_g2l, x_global))
        out_global = _sum(_apply(self.conv_l2g, x_local), _apply(self.spectral_g2g, x_global))
        return out_local, out_global


def _apply(layer: nn.Module | None, x: Tensor | None) -> Tensor | None:
    return None if layer is None or x is None else layer(x)


def _sum(a: Tensor | None, b: Tensor | None) -> Tensor | None:
    if a is None:
        return b
    return a if b is None else a + b


class FFC_BN_ACT(nn.Module):  # LaMa's name
    """An :class:`FFC` followed by BatchNorm and an activation on each non-empty group.

    Args:
        in_channels, out_channels, kernel_size, ratio_gin, ratio_gout, stride, padding,
            dilation, bias, enable_lfu, padding_mode: as :class:`FFC`.
        activation: ``"relu"``, ``"leaky_relu"`` (slope 0.2) or ``"identity"``.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        ratio_gin: float,
        ratio_gout: float,
        stride: int = 1,
        padding: int = 0,
        dilation: int = 1,
        bias: bool = False,
        enable_lfu: bool = False,
        padding_mode: str = "reflect",
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.ffc = FFC(
            in_channels, out_channels, kernel_size, ratio_gin, ratio_gout, stride, padding,
            dilation, bias, enable_lfu, padding_mode,
        )
        out_local, out_global = self.ffc.out_split
        self.bn_local = nn.BatchNorm2d(out_local) if out_local else None
        self.bn_global = nn.BatchNorm2d(out_global) if out_global else None
        self.act = _activation(activation)

    def forward(self, x: FeaturePair | Tensor) -> FeaturePair:
        """``(local, global)`` -> ``(local, global)`` with ``out_split`` channels."""
        out_local, out_global = self.ffc(x)
        if out_local is not None:
            out_local = self.act(self.bn_local(out_local))
        if out_global is not None:
            out_global = self.act(self.bn_global(out_global))
        return out_local, out_global


def _activation(name: str) -> nn.Module:
    if name == "relu":
        return nn.ReLU(inplace=True)
    if name == "leaky_relu":
        return nn.LeakyReLU(0.2, inplace=True)
    if name == "identity":
        return nn.Identity()
    raise ValueError(f"unknown activation {name!r}")


class FFCResnetBlock(nn.Module):
    """Residual block of two 3x3 :class:`FFC_BN_ACT` layers at a fixed channel split.

    ``(l, g) -> (l, g) + conv2(conv1((l, g)))`` group by group.

    Args:
        channels: total channels (local + global), kept.
        ratio_global: global share of the channels (LaMa: 0.75).
        dilation: of both 3x3 convolutions (padding = dilation, so sizes are kept).
        enable_lfu, padding_mode: as :class:`FFC`.
    """

    def __init__(
        self,
        channels: int,
        ratio_global: float,
        dilation: int = 1,
        enable_lfu: bool = False,
        padding_mode: str = "reflect",
    ) -> None:
        super().__init__()
        layer = dict(
            kernel_size=3, ratio_gin=ratio_global, ratio_gout=ratio_global, padding=dilation,
            dilation=dilation, enable_lfu=enable_lfu, padding_mode=padding_mode,
        )
        self.conv1 = FFC_BN_ACT(channels, channels, **layer)
        self.conv2 = FFC_BN_ACT(channels, channels, **layer)

    def forward(self, x: FeaturePair) -> FeaturePair:
        """``(local, global)`` -> same shapes."""
        x_local, x_global = x
        out_local, out_global = self.conv2(self.conv1((x_local, x_global)))
        return _sum(x_local, out_local), _sum(x_global, out_global)


def concat_pair(x: FeaturePair) -> Tensor:
    """``(local, global)`` -> one tensor, channels ``[local, global]`` (LaMa's
    ``ConcatTupleLayer``)."""
    parts = [part for part in x if part is not None]
    if not parts:
        raise ValueError("both feature groups are empty")
    return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)


__all__ = [
    "FFC",
    "FFC_BN_ACT",
    "FFCResnetBlock",
    "FeaturePair",
    "FourierUnit",
    "SpectralTransform",
    "concat_pair",
    "split_channels",
]
