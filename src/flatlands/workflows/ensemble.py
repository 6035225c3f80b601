"""Training LaMa-Ensemble: one ordinary, resumable ``lama`` run per member seed.

The members go to ``RUN/member_<seed>`` (:func:`flatlands.methods.lama_ensemble.member_folder`),
where :class:`~flatlands.methods.lama_ensemble.LamaEnsemble` finds them; a rerun resumes each
member from its own ``last/``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from flatlands.methods.lama_ensemble import MEMBER_SEEDS, member_folder
from flatlands.training.config import TrainConfig
from flatlands.training.loop import train

ENSEMBLE_METHOD = "lama_ensemble"
"""The method name ``flatlands train`` accepts for the ensemble."""

TrainMember = Callable[[TrainConfig, Path], dict[str, Any]]
"""Trains one member: ``(config, member run folder) -> training summary``."""


def train_ensemble(config: TrainConfig, data: str | Path, out: str | Path,
                   train_member: TrainMember | None = None) -> list[dict[str, Any]]:
    """Train the members of an ensemble, seeds :data:`MEMBER_SEEDS` in order.

    Args:
        config: the members' training config (``lama``; its seed is replaced per member).
        data: release folder, zip or packed store.
        out: the ensemble run folder.
        train_member: how one member is trained (default: :func:`flatlands.training.loop.train`
            with its defaults); the command passes one that also prints progress.

    Returns:
        the members' training summaries, in seed order.
    """

    def default(member: TrainConfig, folder: Path) -> dict[str, Any]:
        return train(member, data, folder)

    train_member = train_member or default
    return [train_member(config.replace(seed=seed), member_folder(out, seed))
            for seed in MEMBER_SEEDS]
