"""A network's evidence: the canonical 256 x 256 maps pooled to a model's working resolution
(torch), and the input channels ``[F_obs, U]`` (:func:`model_input`).

The same :func:`pool_evidence` makes the network inputs in training and at inference, so a
model never sees evidence pooled differently at test time:

    U_r     = area_pool(U) >= 0.5
    F_obs_r = (area_pool(F_obs) >= 0.5) & ~U_r

Targets (:func:`pool_targets`) follow SPEC §2's order: floor and validity are area-pooled and
binarised at >= 0.5, floor_r &= valid_r, and eval_mask_r = U_r & valid_r. So F_obs_r & U_r
is empty and the loss region is exactly the pooled unobserved valid cells.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _area_pool_binary(maps: Tensor, factor: int) -> Tensor:
    """Area-pool ``(N, 1, H, W)`` or ``(N, H, W)`` binary maps by ``factor``; bool, True where
    the block mean is >= 0.5. Shape is kept apart from the last two axes divided by ``factor``.

    Values are read as binary first (floor where >= 0.5); the block counts are exact integer
    sums, compared as 2 * count >= factor^2 (no rounded mean).
    """
    if factor < 1:
        raise ValueError(f"pool factor must be >= 1, got {factor}")
    if maps.ndim not in (3, 4) or (maps.ndim == 4 and maps.shape[1] != 1):
        raise ValueError(f"maps must be (N, 1, H, W) or (N, H, W), got {tuple(maps.shape)}")
    height, width = maps.shape[-2:]
    if height % factor or width % factor:
        raise ValueError(f"maps of size {height} x {width} are not divisible by factor {factor}")
    binary = maps if maps.dtype == torch.bool else maps >= 0.5
    if factor == 1:
        return binary.clone() if binary is maps else binary
    lead = binary.shape[:-2]
    # two integer reductions (along columns, then rows) beat avg_pool2d on floats by ~5x
    counts = binary.to(torch.uint8).reshape(*lead, height, width // factor, factor)
    counts = counts.sum(-1, dtype=torch.int16)
    counts = counts.reshape(*lead, height // factor, factor, width // factor)
    counts = counts.sum(-2, dtype=torch.int32)
    return 2 * counts >= factor * factor


def pool_evidence(observed_floor: Tensor, unobserved: Tensor, factor: int) -> tuple[Tensor, Tensor]:
    """Pooled evidence ``(F_obs_r, U_r)``.

    Args:
        observed_floor: F_obs, bool or float in {0, 1}, ``(N, 1, H, W)`` or ``(N, H, W)``.
        unobserved: U, same shape.
        factor: integer pooling factor dividing H and W (1 keeps the resolution).

    Returns:
        bool ``(F_obs_r, U_r)`` of shape ``(N, 1, H / factor, W / factor)`` (or 3-d like the
        input), with F_obs_r & U_r empty.
    """
    if observed_floor.shape != unobserved.shape:
        raise ValueError(
            f"evidence shapes differ: {tuple(observed_floor.shape)} vs {tuple(unobserved.shape)}"
        )
    unobserved_r = _area_pool_binary(unobserved, factor)
    observed_floor_r = _area_pool_binary(observed_floor, factor) & ~unobserved_r
    return observed_floor_r, unobserved_r


def pool_targets(
    floor: Tensor, valid: Tensor, unobserved: Tensor, factor: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Pooled targets ``(floor_r, valid_r, eval_mask_r)``.

    Args:
        floor: F*, bool or float in {0, 1}, ``(N, 1, H, W)`` or ``(N, H, W)``.
        valid: V, same shape.
        unobserved: U, same shape.
        factor: integer pooling factor dividing H and W.

    Returns:
        bool ``floor_r`` (within ``valid_r``), ``valid_r`` and ``eval_mask_r = U_r & valid_r``,
        each ``(N, 1, H / factor, W / factor)`` (or 3-d like the input).
    """
    if not floor.shape == valid.shape == unobserved.shape:
        raise ValueError(
            f"map shapes differ: {tuple(floor.shape)}, {tuple(valid.shape)}, "
            f"{tuple(unobserved.shape)}"
        )
    valid_r = _area_pool_binary(valid, factor)
    floor_r = _area_pool_binary(floor, factor) & valid_r
    eval_mask_r = _area_pool_binary(unobserved, factor) & valid_r
    return floor_r, valid_r, eval_mask_r


def model_input(observed_floor: Tensor, unobserved: Tensor) -> Tensor:
    """The network input: channels ``[F_obs, U]``.

    Args:
        observed_floor, unobserved: ``(N, 1, h, w)`` or ``(N, h, w)``, bool or float in {0, 1}.

    Returns:
        float32 ``(N, 2, h, w)``.
    """
    if observed_floor.shape != unobserved.shape:
        raise ValueError(
            f"evidence shapes differ: {tuple(observed_floor.shape)} vs {tuple(unobserved.shape)}"
        )
    if observed_floor.ndim == 3:
        observed_floor, unobserved = observed_floor[:, None], unobserved[:, None]
    if observed_floor.ndim != 4 or observed_floor.shape[1] != 1:
        raise ValueError(f"evidence must be (N, 1, h, w) or (N, h, w), got {observed_floor.shape}")
    return torch.cat([observed_floor.float(), unobserved.float()], dim=1)
