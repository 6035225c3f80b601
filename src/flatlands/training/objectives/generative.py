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
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.optim import Optimizer

from flatlands.inference.generative import (
    VALIDATION_NOISE_SEED,
    DiffusionConfig,
    DiffusionFamily,
    FlowMatchingFamily,
    FMXAttnFamily,
    SamplerFamily,
)
from flatlands.networks.denoiser import DenoiserUNet, DenoiserUNetConfig, FMXAttnConfig
from flatlands.sampling import to_signal
from flatlands.training.objective import Objective, masked_mse, register_objective

__all__ = [
    "EMA_DECAY", "VALIDATION_NOISE_SEED", "DenoiserUNetConfig", "DiffusionConfig",
    "DiffusionObjective", "FMXAttnConfig", "FMXAttnObjective", "FlowMatchingObjective",
    "GenerativeObjective", "GenerativeRecipe", "SamplerFamily",
]

EMA_DECAY = 0.999
"""Decay of the weights' exponential moving average in the presets."""


@dataclass(frozen=True)
class GenerativeRecipe:
    """The samplers' training options.

    Attributes:
        condition_dropout: probability that an observation's condition is zeroed (trains
            the null model of classifier-free guidance; 0.1 in the paper).
        ema_decay: > 0 keeps an exponential moving average of the weights, which is the
            network that validates, is saved as ``generator`` and samples (0 = none, what
            folders saved without the field get; the presets use :data:`EMA_DECAY`).
    """

    condition_dropout: float = 0.1
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.condition_dropout < 1.0:
            raise ValueError(f"condition_dropout must be in [0, 1), got {self.condition_dropout}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")

    @classmethod
    def paper(cls) -> GenerativeRecipe:
        return cls(ema_decay=EMA_DECAY)

    @classmethod
    def cpu(cls) -> GenerativeRecipe:
        return cls(ema_decay=EMA_DECAY)


class GenerativeObjective(Objective):
    """Shared training recipe of the samplers (mixed into a :class:`SamplerFamily`, which
    gives the network, the solver and sampling); subclasses give the path."""

    recipe_class = GenerativeRecipe
    recipe: GenerativeRecipe

    def build_modules(self) -> dict[str, nn.Module]:
        """``generator`` (the network that samples); with EMA also ``online`` (the trained
        weights), the generator then being their moving average (no gradients)."""
        network = self.fresh_network()
        if not self.recipe.ema_decay:
            return {"generator": network}
        average = copy.deepcopy(network).requires_grad_(False)
        return {"generator": average, "online": network}

    def fresh_network(self) -> nn.Module:
        """The family's sampling network, freshly initialised (the denoiser)."""
        return DenoiserUNet(self.network_config)

    def optimizer_modules(self) -> dict[str, list[str]]:
        return {"generator": ["online" if self.recipe.ema_decay else "generator"]}

    def ema_decay_at(self, step: int) -> float:
        """The EMA decay after optimisation step ``step`` (0-based), warmed up as
        ``min(decay, (1 + step) / (10 + step))`` so early averages forget the initialisation."""
        return min(self.recipe.ema_decay, (1 + step) / (10 + step))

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
        ema = bool(self.recipe.ema_decay)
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
        dropout, noise and times from the global torch RNG). The path ends at the floor
        signal minus the family's offset (:meth:`SamplerFamily.sampling_condition`; none
        but for a residual sampler)."""
        condition, offset = self.sampling_condition(generator, batch["observed_floor"],
                                                    batch["unobserved"])
        if self.recipe.condition_dropout:
            keep = torch.rand(condition.shape[0], device=condition.device)
            keep = (keep >= self.recipe.condition_dropout).to(condition.dtype)
            condition = condition * keep[:, None, None, None]
        clean = to_signal(batch["floor"])
        if offset is not None:
            clean = clean - offset
        signal, time, target = self.training_pair(clean, torch.randn_like(clean))
        return masked_mse(generator(signal, time, condition), target, batch["eval_mask"])




class FlowMatchingRecipe(GenerativeObjective):
    """The conditional OT path ``x_t = (1 - t) x_0 + t x_1``, velocity ``x_1 - x_0``."""

    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        time = torch.rand(clean.shape[0], device=clean.device)
        expanded = time[:, None, None, None]
        return (1 - expanded) * noise + expanded * clean, time, clean - noise


@register_objective
class FlowMatchingObjective(FlowMatchingRecipe, FlowMatchingFamily):
    """Flow Matching: concatenated condition, Heun 50 steps, s = 2."""


@register_objective
class FMXAttnObjective(FlowMatchingRecipe, FMXAttnFamily):
    """FM+XAttn: Flow Matching + condition encoder + cross-attention, Heun 25 steps."""


@register_objective
class DiffusionObjective(GenerativeObjective, DiffusionFamily):
    """DDPM (cosine, T = 1000) trained on the noise (the paper's) or, with
    ``prediction="v"``, on the velocity ``sqrt(a) eps - sqrt(1 - a) x_0``; DDIM 50 steps,
    s = 2."""

    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        total = self.model_config.timesteps
        step = torch.randint(0, total, (clean.shape[0],), device=clean.device)
        alpha_bar = self.alpha_bar.to(clean.device)[step].float()[:, None, None, None]
        signal = alpha_bar.sqrt() * clean + (1 - alpha_bar).sqrt() * noise
        if self.model_config.prediction == "v":
            target = alpha_bar.sqrt() * noise - (1 - alpha_bar).sqrt() * clean
        else:
            target = noise
        return signal, step.float() / total, target
