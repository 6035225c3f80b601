"""The multi-solution case: J observations of one space merged into one conditioning input that
every one of their ground-truth floor maps solves (the construction is in the package doc)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.metrics import (
    cross_jaccard_distances,
)
from flatlands.observation import Observation, check_invariants

DEFAULT_SIZE: int = 5
"""Observations per case (the paper's five)."""


@dataclass(frozen=True, eq=False)
class MultiSolutionCase:
    """One synthetic conditioning input and its J ground-truth solutions.

    ``eq=False``: cases compare (and hash) by identity, since NumPy arrays have no truth
    value for ``==``.

    Attributes:
        name: case name (``case_000`` or user-given); seeds the methods' samples.
        obs_ids: the J input observations, in solution order.
        observed_floor: F_obs^syn = AND_i F_obs^(i), bool ``(H, W)``.
        valid: V^syn = AND_i V^(i), bool ``(H, W)``.
        unobserved: U^syn = ((OR_i U^(i)) | Delta_d) & V^syn, bool ``(H, W)``.
        disagreement: Delta_d, cells observed in every input with conflicting labels, bool
            ``(H, W)``.
        solutions: G^(j) = F*^(j) & V^syn, bool ``(J, H, W)``.
    """

    name: str
    obs_ids: tuple[str, ...]
    observed_floor: np.ndarray
    valid: np.ndarray
    unobserved: np.ndarray
    disagreement: np.ndarray
    solutions: np.ndarray

    @property
    def eval_mask(self) -> np.ndarray:
        """M_eval = U^syn & V^syn, bool ``(H, W)``."""
        return self.unobserved & self.valid

    @property
    def observed(self) -> np.ndarray:
        """The shared observed region V^syn & ~U^syn, bool ``(H, W)``."""
        return self.valid & ~self.unobserved

    def pairwise_iou(self) -> np.ndarray:
        """IoU between every two solutions on M_eval, float64 ``(J, J)`` (1 on the diagonal,
        and 1 for two solutions with no floor on M_eval)."""
        solutions = self.solutions
        return 1.0 - cross_jaccard_distances(solutions, solutions, self.eval_mask)

    def sizes(self) -> dict[str, int]:
        """Cell counts ``n_observed`` |F_obs^syn|, ``n_valid`` |V^syn|, ``n_eval`` |M_eval|,
        ``n_disagreement`` |Delta_d|."""
        return {"n_observed": int(np.count_nonzero(self.observed_floor)),
                "n_valid": int(np.count_nonzero(self.valid)),
                "n_eval": int(np.count_nonzero(self.eval_mask)),
                "n_disagreement": int(np.count_nonzero(self.disagreement))}


def _check_inputs(observations: Sequence[Observation], name: str) -> None:
    if len(observations) < 2:
        raise FlatLandsDataError(name, f"a multi-solution case needs at least 2 observations, "
                                       f"got {len(observations)}")
    ids = [obs.obs_id for obs in observations]
    repeated = sorted({obs_id for obs_id in ids if ids.count(obs_id) > 1})
    if repeated:
        raise FlatLandsDataError(name, f"observation {', '.join(repeated)} given twice")
    shape = observations[0].floor.shape
    for obs in observations[1:]:
        if obs.floor.shape != shape:
            raise FlatLandsDataError(
                name, f"observations {observations[0].obs_id} {shape} and {obs.obs_id} "
                f"{obs.floor.shape} are not on one grid")


def build_case(observations: Sequence[Observation], name: str) -> MultiSolutionCase:
    """Merge J observations of one space into a multi-solution case (see the module doc).

    Args:
        observations: J >= 2 checked observations with distinct ids, maps bool ``(H, W)``
            of one shape.
        name: the case name (used in errors).

    Returns:
        the case; its solutions are in the order of ``observations``.

    Raises:
        FlatLandsDataError: naming ``name``: fewer than 2 or repeated observations, maps on
            different grids, an empty F_obs^syn or M_eval, a solution that breaks the SPEC §2
            invariants or differs from F_obs^syn on the observed valid cells (an input whose
            F_obs is not F* & O).
    """
    _check_inputs(observations, name)
    observed_floor = np.logical_and.reduce([obs.observed_floor for obs in observations])
    valid = np.logical_and.reduce([obs.valid for obs in observations])
    seen = np.stack([obs.valid & ~obs.unobserved for obs in observations])
    labels = np.stack([obs.observed_floor for obs in observations])
    seen_by_all = seen.all(axis=0)
    disagreement = seen_by_all & labels.any(axis=0) & ~labels.all(axis=0)
    unobserved_any = np.logical_or.reduce([obs.unobserved for obs in observations])
    unobserved = (unobserved_any | disagreement) & valid
    solutions = np.stack([obs.floor & valid for obs in observations])
    case = MultiSolutionCase(name=name, obs_ids=tuple(obs.obs_id for obs in observations),
                             observed_floor=observed_floor, valid=valid, unobserved=unobserved,
                             disagreement=disagreement, solutions=solutions)
    check_case(case)
    return case


def check_case(case: MultiSolutionCase) -> None:
    """Check a case: F_obs^syn and M_eval not empty, the SPEC §2 invariants for every
    solution, and every solution equal to F_obs^syn on V^syn & ~U^syn.

    Raises:
        FlatLandsDataError: naming the case (and the solution's observation) and the rule.
    """
    if not case.observed_floor.any():
        raise FlatLandsDataError(case.name, "F_obs^syn = AND_i F_obs^(i) is empty: no floor "
                                 f"cell is observed by all of {', '.join(case.obs_ids)}")
    if not case.eval_mask.any():
        raise FlatLandsDataError(case.name, "M_eval = U^syn & V^syn is empty: nothing to "
                                 "evaluate")
    observed = case.observed
    for obs_id, solution in zip(case.obs_ids, case.solutions, strict=True):
        where = f"{case.name} (solution {obs_id})"
        check_invariants(floor=solution, valid=case.valid, observed_floor=case.observed_floor,
                         unobserved=case.unobserved, name=where)
        if not np.array_equal(solution & observed, case.observed_floor):
            raise FlatLandsDataError(where, "G_j & (V^syn & ~U^syn) != F_obs^syn: the "
                                     "solution disagrees with the shared evidence on observed "
                                     "cells (its F_obs is not F* & O)")


def as_observation(case: MultiSolutionCase, j: int = 0) -> Observation:
    """The case as an :class:`Observation` with solution ``j`` as F*; ``obs_id`` is the
    case name (so a method seeded by id samples as :func:`run_study` does)."""
    return Observation(obs_id=case.name, floor=case.solutions[j], valid=case.valid,
                       observed_floor=case.observed_floor, unobserved=case.unobserved,
                       metadata={"multi_solution": {"obs_ids": list(case.obs_ids),
                                                    "solution": int(j),
                                                    "solution_obs_id": case.obs_ids[j]}})


def case_summary(case: MultiSolutionCase) -> dict[str, Any]:
    """The JSON entry of a case: name, obs ids, sizes, range of the off-diagonal pairwise
    solution IoU on M_eval."""
    iou = case.pairwise_iou()
    off_diagonal = iou[~np.eye(len(case.obs_ids), dtype=bool)]
    return {"name": case.name, "obs_ids": list(case.obs_ids), **case.sizes(),
            "pairwise_iou_min": float(off_diagonal.min()),
            "pairwise_iou_max": float(off_diagonal.max())}

