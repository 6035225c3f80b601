"""The stochastic posterior samplers: ``diffusion``, ``flow_matching`` and ``fm_xattn``.

One family in one file (torchcfm style): the variants differ only in the probability path
(how a training pair is drawn) and the solver that integrates it back.

- **Diffusion**: pixel-space DDPM, cosine schedule, T = 1000; the network predicts the noise
  of ``x_t = sqrt(a_t) x_1 + sqrt(1 - a_t) eps``; sampling by DDIM (50 steps).
- **Flow Matching**: ``x_t = (1 - t) x_0 + t x_1`` with ``x_0 ~ N(0, I)``; the network
  predicts the velocity ``x_1 - x_0``; sampling by Heun from t = 0 to 1 (50 steps).
- **FM+XAttn**: Flow Matching with the condition encoder and cross-attention at the 1/4 and
  1/8 levels (:class:`~flatlands.networks.denoiser.DenoiserUNet`); Heun, 25 steps.

``x_1`` is the floor F* as the signal ``2 F* - 1`` (:mod:`flatlands.sampling.signal`). The
loss is the masked MSE on M_eval (per-observation mean, then batch mean). The condition
``c = [F_obs, U]`` is zeroed for each observation with probability ``condition_dropout``
(0.1), which trains the unconditional model of classifier-free guidance. Sampling guides
with ``(1 + s) f(c) - s f(null)`` (s = 2) and clamps the observed cells to the evidence
after every step or solver stage (:mod:`flatlands.sampling.clamping`).
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor, nn
from torch.optim import Optimizer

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
from flatlands.training.objective import Objective, masked_mse, model_input, register_objective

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


class GenerativeObjective(Objective):
    """Shared recipe of the samplers; subclasses give the path and the solver.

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

    def build_modules(self) -> dict[str, nn.Module]:
        """``generator`` (the network that samples); with EMA also ``online`` (the trained
        weights), the generator then being their moving average (no gradients)."""
        network = DenoiserUNet(self.model_config)
        if not self.model_config.ema_decay:
            return {"generator": network}
        average = copy.deepcopy(network).requires_grad_(False)
        return {"generator": average, "online": network}

    def optimizer_modules(self) -> dict[str, list[str]]:
        return {"generator": ["online" if self.model_config.ema_decay else "generator"]}

    def ema_decay_at(self, step: int) -> float:
        """The EMA decay after optimisation step ``step`` (0-based), warmed up as
        ``min(decay, (1 + step) / (10 + step))`` so early averages forget the initialisation."""
        return min(self.model_config.ema_decay, (1 + step) / (10 + step))

    @torch.no_grad()
    def update_average(self, average: nn.Module, online: nn.Module, step: int) -> None:
        """``average <- d average + (1 - d) online`` for parameters; buffers copied."""
        decay = self.ema_decay_at(step)
        online = getattr(online, "module", online)  # DDP-wrapped
        for target, source in zip(average.parameters(), online.parameters(), strict=True):
            target.mul_(decay).add_(source.detach(), alpha=1 - decay)
        for target, source in zip(average.buffers(), online.buffers(), strict=True):
            target.copy_(source)

    @abstractmethod
    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """A point on the path and its regression target.

        Args:
            clean: x_1 = the floor signal, float ``(N, 1, r, r)``.
            noise: standard Gaussian, same shape.

        Returns:
            ``(x_t, t, target)``: float ``(N, 1, r, r)``, float ``(N,)`` in [0, 1], float
            ``(N, 1, r, r)``.
        """

    @abstractmethod
    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        """Integrate the learned path from ``noise`` to a floor signal ``(B, 1, r, r)``."""

    def steps_or_default(self, steps: int | None) -> int:
        return self.default_steps if steps is None else int(steps)

    def training_step(
        self,
        modules: dict[str, nn.Module],
        optimizers: dict[str, Optimizer],
        batch: dict[str, Tensor],
        step: int,
    ) -> dict[str, float]:
        """One AdamW step on the masked MSE of a random path point per observation.

        Returns ``{"loss": masked MSE before the step}``.
        """
        ema = bool(self.model_config.ema_decay)
        trained = modules["online"] if ema else modules["generator"]
        optimizer = optimizers["generator"]
        loss = self.loss(trained, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if ema:
            self.update_average(modules["generator"], trained, step)
        return {"loss": float(loss.detach())}

    def loss(self, generator: nn.Module, batch: dict[str, Tensor]) -> Tensor:
        """The masked MSE of one random path point per observation (draws its condition
        dropout, noise and times from the global torch RNG)."""
        condition = model_input(batch["observed_floor"], batch["unobserved"])
        keep = torch.rand(condition.shape[0], device=condition.device)
        keep = (keep >= self.model_config.condition_dropout).to(condition.dtype)
        condition = condition * keep[:, None, None, None]
        clean = to_signal(batch["floor"])
        signal, time, target = self.training_pair(clean, torch.randn_like(clean))
        return masked_mse(generator(signal, time, condition), target, batch["eval_mask"])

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


class FlowMatchingRecipe(GenerativeObjective):
    """The conditional OT path ``x_t = (1 - t) x_0 + t x_1``, velocity ``x_1 - x_0``, Heun."""

    evaluations_per_step: ClassVar[int] = 2

    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        time = torch.rand(clean.shape[0], device=clean.device)
        expanded = time[:, None, None, None]
        return (1 - expanded) * noise + expanded * clean, time, clean - noise

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        return heun_solve(function, noise, steps, clamp)


@register_objective
class FlowMatchingObjective(FlowMatchingRecipe):
    """Flow Matching: concatenated condition, Heun 50 steps, s = 2."""

    name: ClassVar[str] = "flow_matching"
    config_class: ClassVar[type] = FlowMatchingConfig
    default_steps: ClassVar[int] = 50


@register_objective
class FMXAttnObjective(FlowMatchingRecipe):
    """FM+XAttn: Flow Matching + condition encoder + cross-attention, Heun 25 steps."""

    name: ClassVar[str] = "fm_xattn"
    config_class: ClassVar[type] = FMXAttnConfig
    default_steps: ClassVar[int] = 25
    validation_steps: ClassVar[int] = 5


@register_objective
class DiffusionObjective(GenerativeObjective):
    """DDPM (cosine, T = 1000) trained on the noise; DDIM 50 steps, s = 2."""

    name: ClassVar[str] = "diffusion"
    config_class: ClassVar[type] = DiffusionConfig
    default_steps: ClassVar[int] = 50

    def __init__(self, model_config: DiffusionConfig) -> None:
        super().__init__(model_config)
        self.alpha_bar = model_config.schedule.alpha_bar()

    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        total = self.model_config.timesteps
        step = torch.randint(0, total, (clean.shape[0],), device=clean.device)
        alpha_bar = self.alpha_bar.to(clean.device)[step].float()[:, None, None, None]
        signal = alpha_bar.sqrt() * clean + (1 - alpha_bar).sqrt() * noise
        return signal, step.float() / total, noise

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None) -> Tensor:
        timesteps = ddim_timesteps(self.model_config.timesteps, steps)
        return ddim_sample(function, noise, self.alpha_bar, timesteps, clamp)
