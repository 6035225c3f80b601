"""The signal the samplers move: a floor map in {0, 1} as x = 2 F - 1 in {-1, 1}.

Centring the two classes on 0 gives them the scale of the unit Gaussian noise (the usual
pixel-space diffusion convention); the sign of x is the floor decision, so the threshold
0.5 on the floor probability (x + 1) / 2 is the threshold 0 on x.
"""

from __future__ import annotations

from torch import Tensor


def to_signal(floor: Tensor) -> Tensor:
    """Floor map (bool or float in {0, 1}, any shape) -> float32 signal ``2 F - 1``."""
    return floor.float() * 2.0 - 1.0


def floor_probability(signal: Tensor) -> Tensor:
    """Signal -> floor probability ``clip((x + 1) / 2, 0, 1)``, float32, same shape."""
    return ((signal.float() + 1.0) * 0.5).clamp(0.0, 1.0)
