"""Choosing the groups of a multi-solution study: views of one scene by floor IoU, or
structurally similar rooms across scenes by observed-floor IoU."""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution.case import DEFAULT_SIZE, MultiSolutionCase, build_case
from flatlands.grid import area_pool
from flatlands.metrics import (
    confusion_counts,
)
from flatlands.observation import Observation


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

