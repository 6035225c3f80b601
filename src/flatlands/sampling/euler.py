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
from flatlands.sampling.grid import step_times


@torch.no_grad()
def euler_solve(
    velocity: Callable[[Tensor, Tensor], Tensor],
    start: Tensor,
    steps: int,
    clamp: EvidenceClamp | None = None,
    span: tuple[float, float] = (0.0, 1.0),
) -> Tensor:
    """Integrate from ``x(t0) = start`` to ``t1``, ``(t0, t1) = span`` (the whole path, 0 to 1,
    by default; a part of it is what a distilled sampler's teacher runs per student step).

    Args:
        velocity: ``v(x, t)`` with ``t`` float ``(B,)``; returns ``x``'s shape.
        start: x(0), float ``(B, C, h, w)`` (the Gaussian noise x_0).
        steps: N >= 1 Euler steps.
        clamp: per-step evidence clamping.
        span: ``(t0, t1)``, 0 <= t0 < t1 <= 1; the N steps divide it evenly.

    Returns:
        x(t1), float ``(B, C, h, w)``.
    """
    pairs = step_times(steps, span, "Euler")
    signal = start.float()
    batch = signal.shape[0]
    if clamp is not None:
        signal = clamp.flow(signal, pairs[0][0])
    for now, after in pairs:
        drift = velocity(signal, torch.full((batch,), now, device=signal.device)).float()
        signal = signal + (after - now) * drift
        if clamp is not None:
            signal = clamp.flow(signal, after)
    return signal
