"""The time grid the flow solvers step along: ``N`` even steps over a span of the path."""

from __future__ import annotations

import itertools

import torch


def step_times(steps: int, span: tuple[float, float], solver: str) -> list[tuple[float, float]]:
    """The ``(t, t + h)`` pairs of ``steps`` even steps over ``span = (t0, t1)``.

    Raises:
        ValueError: ``steps < 1`` (naming ``solver``), or not ``0 <= t0 < t1 <= 1``.
    """
    if steps < 1:
        raise ValueError(f"{solver} steps must be >= 1, got {steps}")
    begin, end = float(span[0]), float(span[1])
    if not 0.0 <= begin < end <= 1.0:
        raise ValueError(f"span must satisfy 0 <= t0 < t1 <= 1, got {span}")
    times = torch.linspace(begin, end, steps + 1, dtype=torch.float64).tolist()
    return list(itertools.pairwise(times))


__all__ = ["step_times"]
