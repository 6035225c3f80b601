"""The samplers' inference: ``diffusion``, ``flow_matching`` and ``fm_xattn``.

A sampler draws one floor signal per row of Gaussian noise by integrating its learned path
with the solver of its family (DDIM for diffusion, Heun for flow matching), the network
guided by classifier-free guidance ``(1 + s) f(c) - s f(null)`` (s = 2) and the observed
cells clamped to the evidence after every step or solver stage
(:mod:`flatlands.sampling.clamping`); the composition is :meth:`SamplerFamily.sample`.
A sampler's model config is its network's (:class:`DenoiserUNetConfig`,
:class:`FMXAttnConfig`) or, for diffusion, the network and its noise schedule
(:class:`DiffusionConfig`). The training recipes (paths, losses, condition dropout, weight
averaging) are in :mod:`flatlands.training.objectives.generative`.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from flatlands.inference.evidence import model_input
from flatlands.inference.family import (
    ModelFamily,
    model_config_from_dict,
    model_config_to_dict,
    register_family,
)
from flatlands.networks.denoiser import DenoiserUNet, DenoiserUNetConfig, FMXAttnConfig
from flatlands.sampling import (
    PREDICTIONS,
    CosineSchedule,
    EvidenceClamp,
    classifier_free_guidance,
    ddim_sample,
    ddim_timesteps,
    euler_solve,
    floor_probability,
    heun_solve,
    to_signal,
)

VALIDATION_NOISE_SEED = 0
"""Validation draws its single sample from this fixed noise, so scores compare across steps."""


PROCESS_FIELDS: tuple[str, ...] = ("timesteps", "schedule_offset", "prediction")
"""The keys under which a diffusion model's noise process (schedule and prediction target)
is saved beside its network's fields (``prediction`` only when it is not the paper's)."""


@dataclass(frozen=True)
class DiffusionConfig:
    """A diffusion model: its denoiser network and the DDPM noise schedule it learned, both
    needed to sample. Saved flat (the network's fields, ``timesteps``, ``schedule_offset``
    and, when it is not the paper's, ``prediction``).

    Attributes:
        network: the denoiser's architecture.
        timesteps: T of the cosine schedule (1000 in the paper).
        schedule_offset: the cosine schedule's s (0.008).
        prediction: the network's target: ``"epsilon"``, the noise (the paper's), or
            ``"v"``, the velocity ``sqrt(a) eps - sqrt(1 - a) x_0``, whose implied x_0 stays
            bounded where the signal fraction ``a`` is tiny (an eps error there is amplified
            by ``1 / sqrt(a)``, about 2e4 at the schedule's last step).
    """

    network: DenoiserUNetConfig = field(default_factory=DenoiserUNetConfig)
    timesteps: int = 1000
    schedule_offset: float = 0.008
    prediction: str = "epsilon"

    def __post_init__(self) -> None:
        if not isinstance(self.network, DenoiserUNetConfig):
            raise TypeError(f"network must be a DenoiserUNetConfig, got "
                            f"{type(self.network).__name__}")
        if self.timesteps < 1:
            raise ValueError(f"timesteps (T) must be >= 1, got {self.timesteps}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {', '.join(PREDICTIONS)}, got "
                             f"{self.prediction!r}")

    @property
    def schedule(self) -> CosineSchedule:
        return CosineSchedule(self.timesteps, self.schedule_offset)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return (*(item.name for item in fields(DenoiserUNetConfig)), *PROCESS_FIELDS)

    def to_dict(self) -> dict[str, Any]:
        network = model_config_to_dict(self.network)
        process = {"timesteps": self.timesteps, "schedule_offset": self.schedule_offset}
        if self.prediction != "epsilon":  # folders of the paper's diffusion stay as they were
            process["prediction"] = self.prediction
        return {**network, **process}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DiffusionConfig:
        process = {key: values.pop(key) for key in PROCESS_FIELDS if key in values}
        return cls(model_config_from_dict(DenoiserUNetConfig, values), **process)

    @classmethod
    def _preset(cls, preset: str, overrides: dict[str, Any]) -> DiffusionConfig:
        process = {key: overrides.pop(key) for key in PROCESS_FIELDS if key in overrides}
        return cls(getattr(DenoiserUNetConfig, preset)(**overrides), **process)

    @classmethod
    def paper(cls, **overrides: Any) -> DiffusionConfig:
        """The paper's denoiser with T = 1000, s = 0.008."""
        return cls._preset("paper", overrides)

    @classmethod
    def cpu(cls, **overrides: Any) -> DiffusionConfig:
        """The cpu denoiser with the paper's schedule."""
        return cls._preset("cpu", overrides)


SignalFunction = Callable[[Tensor, Tensor], Tensor]
"""``f(x, t)``: the (guided) network at a fixed condition; ``t`` float ``(B,)`` in [0, 1]."""


class SamplerFamily(ModelFamily):
    """What every sampler shares; subclasses give the solver.

    Class attributes:
        default_steps: sampler steps at the paper's setting.
        default_guidance: classifier-free guidance scale s (2.0).
        validation_steps: sampler steps of the single-sample validation prediction.
        solvers: the family's solvers by name, each with its function evaluations per step
            (NFE = that x steps); the first is the default (the paper's).
    """

    config_class: ClassVar[type] = DenoiserUNetConfig
    default_steps: ClassVar[int] = 50
    default_guidance: ClassVar[float] = 2.0
    validation_steps: ClassVar[int] = 10
    solvers: ClassVar[dict[str, int]] = {"ddim": 1}

    @abstractmethod
    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None, solver: str) -> Tensor:
        """Integrate the learned path from ``noise`` to a floor signal ``(B, 1, r, r)`` with
        the named solver (one of :attr:`solvers`)."""

    def steps_or_default(self, steps: int | None) -> int:
        return self.default_steps if steps is None else int(steps)

    @property
    def default_solver(self) -> str:
        """The paper's solver (the first of :attr:`solvers`)."""
        return next(iter(self.solvers))

    def solver_or_default(self, solver: str | None) -> str:
        """``solver``, checked against :attr:`solvers` (None: the default).

        Raises:
            ValueError: a solver this family does not have.
        """
        if solver is None:
            return self.default_solver
        if solver not in self.solvers:
            raise ValueError(f"{self.name} samples with {', '.join(self.solvers)}, not "
                             f"{solver!r}")
        return solver

    def evaluations(self, steps: int, solver: str | None = None) -> int:
        """Solver function evaluations per sample (NFE) of ``steps`` steps of ``solver``."""
        return self.solvers[self.solver_or_default(solver)] * int(steps)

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
        solver: str | None = None,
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
            solver: one of :attr:`solvers` (default: the paper's).

        Returns:
            the final floor signal, float ``(B, 1, r, r)`` (sign = floor decision).
        """
        scale = self.default_guidance if guidance is None else float(guidance)
        condition, offset = self.sampling_condition(generator, observed_floor, unobserved)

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

        evidence = to_signal(observed_floor)
        if offset is not None:
            evidence = evidence - offset
        evidence_clamp = EvidenceClamp(evidence, unobserved < 0.5, noise) if clamp else None
        signal = self.solve(function, noise.float(), self.steps_or_default(steps),
                            evidence_clamp, self.solver_or_default(solver))
        return signal if offset is None else offset + signal

    def sampling_condition(
        self, generator: nn.Module | Callable[[Tensor, Tensor, Tensor], Tensor],
        observed_floor: Tensor, unobserved: Tensor,
    ) -> tuple[Tensor, Tensor | None]:
        """The network's condition and the offset the solved path is relative to.

        Returns:
            ``(c, None)``: ``c = [F_obs, U]`` float ``(B, 2, r, r)`` and no offset (the path
            ends at the floor signal itself). A family whose path ends at a residual gives
            the offset ``m`` (``(B, 1, r, r)``): the sample is ``m`` plus the solved path, and
            the observed cells are clamped to the evidence minus ``m``.
        """
        return model_input(observed_floor, unobserved), None

    def predict(self, generator: nn.Module, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """One sample's floor probability from fixed noise with :attr:`validation_steps`
        (the validation rule), float32 ``(N, 1, h, w)``."""
        cpu = torch.Generator().manual_seed(VALIDATION_NOISE_SEED)
        noise = torch.randn(observed_floor.shape, generator=cpu).to(observed_floor.device)
        signal = self.sample(generator, observed_floor, unobserved, noise,
                             steps=self.validation_steps)
        return floor_probability(signal)

    @property
    def network_config(self) -> DenoiserUNetConfig:
        """The denoiser's architecture (the model config itself, or diffusion's network)."""
        return self.model_config

    def build_modules(self) -> dict[str, nn.Module]:
        """``generator``: the network that samples (with EMA, the average's weights)."""
        return {"generator": DenoiserUNet(self.network_config)}


class HeunSamplerFamily(SamplerFamily):
    """Flow matching's sampler: Heun (the paper's, 2 evaluations per step) or Euler (1) from
    t = 0 to 1 on the learned velocity."""

    solvers: ClassVar[dict[str, int]] = {"heun": 2, "euler": 1}

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None, solver: str = "heun") -> Tensor:
        if solver == "euler":
            return euler_solve(function, noise, steps, clamp)
        return heun_solve(function, noise, steps, clamp)


@register_family
class FlowMatchingFamily(HeunSamplerFamily):
    """Flow Matching: concatenated condition, Heun 50 steps, s = 2."""

    name: ClassVar[str] = "flow_matching"
    config_class: ClassVar[type] = DenoiserUNetConfig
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
    """DDPM (cosine, T = 1000) on the noise (or, as an option, the velocity); DDIM 50
    steps, s = 2."""

    name: ClassVar[str] = "diffusion"
    config_class: ClassVar[type] = DiffusionConfig
    default_steps: ClassVar[int] = 50

    def __init__(self, model_config: DiffusionConfig) -> None:
        super().__init__(model_config)
        self.alpha_bar = model_config.schedule.alpha_bar()

    @property
    def network_config(self) -> DenoiserUNetConfig:
        return self.model_config.network

    def solve(self, function: SignalFunction, noise: Tensor, steps: int,
              clamp: EvidenceClamp | None, solver: str = "ddim") -> Tensor:
        timesteps = ddim_timesteps(self.model_config.timesteps, steps)
        return ddim_sample(function, noise, self.alpha_bar, timesteps, clamp,
                           prediction=self.model_config.prediction)
