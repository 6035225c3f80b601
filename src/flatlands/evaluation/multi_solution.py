"""The synthetic multi-solution study (paper supplementary, "Synthetic Multi-Solution Inverse
Problem"; SPEC §5 "Multi-solution study").

Several observations of one space (J >= 2, five in the paper) are merged into one
conditioning input that every one of their ground-truth floor maps solves:

- F_obs^syn = AND_i F_obs^(i) (floor seen as floor by every input);
- V^syn = AND_i V^(i);
- Delta_d: cells *observed in every input* whose observed label disagrees (observed floor
  in some inputs, observed non-floor in others); they are promoted to unobserved;
- U^syn = ((OR_i U^(i)) | Delta_d) & V^syn, so U <= V holds;
- G^(j) = F*^(j) & V^syn, the J solutions; M_eval = U^syn & V^syn.

"Observed in input i" means O^(i) = V^(i) & ~U^(i) (the observation's own footprint), and
its observed label is F_obs^(i). A cell valid in one input and invalid in another is not
observed in the second, so it never enters Delta_d; it is outside V^syn anyway and so
outside M_eval and the observed region V^syn & ~U^syn: whichever way it were counted, no
metric and no conditioning map would change. By construction every G^(j) equals F_obs^syn
on the observed valid cells V^syn & ~U^syn; :func:`build_case` checks it, and the SPEC §2
invariants, for every solution.

A method completes (F_obs^syn, U^syn) with K samples (K = 1 for a deterministic method,
as the paper's table does) and is scored with :func:`flatlands.metrics.multi_solution`
(d_p->g, d_g->p, d_sym, coverage, diversity; Jaccard distances on M_eval).

:func:`run_study` writes ``OUT/``:

- ``cases/<name>.npz``: the case's maps and obs ids (a rerun refuses a different case
  under the same name);
- ``samples/<label>/<name>.npz``: each method's bool ``(K, H, W)`` samples and seed; a
  rerun loads them instead of sampling again (resumable);
- ``multi_solution.csv`` (one row per case x method), ``multi_solution.json`` (cases,
  per-method mean and std over cases, the rows) and ``multi_solution.md`` (the table).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.files import (
    atomic_write,
    atomic_write_json,
    atomic_write_text,
    csv_text,
    format_stat,
)
from flatlands.grid import area_pool
from flatlands.methods import CompletionMethod, observation_seed
from flatlands.metrics import (
    COVERAGE_THRESHOLD,
    confusion_counts,
    cross_jaccard_distances,
    mean_std,
    multi_solution,
)
from flatlands.observation import Observation, check_invariants

CASES_DIR = "cases"
SAMPLES_DIR = "samples"
CSV_FILE = "multi_solution.csv"
JSON_FILE = "multi_solution.json"
MARKDOWN_FILE = "multi_solution.md"

METRICS: tuple[str, ...] = ("d_pg", "d_gp", "d_sym", "coverage", "diversity")
"""The distributional metrics, in table order."""

CSV_COLUMNS: tuple[str, ...] = ("case", "method", "K", *METRICS)

METRIC_HEADERS: dict[str, str] = {"d_pg": "d_p→g", "d_gp": "d_g→p", "d_sym": "d_sym ↓",
                                  "coverage": "Cov. ↑", "diversity": "Div. ↑"}

DEFAULT_SIZE: int = 5
"""Observations per case (the paper's five)."""


# --------------------------------------------------------------------------- the case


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


# --------------------------------------------------------------------------- choosing groups


def scene_key(observation: Observation) -> tuple[str, str] | None:
    """``(scene id, source)`` of an observation, from ``metadata.scene.scene_id`` or else
    the scene folder of ``provenance.original_path`` (``<split>/<source>/<scene>/
    observations/obs_000``); None when neither is there."""
    scene = observation.metadata.get("scene") or {}
    scene_id = scene.get("scene_id")
    if not scene_id:
        path = str((observation.metadata.get("provenance") or {}).get("original_path") or "")
        parts = path.replace("\\", "/").split("/")
        if "observations" in parts and parts.index("observations") > 0:
            scene_id = parts[parts.index("observations") - 1]
    return None if not scene_id else (str(scene_id), observation.source)


def floor_iou_matrix(observations: Sequence[Observation]) -> np.ndarray:
    """IoU of every two observations' F* on their common valid region V_a & V_b.

    Args:
        observations: n observations with maps of one shape.

    Returns:
        float64 ``(n, n)``, symmetric. A pair with no floor in either map on V_a & V_b
        scores 0 (not 1): nothing in common is no evidence of one space. The diagonal is
        1 where an observation has floor on V.
    """
    floor = np.stack([obs.floor for obs in observations])
    valid = np.stack([obs.valid for obs in observations])
    iou = np.zeros((len(observations), len(observations)), dtype=np.float64)
    for a in range(len(observations)):
        # one row at a time: the mask V_a & V_b differs per pair
        counts = confusion_counts(floor[a][None], floor, valid[a][None] & valid)
        union = counts["tp"] + counts["fp"] + counts["fn"]
        np.divide(counts["tp"], union, out=iou[a], where=union > 0)
    return iou


def greedy_group(iou: np.ndarray, size: int) -> list[int] | None:
    """Indices of ``size`` mutually similar items: the most similar pair first, then
    repeatedly the item with the highest mean similarity to those chosen (ties go to the
    lower index).

    Args:
        iou: float ``(n, n)`` similarities, n >= size >= 2; ``-inf`` marks a pair that may
            not share a group (an item with ``-inf`` to any chosen one has mean ``-inf``).

    Returns:
        the indices, or None when no pair or no further item has a finite similarity
        (never for a finite matrix).
    """
    n = iou.shape[0]
    if n < size:
        return None
    upper = np.where(np.triu(np.ones((n, n), dtype=bool), k=1), iou, -np.inf)
    first, second = np.unravel_index(int(np.argmax(upper)), upper.shape)
    if not np.isfinite(upper[first, second]):
        return None
    chosen = [int(first), int(second)]
    while len(chosen) < size:
        mean = iou[:, chosen].mean(axis=1)
        mean[chosen] = -np.inf
        best = int(np.argmax(mean))
        if not np.isfinite(mean[best]):
            return None
        chosen.append(best)
    return chosen


def unobserved_fraction(case: MultiSolutionCase) -> float:
    """|U^syn| / |V^syn| of a case (0 for an empty V^syn)."""
    n_valid = int(np.count_nonzero(case.valid))
    return int(np.count_nonzero(case.unobserved)) / n_valid if n_valid else 0.0


def _usable(case: MultiSolutionCase, min_observed: int, min_eval: int,
            max_unobserved: float | None) -> bool:
    sizes = case.sizes()
    if sizes["n_observed"] < min_observed or sizes["n_eval"] < min_eval:
        return False
    if max_unobserved is not None and unobserved_fraction(case) > max_unobserved:
        return False
    iou = case.pairwise_iou()
    return bool((iou < 1.0).any())  # not all solutions identical on M_eval


def _accepted(chosen: Sequence[Observation], name: str, min_observed: int, min_eval: int,
              max_unobserved: float | None) -> tuple[str, ...] | None:
    """The obs ids of a candidate group when it makes a usable case, else None."""
    try:
        case = build_case(chosen, name)
    except FlatLandsDataError:
        return None
    return case.obs_ids if _usable(case, min_observed, min_eval, max_unobserved) else None


SCOPES: tuple[str, ...] = ("scene", "all")
"""``select_groups`` scopes: views of one scene, or structurally similar rooms of any scene."""

DEFAULT_POOL: int = 400
"""``scope="all"``: candidate observations (the first N, in order)."""

ACROSS_MAX_UNOBSERVED: float = 0.75
"""Default ``max_unobserved`` across scenes: the case keeps at least a quarter of V
observed (the paper's case: about half)."""

SCORE_POOL_FACTOR: int = 4
"""``scope="all"``: area-pooling factor of the observed floor maps scored against each other
(256 x 256 -> 64 x 64)."""

MAX_ATTEMPTS: int = 100
"""``scope="all"``: rejected candidate groups in a row before the search gives up."""


def select_groups(observations: Sequence[Observation], size: int = DEFAULT_SIZE,
                  groups: int = 1, min_observed: int = 50, min_eval: int = 500,
                  scope: str = "scene", max_unobserved: float | None = None,
                  pool: int = DEFAULT_POOL) -> list[tuple[str, ...]]:
    """Choose groups of ``size`` observations for multi-solution cases.

    A group is kept when :func:`build_case` succeeds with |F_obs^syn| >= ``min_observed``,
    |M_eval| >= ``min_eval``, |U^syn| / |V^syn| <= ``max_unobserved`` (when given) and
    solutions that are not all identical on M_eval.

    ``scope="scene"`` (distinct scans of one space): observations are grouped by
    :func:`scene_key` (those without one are left out); scenes are visited in sorted key
    order and observations within a scene in id order. Per scene with at least ``size``
    observations, :func:`greedy_group` on :func:`floor_iou_matrix` picks one group. At
    most one group per scene.

    ``scope="all"`` (structurally similar rooms): see :func:`_select_across_scenes`; the
    candidates are the first ``pool`` observations, a group holds at most one observation
    per scene and no two groups share a scene.

    Args:
        observations: any sequence, e.g. a lazy :func:`~flatlands.io.data.open_observations`
            result. ``scope="scene"``: each observation is read once to find its scene and
            once more when its scene is examined, so only one scene's maps are in memory at a
            time. ``scope="all"``: each candidate is read once to score it and the members
            of a candidate group once more.
        size: observations per group, >= 2.
        groups: how many groups to return at most.
        min_observed: least |F_obs^syn| in cells.
        min_eval: least |M_eval| in cells.
        scope: ``"scene"`` or ``"all"``.
        max_unobserved: most |U^syn| / |V^syn| (None: no limit).
        pool: ``scope="all"`` only: number of candidate observations, >= 2.

    Returns:
        up to ``groups`` tuples of obs ids, each in the order chosen (most similar pair
        first); fewer when fewer qualify (the caller reports it).
    """
    if size < 2:
        raise ValueError(f"size must be >= 2, got {size}")
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {', '.join(SCOPES)}, got {scope!r}")
    if max_unobserved is not None and not 0.0 < max_unobserved <= 1.0:
        raise ValueError(f"max_unobserved must be in (0, 1], got {max_unobserved}")
    if scope == "all":
        if pool < 2:
            raise ValueError(f"pool must be >= 2, got {pool}")
        return _select_across_scenes(observations, size, groups, min_observed, min_eval,
                                     max_unobserved, pool)
    scenes: dict[tuple[str, str], list[tuple[str, int]]] = {}
    for index in range(len(observations)):
        observation = observations[index]
        key = scene_key(observation)
        if key is not None:
            scenes.setdefault(key, []).append((observation.obs_id, index))
    found: list[tuple[str, ...]] = []
    for key in sorted(scenes):
        if len(found) >= groups:
            break
        members = sorted(scenes[key])
        if len(members) < size:
            continue
        scene_observations = [observations[index] for _, index in members]
        if len({obs.floor.shape for obs in scene_observations}) > 1:
            continue
        chosen = greedy_group(floor_iou_matrix(scene_observations), size)
        if chosen is None:
            continue
        accepted = _accepted([scene_observations[i] for i in chosen], f"scene {key[0]}",
                             min_observed, min_eval, max_unobserved)
        if accepted is not None:
            found.append(accepted)
    return found


def observed_floor_scores(observed_floor: np.ndarray, scenes: Sequence[Hashable],
                          factor: int = SCORE_POOL_FACTOR) -> np.ndarray:
    """Similarity of every two observations from different scenes: the IoU of their
    observed floor F_obs, on maps area-pooled by ``factor``.

    With p_a the pooled F_obs (fraction of floor per block), |a & b| is estimated as
    sum(p_a * p_b), exact for blocks that are all floor or all non-floor in either map,
    and IoU = |a & b| / (|a| + |b| - |a & b|), all in one float32 matmul.

    Args:
        observed_floor: bool ``(n, H, W)``, H and W divisible by ``factor``.
        scenes: n hashable scene keys.
        factor: area-pooling factor (1: exact IoU).

    Returns:
        float32 ``(n, n)``: the IoU; ``-inf`` for a pair of one scene (the diagonal
        included) and for a pair whose observed floor does not overlap (so whose observed
        footprints O = V & ~U share no floor cell): neither may share a group.
    """
    # pooled a chunk at a time: a float32 copy of the whole stack would be 4x its size
    pooled = np.concatenate([area_pool(observed_floor[start:start + 64], factor)
                             .reshape(-1, observed_floor[0].size // factor ** 2)
                             for start in range(0, len(observed_floor), 64)])
    intersection = pooled @ pooled.T
    area = np.diag(intersection).copy()
    union = area[:, None] + area[None, :] - intersection
    scores = np.full(intersection.shape, -np.inf, dtype=np.float32)
    overlap = intersection > 0
    np.divide(intersection, union, out=scores, where=overlap)
    numbers: dict[Hashable, int] = {}
    scene = np.array([numbers.setdefault(key, len(numbers)) for key in scenes])
    scores[scene[:, None] == scene[None, :]] = -np.inf
    return scores


def _select_across_scenes(observations: Sequence[Observation], size: int, groups: int,
                          min_observed: int, min_eval: int, max_unobserved: float | None,
                          pool: int) -> list[tuple[str, ...]]:
    """``select_groups(scope="all")``: structurally similar rooms from distinct scenes.

    1. **Candidates**: the first ``pool`` observations in order, on the grid of the first
       (others left out). An observation without a :func:`scene_key` counts as a scene of
       its own.
    2. **Scores**: :func:`observed_floor_scores` (pooled F_obs IoU; ``-inf`` within a
       scene or without overlap).
    3. **Greedy run**: :func:`greedy_group` on the scores of the candidates still free: the
       best pair, then the observation with the highest mean score; ``-inf`` keeps a
       second observation of a chosen scene out.
    4. **Accept or retry**: a group accepted by :func:`_usable` is kept and every
       observation of its scenes leaves the candidates, so later groups come from other
       rooms. After a rejected group, the score of its seed pair becomes ``-inf`` (the two
       never share a group) and the run is repeated from the next best pair, at most
       :data:`MAX_ATTEMPTS` rejected runs in a row.
    """
    candidates: list[int] = []
    keys: list[Hashable] = []
    maps: list[np.ndarray] = []
    shape: tuple[int, ...] | None = None
    for index in range(min(pool, len(observations))):
        observation = observations[index]
        shape = observation.floor.shape if shape is None else shape
        if observation.floor.shape != shape:
            continue
        candidates.append(index)
        keys.append(scene_key(observation) or ("", observation.obs_id))
        maps.append(observation.observed_floor)
    if len(candidates) < size or shape is None:
        return []
    factor = math.gcd(SCORE_POOL_FACTOR, *shape)
    scores = observed_floor_scores(np.stack(maps), keys, factor)
    found: list[tuple[str, ...]] = []
    attempts = 0
    while len(found) < groups and attempts < MAX_ATTEMPTS:
        chosen = greedy_group(scores, size)
        if chosen is None:
            break
        group = [observations[candidates[i]] for i in chosen]
        accepted = _accepted(group, f"group of {', '.join(obs.obs_id for obs in group)}",
                             min_observed, min_eval, max_unobserved)
        if accepted is None:
            first, second = chosen[:2]
            scores[first, second] = scores[second, first] = -np.inf
            attempts += 1
            continue
        found.append(accepted)
        attempts = 0
        used = {keys[i] for i in chosen}
        leaving = np.array([key in used for key in keys])
        scores[leaving, :] = -np.inf
        scores[:, leaving] = -np.inf
    return found


# --------------------------------------------------------------------------- files


def safe_label(label: str) -> str:
    """A method label as a folder name: runs of other than ``[A-Za-z0-9_.-]`` become
    ``_`` (``"unet (run1)"`` -> ``"unet_run1"``)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_.")
    return safe or "method"


def case_path(out: str | Path, name: str) -> Path:
    return Path(out) / CASES_DIR / f"{name}.npz"


def samples_path(out: str | Path, label: str, name: str) -> Path:
    return Path(out) / SAMPLES_DIR / safe_label(label) / f"{name}.npz"


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    atomic_write(path, lambda stream: np.savez_compressed(stream, **arrays))


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FlatLandsDataError(path, "no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise FlatLandsDataError(path, f"cannot read the file ({error})") from error


def save_case(out: str | Path, case: MultiSolutionCase) -> Path:
    """Write ``OUT/cases/<name>.npz`` atomically."""
    path = case_path(out, case.name)
    _write_npz(path, observed_floor=case.observed_floor, valid=case.valid,
               unobserved=case.unobserved, disagreement=case.disagreement,
               solutions=case.solutions, obs_ids=np.array(case.obs_ids, dtype=str))
    return path


def load_case(out: str | Path, name: str) -> MultiSolutionCase:
    """Read ``OUT/cases/<name>.npz`` back.

    Raises:
        FlatLandsDataError: missing or unreadable file, or a key missing.
    """
    path = case_path(out, name)
    data = _read_npz(path)
    try:
        return MultiSolutionCase(
            name=name, obs_ids=tuple(str(v) for v in data["obs_ids"]),
            observed_floor=data["observed_floor"].astype(bool), valid=data["valid"].astype(bool),
            unobserved=data["unobserved"].astype(bool),
            disagreement=data["disagreement"].astype(bool),
            solutions=data["solutions"].astype(bool))
    except KeyError as error:
        raise FlatLandsDataError(path, f"missing array {error}") from None


def load_samples(out: str | Path, label: str, name: str) -> np.ndarray:
    """The samples of method ``label`` on case ``name``, bool ``(K, H, W)``."""
    path = samples_path(out, label, name)
    data = _read_npz(path)
    if "samples" not in data:
        raise FlatLandsDataError(path, "missing array 'samples'")
    return data["samples"].astype(bool)


def _same_case(first: MultiSolutionCase, second: MultiSolutionCase) -> bool:
    return first.obs_ids == second.obs_ids and all(
        np.array_equal(getattr(first, key), getattr(second, key))
        for key in ("observed_floor", "valid", "unobserved", "disagreement", "solutions"))


def _store_case(out: Path, case: MultiSolutionCase) -> None:
    """Write the case, or check that the one already in ``OUT`` is the same."""
    if case_path(out, case.name).exists():
        if not _same_case(load_case(out, case.name), case):
            raise FlatLandsDataError(case_path(out, case.name), "holds a different case under "
                                     f"the name {case.name} (from {', '.join(case.obs_ids)}): "
                                     "use another output folder")
        return
    save_case(out, case)


def _case_samples(out: Path, label: str, method: CompletionMethod, case: MultiSolutionCase,
                  samples: int, seed: int) -> np.ndarray:
    """The method's bool ``(K, H, W)`` samples on the case: read back when written before
    with the same K and seed, else drawn and written."""
    path = samples_path(out, label, case.name)
    case_seed = observation_seed(seed, case.name)
    if path.exists():
        data = _read_npz(path)
        stored = data.get("samples")
        if stored is None or stored.shape != (samples, *case.valid.shape) or int(
                data.get("seed", -1)) != case_seed:
            raise FlatLandsDataError(path, f"holds samples of another run (expected K = "
                                     f"{samples} and seed {seed}): use another output folder")
        return stored.astype(bool)
    drawn = method.complete(case.observed_floor[None], case.unobserved[None], samples,
                            [case_seed])[0]
    _write_npz(path, samples=np.ascontiguousarray(drawn), seed=np.int64(case_seed))
    return drawn


# --------------------------------------------------------------------------- the study


def method_samples(method: CompletionMethod, samples: int) -> int:
    """K used for a method: ``samples`` for a stochastic one, 1 for a deterministic one."""
    return samples if type(method).stochastic else 1


def case_summary(case: MultiSolutionCase) -> dict[str, Any]:
    """The JSON entry of a case: name, obs ids, sizes, range of the off-diagonal pairwise
    solution IoU on M_eval."""
    iou = case.pairwise_iou()
    off_diagonal = iou[~np.eye(len(case.obs_ids), dtype=bool)]
    return {"name": case.name, "obs_ids": list(case.obs_ids), **case.sizes(),
            "pairwise_iou_min": float(off_diagonal.min()),
            "pairwise_iou_max": float(off_diagonal.max())}


def _check_methods(methods: Sequence[tuple[str, CompletionMethod]]) -> None:
    if not methods:
        raise ValueError("give at least one method")
    folders: dict[str, str] = {}
    for label, _ in methods:
        folder = safe_label(label)
        if folder in folders:
            raise FlatLandsDataError(f"method {label}", f"its samples folder {folder!r} is also "
                                     f"that of {folders[folder]!r}: give distinct labels")
        folders[folder] = label


def run_study(cases: Sequence[MultiSolutionCase],
              methods: Sequence[tuple[str, CompletionMethod]], out: str | Path,
              samples: int = 4, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Complete every case with every method, score it and write ``OUT`` (module doc).

    Args:
        cases: the cases (distinct names).
        methods: ``(label, method)`` pairs; a method whose class is not ``stochastic``
            draws K = 1 sample, the others K = ``samples``. Case ``c`` is sampled with seed
            ``observation_seed(seed, c.name)``.
        out: output folder.
        samples: K of the stochastic methods, >= 1.
        seed: run seed.
        progress: show a progress bar.

    Returns:
        the summary written to ``OUT/multi_solution.json``: ``cases`` (:func:`case_summary`
        each), ``methods`` (per label: ``samples`` K and ``[mean, std]`` over cases of each
        metric), ``rows`` (the CSV rows), ``samples``, ``seed``, ``threshold``.

    Raises:
        FlatLandsDataError: ``OUT`` holds another case or other samples under the same
            names, or two labels share a samples folder.
    """
    if samples < 1:
        raise ValueError(f"samples (K) must be >= 1, got {samples}")
    names = [case.name for case in cases]
    if not cases or len(set(names)) != len(names):
        raise ValueError(f"give at least one case, with distinct names; got {names}")
    _check_methods(methods)
    out = Path(out)
    for case in cases:
        _store_case(out, case)
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(cases) * len(methods), desc="multi-solution", unit="run",
               disable=not progress)
    for case in cases:
        for label, method in methods:
            k = method_samples(method, samples)
            drawn = _case_samples(out, label, method, case, k, seed)
            scores = multi_solution(drawn, case.solutions, case.eval_mask, COVERAGE_THRESHOLD)
            rows.append({"case": case.name, "method": label, "K": k, **scores})
            bar.update(1)
    bar.close()
    summary = {
        "samples": samples, "seed": seed, "threshold": COVERAGE_THRESHOLD,
        "cases": [case_summary(case) for case in cases],
        "methods": [_method_summary(label, method_samples(method, samples),
                                    [r for r in rows if r["method"] == label])
                    for label, method in methods],
        "rows": rows,
    }
    atomic_write_text(out / CSV_FILE, _csv_text(rows))
    atomic_write_json(out / JSON_FILE, summary)
    atomic_write_text(out / MARKDOWN_FILE, render_study(summary))
    return summary


def _method_summary(label: str, k: int, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {"method": label, "samples": k, "n": len(rows),
            **{name: list(mean_std([r[name] for r in rows])) for name in METRICS}}


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    return csv_text(CSV_COLUMNS, rows)


def load_study(out: str | Path) -> dict[str, Any]:
    """Read ``OUT/multi_solution.json`` back (the summary :func:`run_study` returned).

    Raises:
        FlatLandsDataError: missing file or broken JSON.
    """
    path = Path(out) / JSON_FILE
    if not path.is_file():
        raise FlatLandsDataError(path, "no multi_solution.json: not a finished "
                                 "`flatlands multisolution` output")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise FlatLandsDataError(path, f"broken JSON: {error}") from error


# --------------------------------------------------------------------------- the table


def render_study(summary: dict[str, Any]) -> str:
    """``multi_solution.md``: one line per case with its sizes, then the paper's table
    (Method | K | d_p→g | d_g→p | d_sym | Cov. | Div.), mean ± std over cases when there
    are several; K = 1 rows show "–" for diversity."""
    cases = summary["cases"]
    several = len(cases) > 1
    lines = ["# Multi-solution study", "",
             f"{len(cases)} synthetic case(s); coverage threshold d < "
             f"{summary.get('threshold', COVERAGE_THRESHOLD)}; K = {summary['samples']} for "
             f"stochastic methods, 1 for deterministic ones; seed {summary['seed']}.", ""]
    for case in cases:
        lines.append(
            f"- {case['name']} ({len(case['obs_ids'])} solutions: "
            f"{', '.join(case['obs_ids'])}): |F_obs| = {case['n_observed']}, "
            f"|V| = {case['n_valid']}, |M_eval| = {case['n_eval']}, "
            f"|Δ_d| = {case['n_disagreement']}; pairwise IoU of the solutions on M_eval "
            f"{case['pairwise_iou_min']:.3f}–{case['pairwise_iou_max']:.3f}")
    header = ["Method", "K", *(METRIC_HEADERS[name] for name in METRICS)]
    lines += ["", "| " + " | ".join(header) + " |",
              "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for method in summary["methods"]:
        cells = [method["method"], str(method["samples"])]
        for name in METRICS:
            if name == "diversity" and method["samples"] == 1:
                cells.append("–")
            else:
                digits = 2 if name == "coverage" else 3
                cells.append(format_stat(method[name], digits, spread=several))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = [
    "CSV_COLUMNS",
    "METRICS",
    "MultiSolutionCase",
    "as_observation",
    "build_case",
    "case_summary",
    "check_case",
    "floor_iou_matrix",
    "greedy_group",
    "load_case",
    "load_samples",
    "load_study",
    "method_samples",
    "observed_floor_scores",
    "render_study",
    "run_study",
    "safe_label",
    "save_case",
    "scene_key",
    "select_groups",
    "unobserved_fraction",
]
