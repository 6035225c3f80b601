"""Partial convolution (Liu et al. 2018, "Image Inpainting for Irregular Holes Using Partial
Convolutions") with its mask-update rule.

For a window with input features ``X``, binary validity mask ``M`` (1 = valid) and weights
``W``::

    x' = W^T (X * M) * sum(1) / sum(M) + b    if sum(M) > 0
    x' = 0                                     otherwise
    m' = 1 if sum(M) > 0 else 0

``sum(1)`` counts every entry of the window (kernel area x channels) and ``sum(M)`` the
valid ones; zero padding counts as invalid, so the rescaling also corrects borders. The
window sums are a convolution of the per-cell count of valid channels with a fixed all-ones
kernel, computed without gradient and in float32 (exact integer counts even under autocast).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class PartialConv2d(nn.Conv2d):
    """A 2-D partial convolution: ``forward(features, mask) -> (output, updated_mask)``.

    Takes the arguments of :class:`torch.nn.Conv2d` (``groups`` must be 1 and padding
    zeros, as in the paper).

    Forward:
        features: float ``(N, C_in, h, w)``, or a sequence of parts ``(N, C_j, h, w)`` whose
            channel concatenation is the input (``sum C_j = C_in``; a U-Net skip connection).
        mask: values in {0, 1} (1 = valid): ``(N, 1, h, w)`` shared by all channels of its
            features, or ``(N, C_in, h, w)`` per channel; for parts, a sequence with one such
            mask per part (``(N, 1 or C_j, h, w)``). Parts with single-channel masks keep
            each part's own validity without expanding the mask to every channel.

        Returns ``output`` float ``(N, C_out, h', w')`` (0 where the window holds no valid
        entry) and ``updated_mask`` ``(N, 1, h', w')`` in {0, 1}, in the dtype of the
        (first) mask.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.groups != 1:
            raise ValueError("PartialConv2d supports groups=1 only")
        if self.padding_mode != "zeros" or isinstance(self.padding, str):
            raise ValueError("PartialConv2d needs explicit zero padding (invalid outside)")
        # Fixed window-summing kernel; not a parameter and not saved with the weights.
        self.register_buffer("window_ones", torch.ones(1, 1, *self.kernel_size), persistent=False)

    def mask_update(self, valid_entries: Tensor) -> tuple[Tensor, Tensor]:
        """Window statistics from ``valid_entries``, float32 ``(N, 1, h, w)``: the number of
        valid input channels at each cell (``C_in`` times the mask for a shared mask).

        Returns ``(scale, updated_mask)``, both float32 ``(N, 1, h', w')``: ``scale`` is
        ``sum(1) / sum(M)`` where ``sum(M) > 0`` and 0 elsewhere; ``updated_mask`` is
        ``sum(M) > 0``.
        """
        with torch.no_grad(), torch.autocast(valid_entries.device.type, enabled=False):
            valid_count = F.conv2d(
                valid_entries.to(torch.float32),
                self.window_ones.to(torch.float32),
                stride=self.stride,
                padding=self.padding,
                dilation=self.dilation,
            )
            window_size = float(self.window_ones.numel() * self.in_channels)
            updated_mask = (valid_count > 0.5).to(torch.float32)
            scale = window_size / valid_count.clamp(min=1.0) * updated_mask
        return scale, updated_mask

    def forward(  # type: ignore[override]
        self, features: Tensor | Sequence[Tensor], mask: Tensor | Sequence[Tensor]
    ) -> tuple[Tensor, Tensor]:
        parts = [features] if isinstance(features, Tensor) else list(features)
        masks = [mask] if isinstance(mask, Tensor) else list(mask)
        if len(parts) != len(masks) or sum(p.shape[1] for p in parts) != self.in_channels:
            raise ValueError(
                f"expected feature parts totalling {self.in_channels} channels with one mask "
                f"each, got {[tuple(p.shape) for p in parts]} and {len(masks)} masks"
            )
        masked_parts, valid_entries = [], None
        for part, part_mask in zip(parts, masks, strict=True):
            if (
                part_mask.ndim != 4
                or part_mask.shape[1] not in (1, part.shape[1])
                or part_mask.shape[0] != part.shape[0]
                or part_mask.shape[-2:] != part.shape[-2:]
            ):
                raise ValueError(
                    f"mask {tuple(part_mask.shape)} does not fit features {tuple(part.shape)}"
                )
            masked_parts.append(part * part_mask.to(part.dtype))
            with torch.no_grad():
                if part_mask.shape[1] == 1:
                    entries = part_mask.to(torch.float32) * part.shape[1]
                else:
                    entries = part_mask.sum(dim=1, keepdim=True, dtype=torch.float32)
                valid_entries = entries if valid_entries is None else valid_entries + entries
        scale, updated_mask = self.mask_update(valid_entries)
        masked = masked_parts[0] if len(masked_parts) == 1 else torch.cat(masked_parts, dim=1)
        output = F.conv2d(masked, self.weight, None, self.stride, self.padding, self.dilation)
        output = output * scale.to(output.dtype)
        if self.bias is not None:
            output = output + self.bias.view(1, -1, 1, 1) * updated_mask.to(output.dtype)
        return output, updated_mask.to(masks[0].dtype)
