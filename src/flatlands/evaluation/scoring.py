"""Score a batch of K-sample completions against its observations: one record per observation.

A record holds the observation's attributes (split, source, OOD flag, r_cond, floor
prevalence, difficulty, tier, hard-subset flag) and every per-observation metric the
paper's tables aggregate (SPEC §5).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flatlands import metrics
from flatlands.evaluation import calibration
from flatlands.observation import Observation
from flatlands.quantities import benchmark_tier, difficulty, floor_prevalence, is_hard, r_cond

BOUNDARY_RADIUS: int = 7
"""Boundary study radius r in cells (SPEC §5)."""

ATTRIBUTE_COLUMNS: tuple[str, ...] = (
    "obs_id", "split", "source", "ood", "r_cond", "floor_prevalence", "difficulty", "tier", "hard",
)
METRIC_COLUMNS: tuple[str, ...] = (
    "umr", "iou", "f1", "iou_best", "umr_best", "f1_best", "iou_mean", "mes", "var",
    "var_interior", "var_boundary",
)
"""Per-observation metrics: ``umr/iou/f1`` of the first sample, ``*_best`` of the
best-IoU sample (oracle best-of-K), the stochastic metrics, and the boundary study."""

CALIBRATION_COLUMNS: tuple[str, ...] = ("free_precision", "free_recall")
"""The planner's view of a map: of the cells of M_eval marked free (P(floor) >=
:data:`FREE_THRESHOLD` and, for K > 1, every sample floor) the share truly floor, and of
the truly free cells the share marked free."""

FREE_THRESHOLD: float = 0.8
"""The free threshold of the calibration columns (``flatlands complete``'s default)."""

PATH_COLUMNS: tuple[str, ...] = ("path_goals", "path_found", "path_feasible",
                                 "path_length_ratio", "path_found_free", "path_feasible_free",
                                 "path_length_ratio_free")
"""Path feasibility (:func:`path_records`), when asked for: planned on the first sample, and
(``*_free``) on the cells the map marks free (:func:`free_marked`, the trinary map's rule)."""

ROBOT_RADIUS_CELLS: int = 6
"""The robot's footprint around the camera cell, free in every planned map (0.23 m: the
robot stands there, though the camera never sees it)."""


def path_records(observations: Sequence[Observation], samples: np.ndarray, goals: int,
                 seed: int = 0, probability: np.ndarray | None = None,
                 free_threshold: float = FREE_THRESHOLD) -> list[dict[str, float]]:
    """Path feasibility (:data:`PATH_COLUMNS`) from the camera cell to up to ``goals`` goals
    drawn on true floor in U & V (seeded by ``(seed, obs_id)``), checked against F*
    (:func:`flatlands.planning.path_feasibility`); planned with the robot's footprint free
    on each observation's first completion, and (``*_free``) on the cells its map marks free
    (:func:`free_marked` of ``samples`` and ``probability`` at ``free_threshold``: what a
    planner given the trinary map may drive through)."""
    from flatlands.grid import CAMERA_CELL
    from flatlands.methods.base import observation_seed
    from flatlands.planning import path_feasibility, sample_goals

    rows, cols = np.indices(samples.shape[-2:])
    footprint = np.hypot(rows - CAMERA_CELL[0], cols - CAMERA_CELL[1]) <= ROBOT_RADIUS_CELLS
    free = free_marked(samples, probability, free_threshold)
    records = []
    for index, obs in enumerate(observations):
        rng = np.random.default_rng(observation_seed(seed, obs.obs_id))
        targets = sample_goals(obs.floor & obs.unobserved & obs.valid, goals, rng)
        record: dict[str, float] = {}
        for suffix, planned in (("", samples[index, 0]), ("_free", free[index])):
            result = path_feasibility(planned | footprint, obs.floor | footprint,
                                      CAMERA_CELL, targets)
            record.update({"path_goals": result.goals, f"path_found{suffix}": result.found,
                           f"path_feasible{suffix}": result.feasible,
                           f"path_length_ratio{suffix}": result.length_ratio})
        records.append(record)
    return records


def stack_evidence(observations: Sequence[Observation]) -> dict[str, np.ndarray]:
    """Stack the maps of a batch: bool ``(N, H, W)`` arrays keyed by map name."""
    return {
        name: np.stack([getattr(obs, name) for obs in observations])
        for name in ("floor", "valid", "observed_floor", "unobserved")
    }


def method_probability(samples: np.ndarray, probability: np.ndarray | None) -> np.ndarray:
    """P(floor) ``(N, H, W)``: ``probability`` when the method gives one, else the mean of the
    samples ``(N, K, H, W)`` as float32 (as the methods give it, so that scoring saved
    predictions gives what scoring the method did)."""
    if probability is None:
        return samples.mean(axis=1, dtype=np.float64).astype(np.float32)
    return np.asarray(probability)


def free_calibration(samples: np.ndarray, probability: np.ndarray | None, floor: np.ndarray,
                     region: np.ndarray, threshold: float = FREE_THRESHOLD
                     ) -> dict[str, np.ndarray]:
    """Per-observation ``free_precision`` and ``free_recall`` (:data:`CALIBRATION_COLUMNS`)
    on ``region``: float64 ``(N,)`` each, NaN where no cell is marked free (precision) or no
    cell is truly free (recall).

    Args:
        samples: bool ``(N, K, H, W)``; probability: float ``(N, H, W)`` P(floor), or None
            for the samples' mean.
    """
    return free_scores(free_marked(samples, probability, threshold), floor, region)


def free_marked(samples: np.ndarray, probability: np.ndarray | None,
                threshold: float = FREE_THRESHOLD) -> np.ndarray:
    """bool ``(N, H, W)``: the cells a map marks free, P(floor) >= ``threshold`` and, for
    K > 1, every sample floor (``flatlands complete``'s trinary rule; the observed cells
    carry their evidence, 1 on F_obs and 0 elsewhere, in the clamped samples).

    Args:
        samples: bool ``(N, K, H, W)``; probability: float ``(N, H, W)`` P(floor), or None
            for the samples' mean.
    """
    marked = method_probability(samples, probability) >= threshold
    if samples.shape[1] > 1:
        marked &= samples.all(axis=1)
    return marked


def free_scores(marked: np.ndarray, floor: np.ndarray, region: np.ndarray
                ) -> dict[str, np.ndarray]:
    """``free_precision`` and ``free_recall`` of the cells ``marked`` free on ``region``:
    float64 ``(N,)`` each, NaN where no cell is marked (precision) or truly free (recall).

    Args:
        marked, floor, region: bool ``(N, H, W)``: the cells a map marks free, the truth F*,
            the scored cells.
    """
    marked = marked & region
    truly = floor & region
    correct = (marked & truly).sum(axis=(1, 2)).astype(np.float64)
    marked_count = marked.sum(axis=(1, 2)).astype(np.float64)
    truly_count = truly.sum(axis=(1, 2)).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        precision = np.where(marked_count > 0, correct / marked_count, np.nan)
        recall = np.where(truly_count > 0, correct / truly_count, np.nan)
    return {"free_precision": precision, "free_recall": recall}


def score_batch(
    observations: Sequence[Observation], samples: np.ndarray, paths: int = 0,
    probability: np.ndarray | None = None, free_threshold: float = FREE_THRESHOLD,
) -> list[dict[str, Any]]:
    """Score K completions per observation.

    Args:
        observations: N observations (canonical grid).
        samples: bool ``(N, K, H, W)`` clamped completions, in the observations' order.
        paths: path-feasibility goals per observation (0: none; :func:`path_records`).
        probability: float ``(N, H, W)`` the method's floor probability (None: the samples'
            mean), for :data:`CALIBRATION_COLUMNS`.
        free_threshold: a cell is marked free from this P(floor) on (:func:`free_marked`),
            for :data:`CALIBRATION_COLUMNS` and the ``*_free`` path columns.

    Returns:
        N records (dicts) with :data:`ATTRIBUTE_COLUMNS`, :data:`METRIC_COLUMNS`,
        :data:`CALIBRATION_COLUMNS` (and :data:`PATH_COLUMNS` when ``paths``),
        ``best_of_k`` (list of K floats: best-of-k IoU over the first k samples) and
        ``pbin`` (P(floor)'s histogram on M_eval: :func:`calibration.histogram`, lists).
    """
    maps = stack_evidence(observations)
    region = maps["unobserved"] & maps["valid"]
    first = metrics.fidelity(samples[:, 0], maps["floor"], region)
    spread = metrics.stochastic(samples, maps["floor"], region)
    curve = metrics.best_of_k_curve(samples, maps["floor"], region)
    boundary = metrics.boundary_variance(
        samples, maps["floor"], maps["unobserved"], radius=BOUNDARY_RADIUS
    )
    ratio = r_cond(maps["observed_floor"], maps["floor"])
    p_floor = method_probability(samples, probability)
    prevalence = floor_prevalence(maps["floor"], region)
    values = {
        "r_cond": ratio,
        "floor_prevalence": prevalence,
        "difficulty": difficulty(ratio),
        "tier": benchmark_tier(ratio),
        "hard": is_hard(ratio, prevalence),
        "umr": first["umr"], "iou": first["iou"], "f1": first["f1"],
        "iou_best": spread["iou_best"], "umr_best": spread["umr_best"],
        "f1_best": spread["f1_best"], "iou_mean": spread["iou_mean"],
        "mes": spread["mes"], "var": spread["var"],
        "var_interior": boundary["var_interior"], "var_boundary": boundary["var_boundary"],
        **free_calibration(samples, p_floor, maps["floor"], region, free_threshold),
    }
    bins = calibration.histogram(p_floor, maps["floor"], region)
    records = []
    for i, obs in enumerate(observations):
        record: dict[str, Any] = {
            "obs_id": obs.obs_id, "split": obs.split or "", "source": obs.source,
            "ood": int(bool(obs.ood)),
        }
        for column, array in values.items():
            value = array[i]
            record[column] = value.item() if hasattr(value, "item") else value
        record["tier"] = str(values["tier"][i])
        record["hard"] = int(bool(values["hard"][i]))
        record["best_of_k"] = [float(v) for v in curve[i]]
        record["pbin"] = {key: bins[key][i].tolist() for key in calibration.HISTOGRAM_KEYS}
        records.append(record)
    if paths:
        extras = path_records(observations, samples, paths, probability=probability,
                              free_threshold=free_threshold)
        for record, extra in zip(records, extras, strict=True):
            record.update(extra)
    return records
