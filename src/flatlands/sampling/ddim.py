"""The DDIM sampler (Song et al. 2021) with eta = 0: a deterministic map from x_T to x_0.

For consecutive times ``t > t'`` with signal fractions ``a``, ``a'``::

    x0_hat = (x_t - sqrt(1 - a) eps(x_t, t)) / sqrt(a)      (clipped to [-1, 1])
    eps'   = (x_t - sqrt(a) x0_hat) / sqrt(1 - a)            (the noise of the clipped x0_hat)
    x_t'   = sqrt(a') x0_hat + sqrt(1 - a') eps'

and after the last time ``a' = 1``: the result is x0_hat. A network trained on the
velocity ``v = sqrt(a) eps - sqrt(1 - a) x_0`` (Salimans & Ho 2022) instead of the noise is
sampled the same way through ``eps = sqrt(a) v + sqrt(1 - a) x_t``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from flatlands.sampling.clamping import EvidenceClamp

PREDICTIONS: tuple[str, ...] = ("epsilon", "v")
"""What a diffusion network predicts: the noise (the paper's) or the velocity."""


@torch.no_grad()
def ddim_sample(
    noise_prediction: Callable[[Tensor, Tensor], Tensor],
    noise: Tensor,
    alpha_bar: Tensor,
    timesteps: Tensor,
    clamp: EvidenceClamp | None = None,
    clip_denoised: bool = True,
    prediction: str = "epsilon",
) -> Tensor:
    """Run DDIM from ``x_T = noise``.

    Args:
        noise_prediction: ``eps(x_t, t)`` with ``t`` the normalised time ``t / T`` as float
            ``(B,)`` (the network's time input); returns ``x_t``'s shape.
        noise: x_T, float ``(B, C, h, w)``.
        alpha_bar: float ``(T,)``, the schedule's signal fractions.
        timesteps: int ``(S,)`` decreasing discrete times (:func:`ddim_timesteps`).
        clamp: per-step evidence clamping (applied to x_T and after every step).
        clip_denoised: clip ``x0_hat`` to the data range [-1, 1].
        prediction: what ``noise_prediction`` returns: ``"epsilon"`` (the noise, the
            paper's) or ``"v"`` (the velocity; converted to the noise at each step).

    Returns:
        x_0, float ``(B, C, h, w)``.
    """
    if prediction not in PREDICTIONS:
        raise ValueError(f"prediction must be one of {', '.join(PREDICTIONS)}, got "
                         f"{prediction!r}")
    total = alpha_bar.shape[0]
    alpha_bar = alpha_bar.to(device=noise.device, dtype=torch.float64)
    # the update runs in float64: near t = T - 1, sqrt(a) ~ 3e-3 amplifies rounding 300-fold
    signal = noise.double()
    if clamp is not None:
        signal = clamp.diffusion(signal, alpha_bar[timesteps[0]])
    batch = signal.shape[0]
    steps = [int(step) for step in timesteps]
    one = torch.ones((), dtype=torch.float64, device=noise.device)
    for index, step in enumerate(steps):
        current = alpha_bar[step]
        following = alpha_bar[steps[index + 1]] if index + 1 < len(steps) else one
        time = torch.full((batch,), step / total, dtype=torch.float32, device=noise.device)
        epsilon = noise_prediction(signal.float(), time).double()
        if prediction == "v":
            epsilon = current.sqrt() * epsilon + (1 - current).sqrt() * signal
        denoised = (signal - (1 - current).sqrt() * epsilon) / current.sqrt()
        if clip_denoised:
            denoised = denoised.clamp(-1.0, 1.0)
            # the noise consistent with the clipped x0 (as in Nichol & Dhariwal's DDIM): the
            # raw eps would re-inject the error that clipping removed
            epsilon = (signal - current.sqrt() * denoised) / (1 - current).sqrt()
        signal = following.sqrt() * denoised + (1 - following).sqrt() * epsilon
        if clamp is not None:
            signal = clamp.diffusion(signal, following)
    return signal.float()
