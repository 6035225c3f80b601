"""The stochastic posterior samplers behind the method interface: ``diffusion``,
``flow_matching``, ``fm_xattn`` and our ``fm_residual`` and ``fm_residual_distilled``.

Each loads a training run (``best/``, else ``last/``) of its family
(:mod:`flatlands.inference.generative`), pools the canonical evidence to the
model's resolution, and draws K samples per observation from Gaussian noise seeded by the
observation's seed: sample ``k`` of an observation starts from the ``k``-th
``(1, r, r)`` draw of ``torch.Generator().manual_seed(seed)``, so samples do not depend on
the batch, the device or the order. The K samples of a chunk of observations and the
guided/null passes run as one batched network forward per solver stage; ``sequential=True``
runs one sample and one pass at a time instead (the reference the benchmark compares with;
same samples).

The result is the floor probability ``clip((x + 1) / 2, 0, 1)`` of each final signal
``(N, K, r, r)``; the base class upsamples it, thresholds it at 0.5 and clamps it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor

from flatlands.inference.evidence import pool_evidence
from flatlands.inference.generative import SamplerFamily
from flatlands.inference.model_folder import LoadedModel
from flatlands.methods.learned import LearnedMethod
from flatlands.methods.registry import register_method
from flatlands.sampling import CountedFunction, floor_probability


def sample_noise(seeds: np.ndarray, samples: int, resolution: int) -> Tensor:
    """The initial noise of every sample: float32 ``(N, K, 1, r, r)``, row ``i`` drawn from
    ``torch.Generator().manual_seed(seeds[i])`` (on the CPU, so any device gets the same)."""
    noise = torch.empty((len(seeds), samples, 1, resolution, resolution), dtype=torch.float32)
    for index, seed in enumerate(seeds):
        generator = torch.Generator().manual_seed(int(seed))
        noise[index] = torch.randn((samples, 1, resolution, resolution), generator=generator)
    return noise


@dataclass
class SamplingStats:
    """Work of the last :meth:`SamplerMethod.predict` call.

    Attributes:
        solver_evaluations: solver function evaluations per sample (NFE: DDIM 1 per step,
            Heun 2 per step).
        network_rows: network evaluations per sample (NFE x 2 with guidance: the
            conditional and the null pass).
        forward_calls: network forward calls made (batched: one per solver stage per chunk).
        samples: samples drawn.
    """

    solver_evaluations: int = 0
    network_rows: int = 0
    forward_calls: int = 0
    samples: int = 0


class SamplerMethod(LearnedMethod):
    """A trained sampler of one family (subclasses set :attr:`name`).

    Args:
        model: the loaded model (its family must be :attr:`name`).
        batch_size: observations per chunk; a chunk runs ``batch_size * K`` samples at once
            (x 2 with guidance).
        device: where the network runs.
        steps: sampler steps (default: the method's paper value, 50 or 25).
        guidance: classifier-free guidance scale s (default 2.0).
        temperature: factor tau on the initial noise (default 1: the learned posterior;
            tau < 1 draws samples nearer the mode, tau = 0 one deterministic sample).
        sequential: one sample and one pass per forward (slow reference).
        runtime: ``"torch"`` or ``"onnx"`` (see :class:`LearnedMethod`).
        solver: the ODE solver of the flow families, ``heun`` (the paper's) or ``euler``
            (one evaluation per step); diffusion has ``ddim`` only.
    """

    stochastic: ClassVar[bool] = True
    sampler_options: ClassVar[tuple[str, ...]] = ("steps", "guidance", "temperature",
                                                  "solver")

    def __init__(
        self, model: LoadedModel, batch_size: int = 16,
        device: str | torch.device | None = None, steps: int | None = None,
        guidance: float | None = None, sequential: bool = False,
        temperature: float | None = None, runtime: str = "torch",
        solver: str | None = None,
    ) -> None:
        super().__init__(model, batch_size=batch_size, device=device, runtime=runtime)
        family = model.family
        if not isinstance(family, SamplerFamily):
            raise TypeError(f"{model.folder}: {family.name!r} is not a sampler")
        self.family: SamplerFamily = family
        self.steps = family.default_steps if steps is None else int(steps)
        self.guidance = family.default_guidance if guidance is None else float(guidance)
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.guidance < 0:
            raise ValueError(f"guidance must be >= 0, got {self.guidance}")
        self.temperature = 1.0 if temperature is None else float(temperature)
        if not 0 <= self.temperature < float("inf"):
            raise ValueError(f"temperature must be a finite value >= 0, got {self.temperature}")
        self.solver = family.solver_or_default(solver)
        self.sequential = sequential
        self.stats = SamplingStats()

    def settings(self) -> dict[str, Any]:
        """The sampler settings that determine the samples, and the NFE they cost (the
        temperature only when it is not 1, the solver only when it is not the paper's, so
        earlier run files still match)."""
        settings: dict[str, Any] = {"steps": self.steps, "guidance": self.guidance,
                                    "nfe": self.nfe}
        if self.temperature != 1.0:
            settings["temperature"] = self.temperature
        if self.solver != self.family.default_solver:
            settings["solver"] = self.solver
        return {**settings, **super().settings()}

    @property
    def nfe(self) -> int:
        """Solver function evaluations per sample (DDIM and Euler: steps; Heun: 2 x steps);
        each is one batched forward (two network passes per sample with guidance)."""
        return self.family.evaluations(self.steps, self.solver)

    def settings_label(self) -> str:
        """``" [euler, steps 10, s 1.0]"`` for the settings that differ from the paper's."""
        changed = []
        if self.solver != self.family.default_solver:
            changed.append(self.solver)
        if self.steps != self.family.default_steps:
            changed.append(f"steps {self.steps}")
        if self.guidance != self.family.default_guidance:
            changed.append(f"s {self.guidance:g}")
        if self.temperature != 1.0:
            changed.append(f"T {self.temperature:g}")
        return f" [{', '.join(changed)}]" if changed else ""

    def sample_signal(self, observed_floor: Tensor, unobserved: Tensor, noise: Tensor) -> Tensor:
        """Final signals of a batch of sample rows (all float ``(B, 1, r, r)`` on the device).

        Batched: one call of the family's sampler over all rows. Sequential: each row
        alone, the guided and null passes as separate forwards.
        """
        generator = CountedFunction(self.network)
        if not self.sequential:
            rows = [self.family.sample(generator, observed_floor, unobserved, noise,
                                       self.steps, self.guidance, solver=self.solver)]
        else:
            rows = [self.family.sample(generator, observed_floor[i:i + 1],
                                       unobserved[i:i + 1], noise[i:i + 1], self.steps,
                                       self.guidance, batched=False, solver=self.solver)
                    for i in range(noise.shape[0])]
        per_sample_rows = generator.rows // max(noise.shape[0], 1)
        self.stats.network_rows = per_sample_rows
        self.stats.solver_evaluations = per_sample_rows // (2 if self.guidance else 1)
        self.stats.forward_calls += generator.calls
        self.stats.samples += noise.shape[0]
        return torch.cat(rows)

    @torch.no_grad()
    def predict(
        self, observed_floor: np.ndarray, unobserved: np.ndarray, samples: int,
        seeds: np.ndarray,
    ) -> np.ndarray:
        """K floor probabilities per observation at the model resolution.

        Args:
            observed_floor, unobserved: bool ``(N, H, W)``, ``H`` a multiple of r.
            samples: K.
            seeds: int64 ``(N,)``; observation ``i``'s noise comes from ``seeds[i]``.

        Returns:
            float32 ``(N, K, r, r)`` in [0, 1].
        """
        resolution = self.resolution
        height, width = observed_floor.shape[-2:]
        if height != width or height % resolution:
            raise ValueError(f"evidence of {height} x {width} does not pool to the model's "
                             f"{resolution} x {resolution}")
        factor = height // resolution
        self.stats = SamplingStats()
        outputs: list[np.ndarray] = []
        for start in range(0, observed_floor.shape[0], self.batch_size):
            chunk = slice(start, start + self.batch_size)
            observed_r, unobserved_r = pool_evidence(
                torch.from_numpy(np.ascontiguousarray(observed_floor[chunk]))[:, None],
                torch.from_numpy(np.ascontiguousarray(unobserved[chunk]))[:, None], factor)
            count = observed_r.shape[0]
            noise = sample_noise(seeds[chunk], samples, resolution).flatten(0, 1)
            if self.temperature != 1.0:
                noise = noise * self.temperature

            def rows(maps: Tensor) -> Tensor:  # (n, 1, r, r) -> (n K, 1, r, r)
                return maps.float().repeat_interleave(samples, dim=0).to(self.device)

            signal = self.sample_signal(rows(observed_r), rows(unobserved_r),
                                        noise.to(self.device))
            probability = floor_probability(signal).reshape(count, samples, resolution,
                                                            resolution)
            outputs.append(probability.cpu().numpy())
        if not outputs:
            return np.zeros((0, samples, resolution, resolution), dtype=np.float32)
        return np.concatenate(outputs).astype(np.float32, copy=False)


@register_method
class DiffusionMethod(SamplerMethod):
    """Pixel-space DDPM (cosine, T = 1000): DDIM 50 steps, CFG s = 2, per-step clamping."""

    name = "diffusion"


@register_method
class FlowMatchingMethod(SamplerMethod):
    """Flow Matching (OT path): Heun 50 steps, CFG s = 2, per-stage clamping."""

    name = "flow_matching"


@register_method
class FMXAttnMethod(SamplerMethod):
    """Flow Matching with a condition encoder and cross-attention: Heun 25 steps, s = 2."""

    name = "fm_xattn"


@register_method
class ResidualFMMethod(SamplerMethod):
    """Ours: flow matching of the residual around a frozen U-Net's mean
    (:mod:`flatlands.inference.residual`): Heun 5 steps, unguided."""

    name = "fm_residual"


@register_method
class DistilledResidualFMMethod(SamplerMethod):
    """Ours: ``fm_residual`` distilled into 2 Euler steps
    (:mod:`flatlands.inference.distilled`), unguided."""

    name = "fm_residual_distilled"
