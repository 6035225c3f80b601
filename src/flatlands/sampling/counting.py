"""Counting network function evaluations (NFE) of a sampler."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torch import Tensor


class CountedFunction:
    """Wraps ``function`` and counts its calls.

    Attributes:
        calls: how many times the wrapped function was called (one batched call counts once,
            whatever its batch: that is the solver's NFE per sample).
        rows: the batch rows evaluated, summed over calls (the network's per-row work).
    """

    def __init__(self, function: Callable[..., Tensor]) -> None:
        self.function = function
        self.calls = 0
        self.rows = 0

    def __call__(self, signal: Tensor, *args: Any, **kwargs: Any) -> Tensor:
        self.calls += 1
        self.rows += int(signal.shape[0])
        return self.function(signal, *args, **kwargs)
