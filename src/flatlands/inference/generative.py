"""The samplers' inference: ``diffusion``, ``flow_matching`` and ``fm_xattn``.

A sampler draws one floor signal per row of Gaussian noise by integrating its learned path
with the solver of its family (DDIM for diffusion, Heun for flow matching), the network
guided by classifier-free guidance ``(1 + s) f(c) - s f(null)`` (s = 2) and the observed
cells clamped to the evidence after every step or solver stage
(:mod:`flatlands.sampling.clamping`); the composition is :meth:`SamplerFamily.sample`.
The training recipes (paths, losses, weight averaging) are in
:mod:`flatlands.training.objectives.generative`.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor, nn

from flatlands.inference.evidence import model_input
from flatlands.inference.family import ModelFamily, register_family
from flatlands.networks.denoiser import DenoiserUNet, DenoiserUNetConfig
from flatlands.sampling import (
    CosineSchedule,
    EvidenceClamp,
    classifier_free_guidance,
    ddim_sample,
    ddim_timesteps,
    floor_probability,
    heun_solve,
    to_signal,
)

VALIDATION_NOISE_SEED = 0
"""Validation draws its single sample from this fixed noise, so scores compare across steps."""


EMA_DECAY = 0.999
"""Decay of the weights' exponential moving average in the presets."""


@dataclass(frozen=True)
class FlowMatchingConfig(DenoiserUNetConfig):
    """The network config plus the recipe's ``condition_dropout`` (p of a zeroed condition)
    and ``ema_decay``: > 0 keeps an exponential moving average of the weights, which is the
    network that validates, is saved as ``generator`` and samples (0 = none; the presets use
    :data:`EMA_DECAY`)."""

    condition_dropout: float = 0.1
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.condition_dropout < 1.0:
            raise ValueError(f"condition_dropout must be in [0, 1), got {self.condition_dropout}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")

    @classmethod
    def paper(cls, **overrides):
        return super().paper(**{"ema_decay": EMA_DECAY, **overrides})

    @classmethod
    def cpu(cls, **overrides):
        return super().cpu(**{"ema_decay": EMA_DECAY, **overrides})


@dataclass(frozen=True)
class DiffusionConfig(FlowMatchingConfig):
    """Adds the DDPM schedule: ``timesteps`` T and the cosine ``schedule_offset`` s."""

    timesteps: int = 1000
    schedule_offset: float = 0.008

    @property
    def schedule(self) -> CosineSchedule:
        return CosineSchedule(self.timesteps, self.schedule_offset)


@dataclass(frozen=True)
class FMXAttnConfig(FlowMatchingConfig):
    """Flow Matching with the condition encoder and cross-attention on by default
    (``cross_attention=False`` is the ablation that keeps the encoder)."""

    condition_encoder: bool = True
    cross_attention: bool = True


SignalFunction = Callable[[Tensor, Tensor], Tensor]
"""``f(x, t)``: the (guided) network at a fixed condition; ``t`` float ``(B,)`` in [0, 1]."""


class SamplerFamily(ModelFamily):
    """What every sampler shares; subclasses give the solver.

    Class attributes:
        default_steps: sampler steps at the paper's setting.
        default_guidance: classifier-free guidance scale s (2.0).
        validation_steps: sampler steps of the single-sample validation prediction.
        evaluations_per_step: solver function evaluations per step (NFE = this x steps).
    """

    config_class: ClassVar[type] = FlowMatchingConfig
    default_steps: ClassVar[int] = 50
    default_guidance: ClassVar[float] = 2.0
    validation_steps: ClassVar[int] = 10
    evaluations_per_step: ClassVar[int] = 1
    """Solver function evaluations per step (DDIM 1, Heun 2)."""

    @abstractmethod
    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        """Integrate the learned path from ``noise`` to a floor signal ``(B, 1, r, r)``."""

    def steps_or_default(self, steps: int | None) -> int:
        return self.default_steps if steps is None else int(steps)

    @torch.no_grad()
    def sample(
        self,
        generator: nn.Module | Callable[[Tensor, Tensor, Tensor], Tensor],
        observed_floor: Tensor,
        unobserved: Tensor,
        noise: Tensor,
        steps: int | None = None,
        guidance: float | None = None,
        clamp: bool = True,
        batched: bool = True,
    ) -> Tensor:
        """Draw one sample per row of ``noise``.

        Args:
            generator: the network ``(x_t, t, c) -> (B, 1, r, r)``.
            observed_floor, unobserved: float ``(B, 1, r, r)`` evidence in {0, 1} (one row per
                sample: repeat an observation's evidence K times for K samples).
            noise: the initial Gaussian noise, float ``(B, 1, r, r)``.
            steps: sampler steps (default :attr:`default_steps`).
            guidance: guidance scale s (default :attr:`default_guidance`).
            clamp: per-step evidence clamping.
            batched: True runs the conditional and null passes in one forward; False runs
                them as two (the sequential reference; same result).

        Returns:
            the final floor signal, float ``(B, 1, r, r)`` (sign = floor decision).
        """
        scale = self.default_guidance if guidance is None else float(guidance)
        condition = model_input(observed_floor, unobserved)

        if batched:
            guided = classifier_free_guidance(generator, scale)
        else:
            def guided(signal: Tensor, time: Tensor, cond: Tensor) -> Tensor:
                conditional = generator(signal, time, cond)
                if scale == 0:
                    return conditional
                unconditional = generator(signal, time, torch.zeros_like(cond))
                return (1 + scale) * conditional - scale * unconditional

        def function(signal: Tensor, time: Tensor) -> Tensor:
            return guided(signal, time, condition)

        evidence_clamp = EvidenceClamp(to_signal(observed_floor), unobserved < 0.5,
                                       noise) if clamp else None
        return self.solve(function, noise.float(), self.steps_or_default(steps), evidence_clamp)

    def predict(self, generator: nn.Module, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """One sample's floor probability from fixed noise with :attr:`validation_steps`
        (the validation rule), float32 ``(N, 1, h, w)``."""
        cpu = torch.Generator().manual_seed(VALIDATION_NOISE_SEED)
        noise = torch.randn(observed_floor.shape, generator=cpu).to(observed_floor.device)
        signal = self.sample(generator, observed_floor, unobserved, noise,
                             steps=self.validation_steps)
        return floor_probability(signal)

    def build_modules(self) -> dict[str, nn.Module]:
        """``generator``: the network that samples (with EMA, the average's weights)."""
        return {"generator": DenoiserUNet(self.model_config)}


class HeunSamplerFamily(SamplerFamily):
    """Flow matching's sampler: Heun from t = 0 to 1 on the learned velocity."""

    evaluations_per_step: ClassVar[int] = 2

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        return heun_solve(function, noise, steps, clamp)


@register_family
class FlowMatchingFamily(HeunSamplerFamily):
    """Flow Matching: concatenated condition, Heun 50 steps, s = 2."""

    name: ClassVar[str] = "flow_matching"
    config_class: ClassVar[type] = FlowMatchingConfig
    default_steps: ClassVar[int] = 50


@register_family
class FMXAttnFamily(HeunSamplerFamily):
    """FM+XAttn: Flow Matching + condition encoder + cross-attention, Heun 25 steps."""

    name: ClassVar[str] = "fm_xattn"
    config_class: ClassVar[type] = FMXAttnConfig
    default_steps: ClassVar[int] = 25
    validation_steps: ClassVar[int] = 5


@register_family
class DiffusionFamily(SamplerFamily):
    """DDPM (cosine, T = 1000) on the noise; DDIM 50 steps, s = 2."""

    name: ClassVar[str] = "diffusion"
    config_class: ClassVar[type] = DiffusionConfig
    default_steps: ClassVar[int] = 50

    def __init__(self, model_config: DiffusionConfig) -> None:
        super().__init__(model_config)
        self.alpha_bar = model_config.schedule.alpha_bar()

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        timesteps = ddim_timesteps(self.model_config.timesteps, steps)
        return ddim_sample(function, noise, self.alpha_bar, timesteps, clamp)
