"""Per-step evidence clamping (projected diffusion; Christopher et al. 2024).

After every sampler step (every solver stage for Heun) the observed cells of the current
state are replaced by the evidence brought to the current noise level along the sample's own
initial noise: ``sqrt(a) e + sqrt(1 - a) z`` for diffusion at signal fraction ``a``,
``(1 - t) z + t e`` on the flow-matching path. At the end (a = 1, t = 1) the observed cells
equal the evidence exactly.
"""

from __future__ import annotations

import torch
from torch import Tensor


class EvidenceClamp:
    """The evidence of a batch of samples and their initial noise.

    Args:
        evidence: the evidence signal (2 F_obs - 1), float ``(B, 1, h, w)``.
        observed: bool ``(B, 1, h, w)``, True on observed cells (not U).
        noise: the samples' initial noise ``z`` (x_T for DDIM, x_0 for flow matching),
            float ``(B, 1, h, w)``.
    """

    def __init__(self, evidence: Tensor, observed: Tensor, noise: Tensor) -> None:
        if not evidence.shape == observed.shape == noise.shape:
            raise ValueError(f"evidence {tuple(evidence.shape)}, observed "
                             f"{tuple(observed.shape)} and noise {tuple(noise.shape)} differ")
        self.evidence, self.observed, self.noise = evidence, observed.bool(), noise

    def diffusion(self, signal: Tensor, alpha_bar: Tensor | float) -> Tensor:
        """Observed cells of ``signal`` set to ``sqrt(a) e + sqrt(1 - a) z``; ``a`` a scalar
        or ``(B,)``."""
        alpha_bar = torch.as_tensor(alpha_bar, dtype=signal.dtype, device=signal.device)
        alpha_bar = alpha_bar.reshape(-1, *([1] * (signal.ndim - 1)))
        noised = (alpha_bar.sqrt() * self.evidence.to(signal.dtype)
                  + (1 - alpha_bar).sqrt() * self.noise.to(signal.dtype))
        return torch.where(self.observed, noised, signal)

    def flow(self, signal: Tensor, time: Tensor | float) -> Tensor:
        """Observed cells of ``signal`` set to ``(1 - t) z + t e``; ``t`` a scalar or ``(B,)``."""
        time = torch.as_tensor(time, dtype=signal.dtype, device=signal.device)
        time = time.reshape(-1, *([1] * (signal.ndim - 1)))
        return torch.where(self.observed, (1 - time) * self.noise + time * self.evidence, signal)
