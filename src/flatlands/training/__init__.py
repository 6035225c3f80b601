"""The training stack shared by every learned method.

- :mod:`~flatlands.training.objective`: the :class:`Objective` interface (a model family of
  :mod:`flatlands.inference` plus the optimisation) and masked losses;
- :mod:`~flatlands.training.config`: :class:`TrainConfig` with ``paper`` / ``cpu`` presets;
- :mod:`~flatlands.training.loop`: :func:`train` (seeded, resumable, DDP-aware);
- :mod:`~flatlands.training.checkpoint`: writing model folders (atomic, checksummed).

Inference (loading a model folder, pooling, sampling) lives in :mod:`flatlands.inference`,
which this package builds on and never the other way round.
"""

from __future__ import annotations

import importlib

BUILTIN_OBJECTIVE_MODULES: tuple[str, ...] = (
    "flatlands.training.objectives.masked_bce",
    "flatlands.training.objectives.lama",
    "flatlands.training.objectives.generative",
    "flatlands.training.objectives.residual",
    "flatlands.training.objectives.distilled",
)
"""Modules whose import registers the built-in objectives (``unet``, ``pconv_unet``, ``lama``,
``diffusion``, ``flow_matching``, ``fm_xattn``, ``fm_residual``, ``fm_residual_distilled``)."""


class TrainingWarning(UserWarning):
    """Something about a run its user should know (no val split, no gradient checkpointing
    field, re-seeded RNG streams); ``flatlands train`` prints each as one line."""


def load_builtin_objectives() -> None:
    """Import the built-in objective modules (registering their objectives)."""
    for module in BUILTIN_OBJECTIVE_MODULES:
        importlib.import_module(module)
