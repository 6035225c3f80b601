"""Training ``fm_residual_distilled``: progressive distillation of ``fm_residual``.

The student starts as a copy of a trained ``fm_residual`` teacher (``teacher``: a model or
run folder, or a shipped id; its U-Net comes along, frozen) and learns to take the student
grid's steps ``t_i = i / S`` (``S = 2``, the family's default steps) in one Euler step each.
Per observation a grid time ``t_i`` is drawn, the path point
``r_t = (1 - t) z + t r_1`` of the residual ``r_1 = (2 F* - 1) - m`` is formed as for flow
matching, and the teacher integrates ``[t_i, t_i + 1/S]`` from it in ``teacher_substeps``
steps of ``teacher_solver`` with the sampler's evidence clamping. The student regresses the
velocity that lands on the teacher's end point in one step,
``v* = (r_teacher - r_t) S``, with the masked MSE on M_eval (Salimans & Ho 2022, one
halving: each student step replaces two teacher steps by default).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn

from flatlands.errors import FlatLandsDataError
from flatlands.inference.distilled import DistilledResidualFamily
from flatlands.inference.model_folder import load_model
from flatlands.inference.residual import ResidualDenoiser, ResidualFMConfig
from flatlands.sampling import EvidenceClamp, euler_solve, heun_solve, to_signal
from flatlands.training.objective import masked_mse, register_objective
from flatlands.training.objectives.generative import GenerativeObjective, GenerativeRecipe
from flatlands.zoo import folder_or_shipped

TEACHER_FAMILY = "fm_residual"
"""The family a teacher must be."""

TEACHER_SOLVERS = {"euler": euler_solve, "heun": heun_solve}


@dataclass(frozen=True)
class DistillationRecipe(GenerativeRecipe):
    """The distillation's options: the samplers' (weight averaging) and the teacher.

    Attributes:
        condition_dropout: 0 (the student runs unguided, as its teacher).
        teacher: the trained ``fm_residual``: a model or run folder, or a shipped model id;
            ``flatlands train`` fills in the shipped one of the conditioning when empty.
        teacher_solver: ``euler`` or ``heun``, the teacher's solver per student step.
        teacher_substeps: teacher steps per student step (2: one halving).
    """

    condition_dropout: float = 0.0
    teacher: str = ""
    teacher_solver: str = "euler"
    teacher_substeps: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.teacher_solver not in TEACHER_SOLVERS:
            raise ValueError(f"teacher_solver must be one of {', '.join(TEACHER_SOLVERS)}, "
                             f"got {self.teacher_solver!r}")
        if self.teacher_substeps < 1:
            raise ValueError(f"teacher_substeps must be >= 1, got {self.teacher_substeps}")


@register_objective
class DistilledResidualObjective(GenerativeObjective, DistilledResidualFamily):
    """Progressive distillation of ``fm_residual`` into 2 Euler steps."""

    recipe_class = DistillationRecipe
    recipe: DistillationRecipe

    def teacher_folder(self) -> str:
        """The teacher's model folder (a shipped id resolved).

        Raises:
            ValueError: no teacher given.
        """
        folder = self.recipe.teacher
        if not folder:
            raise ValueError("fm_residual_distilled learns from a trained fm_residual: give "
                             "it as --model teacher=FOLDER or a shipped id")
        return folder_or_shipped(folder)

    def teacher_network(self) -> ResidualDenoiser:
        """The teacher, loaded once, frozen and in eval mode.

        Raises:
            ValueError: not loadable, not an ``fm_residual`` model, or another architecture
                than the configured one.
        """
        cached = getattr(self, "_teacher", None)
        if cached is not None:
            return cached
        folder = self.teacher_folder()
        try:
            loaded = load_model(folder)
        except FlatLandsDataError as error:
            raise ValueError(f"teacher: {error}") from error
        if loaded.family.name != TEACHER_FAMILY:
            raise ValueError(f"teacher {folder} is a {loaded.family.name} model, not "
                             f"{TEACHER_FAMILY}")
        if _plain(loaded.family.model_config) != _plain(self.model_config):
            raise ValueError(f"teacher {folder} has the architecture "
                             f"{loaded.family.model_config}, not the configured "
                             f"{self.model_config}")
        teacher = loaded.generator.eval().requires_grad_(False)
        self._teacher = teacher
        return teacher

    def fresh_network(self) -> nn.Module:
        """The student: a :class:`ResidualDenoiser` holding the teacher's weights (its U-Net
        frozen)."""
        network = ResidualDenoiser(self.model_config)
        network.load_state_dict(self.teacher_network().state_dict())
        return network

    def training_pair(self, clean: Tensor, noise: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The path point at a random student grid time ``t_i = i / S`` per row, and flow
        matching's velocity there (:meth:`loss` replaces the target by the teacher's)."""
        steps = self.default_steps
        index = torch.randint(0, steps, (clean.shape[0],), device=clean.device)
        time = index.to(clean.dtype) / steps
        expanded = time[:, None, None, None]
        return (1 - expanded) * noise + expanded * clean, time, clean - noise

    @torch.no_grad()
    def teacher_velocity(self, signal: Tensor, time: Tensor, condition: Tensor,
                         clamp: EvidenceClamp) -> Tensor:
        """``(r_teacher - r_t) S``: the velocity whose one Euler step of ``1 / S`` lands on
        the teacher's integration of ``[t, t + 1/S]`` from ``signal`` (rows grouped by
        their grid time ``time`` ``(B,)``), float ``(B, 1, r, r)``."""
        teacher = self.teacher_network().to(signal.device)
        solve = TEACHER_SOLVERS[self.recipe.teacher_solver]
        width = 1.0 / self.default_steps
        target = torch.empty_like(signal)
        for begin in torch.unique(time).tolist():
            rows = time == begin
            part = EvidenceClamp(clamp.evidence[rows], clamp.observed[rows], clamp.noise[rows])
            cond = condition[rows]

            def velocity(x: Tensor, t: Tensor, cond: Tensor = cond) -> Tensor:
                return teacher(x, t, cond)

            end = solve(velocity, signal[rows], self.recipe.teacher_substeps, part,
                        span=(begin, min(1.0, begin + width)))
            target[rows] = (end - signal[rows]) / width
        return target

    def loss(self, generator: nn.Module, batch: dict[str, Tensor]) -> Tensor:
        """The masked MSE between the student's velocity and the teacher's one-step
        velocity at a random student grid point per observation."""
        condition, offset = self.sampling_condition(generator, batch["observed_floor"],
                                                    batch["unobserved"])
        clean = to_signal(batch["floor"]) - offset
        noise = torch.randn_like(clean)
        signal, time, _ = self.training_pair(clean, noise)
        evidence = to_signal(batch["observed_floor"]) - offset
        clamp = EvidenceClamp(evidence, batch["unobserved"] < 0.5, noise)
        target = self.teacher_velocity(signal, time, condition, clamp)
        return masked_mse(generator(signal, time, condition), target, batch["eval_mask"])


def _plain(config: ResidualFMConfig) -> ResidualFMConfig:
    """``config`` with gradient checkpointing (a training switch) off in both networks."""
    return replace(config, network=replace(config.network, gradient_checkpointing=False),
                   mean=replace(config.mean, gradient_checkpointing=False))


__all__ = ["TEACHER_FAMILY", "DistillationRecipe", "DistilledResidualObjective"]
