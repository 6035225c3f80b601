"""Classifier-free guidance (Ho & Salimans 2021) in one batched forward.

``out = (1 + s) f(x, t, c) - s f(x, t, null)``: the conditional and the unconditional pass
run as one network call on the doubled batch; with ``s = 0`` only the conditional pass runs.
The null condition is the zeroed conditioning, as in training's condition dropout.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

ConditionalFunction = Callable[[Tensor, Tensor, Tensor], Tensor]
"""``f(x, t, c)``: signal ``(B, C, h, w)``, time ``(B,)``, condition ``(B, C', h, w)``."""


def null_condition(condition: Tensor) -> Tensor:
    """The null condition: zeros of the condition's shape."""
    return torch.zeros_like(condition)


def classifier_free_guidance(
    function: ConditionalFunction, scale: float,
) -> ConditionalFunction:
    """Guide ``function`` with scale ``s = scale`` (>= 0).

    Returns:
        ``g(x, t, c) = (1 + s) f(x, t, c) - s f(x, t, 0)``, evaluated by one call of
        ``function`` on the batch ``[x; x]``, ``[t; t]``, ``[c; 0]`` (one call on ``x`` alone
        when ``s = 0``).
    """
    if scale < 0:
        raise ValueError(f"guidance scale must be >= 0, got {scale}")

    def guided(signal: Tensor, time: Tensor, condition: Tensor) -> Tensor:
        if scale == 0:
            return function(signal, time, condition)
        both = function(torch.cat([signal, signal]), torch.cat([time, time]),
                        torch.cat([condition, null_condition(condition)]))
        conditional, unconditional = both.chunk(2)
        return (1 + scale) * conditional - scale * unconditional

    return guided
