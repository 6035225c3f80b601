"""``fm_residual_distilled``: our residual sampler distilled into two Euler steps.

The network, its condition and its path are ``fm_residual``'s
(:mod:`flatlands.inference.residual`): the student is a copy of a trained ``fm_residual``
teacher, trained so that one of its Euler steps on the grid ``t = 0, 1/2`` lands where the
teacher's finer integration of that half of the path lands (progressive distillation,
Salimans & Ho 2022, on the flow-matching path; the recipe is in
:mod:`flatlands.training.objectives.distilled`). It samples with 2 Euler steps, 2 network
evaluations per sample, unguided.

``--steps`` keeps its meaning (Euler steps on the uniform grid); the network was trained for
the 2-step grid only, so other step counts are off its training.
"""

from __future__ import annotations

from typing import ClassVar

from flatlands.inference.family import register_family
from flatlands.inference.residual import ResidualFlowFamily


@register_family
class DistilledResidualFamily(ResidualFlowFamily):
    """``fm_residual`` distilled into 2 Euler steps; unguided."""

    name: ClassVar[str] = "fm_residual_distilled"
    default_steps: ClassVar[int] = 2
    validation_steps: ClassVar[int] = 2
    solvers: ClassVar[dict[str, int]] = {"euler": 1}
