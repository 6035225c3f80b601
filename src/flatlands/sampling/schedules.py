"""The DDPM cosine noise schedule (Nichol & Dhariwal 2021) and DDIM's time steps.

Discrete times ``t = 0 .. T - 1``; ``alpha_bar[t]`` is the signal fraction of
``x_t = sqrt(alpha_bar[t]) x_0 + sqrt(1 - alpha_bar[t]) eps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

MAX_BETA = 0.999
"""Betas are clipped here so the last steps do not divide by ~0 (Nichol & Dhariwal)."""


@dataclass(frozen=True)
class CosineSchedule:
    """``alpha_bar(t) = f(t) / f(0)``, ``f(t) = cos^2(pi/2 (t/T + s) / (1 + s))``, with
    ``beta_t = 1 - alpha_bar(t) / alpha_bar(t - 1)`` clipped at :data:`MAX_BETA`.

    Attributes:
        steps: T (1000 in the paper).
        offset: s (0.008), keeps beta_0 from being vanishingly small.
    """

    steps: int = 1000
    offset: float = 0.008

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"steps (T) must be >= 1, got {self.steps}")

    def alpha_bar(self) -> Tensor:
        """float64 ``(T,)``: ``alpha_bar[t]`` for ``t = 0 .. T - 1`` (decreasing, in (0, 1))."""
        def f(t: Tensor) -> Tensor:
            return torch.cos((t / self.steps + self.offset) / (1 + self.offset) * math.pi / 2) ** 2

        grid = torch.arange(self.steps + 1, dtype=torch.float64)
        raw = f(grid) / f(torch.zeros((), dtype=torch.float64))
        betas = (1 - raw[1:] / raw[:-1]).clamp(max=MAX_BETA)
        return torch.cumprod(1 - betas, dim=0)


def ddim_timesteps(total: int, steps: int) -> Tensor:
    """``steps`` DDIM times from ``T - 1`` down to 0, evenly spaced (int64 ``(steps,)``).

    The first is always ``T - 1`` (where the cosine schedule leaves almost no signal, so
    pure noise is the right start) and the last 0.
    """
    if not 1 <= steps <= total:
        raise ValueError(f"DDIM steps must be in 1..{total}, got {steps}")
    if steps == 1:
        return torch.tensor([total - 1], dtype=torch.int64)
    return torch.linspace(total - 1, 0, steps, dtype=torch.float64).round().to(torch.int64)
