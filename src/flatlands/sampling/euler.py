"""Euler's first-order ODE solver for dx/dt = v(x, t), t from 0 to 1.

With ``N`` steps of size ``h = 1 / N``: ``x <- x + h v(x, t)``; one velocity evaluation per
step (NFE = N), the cheapest few-step rule (one step is the straight-line jump of rectified
flow). With evidence clamping the observed cells are reset to the path value at ``t + h``
after every step.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from flatlands.sampling.clamping import EvidenceClamp


@torch.no_grad()
def euler_solve(
    velocity: Callable[[Tensor, Tensor], Tensor],
    start: Tensor,
    steps: int,
    clamp: EvidenceClamp | None = None,
) -> Tensor:
    """Integrate from ``x(0) = start`` to t = 1.

    Args:
        velocity: ``v(x, t)`` with ``t`` float ``(B,)``; returns ``x``'s shape.
        start: x(0), float ``(B, C, h, w)`` (the Gaussian noise x_0).
        steps: N >= 1 Euler steps.
        clamp: per-step evidence clamping.

    Returns:
        x(1), float ``(B, C, h, w)``.
    """
    if steps < 1:
        raise ValueError(f"Euler steps must be >= 1, got {steps}")
    signal = start.float()
    batch = signal.shape[0]
    if clamp is not None:
        signal = clamp.flow(signal, 0.0)
    times = torch.linspace(0.0, 1.0, steps + 1, dtype=torch.float64)
    for index in range(steps):
        now, after = float(times[index]), float(times[index + 1])
        drift = velocity(signal, torch.full((batch,), now, device=signal.device)).float()
        signal = signal + (after - now) * drift
        if clamp is not None:
            signal = clamp.flow(signal, after)
    return signal
