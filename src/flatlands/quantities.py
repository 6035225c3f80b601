"""Per-observation quantities and filters (SPEC §4): r_cond, prevalence, difficulty, tiers.

All functions are vectorised: maps are bool ``(N, H, W)`` (or ``(H, W)`` for one
observation) and results are float arrays ``(N,)`` (or scalars).
"""

from __future__ import annotations

import numpy as np

RELEASE_MIN_R_COND: float = 0.10
"""Canonical release keeps observations with r_cond >= 0.10."""

EASY_MIN_R_COND: float = 0.20
"""Easy tier: r_cond > 0.20 (both the upstream and the benchmark tiers)."""

UPSTREAM_MIN_LEARNABLE: float = 0.02
"""Upstream learnable tier starts at r_cond >= 0.02 (below: negligible)."""

HARD_MAX_R_COND: float = 0.20
HARD_MAX_PREVALENCE: float = 0.50


def _count(maps: np.ndarray) -> np.ndarray:
    return np.asarray(maps, bool).sum(axis=(-2, -1)).astype(np.float64)


def r_cond(observed_floor: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Conditional signal ratio |F_obs| / |F*| on the canonical canvas (0 where F* is empty)."""
    observed, total = _count(observed_floor), _count(floor)
    return np.divide(observed, total, out=np.zeros_like(observed), where=total > 0)


def floor_prevalence(floor: np.ndarray, eval_mask: np.ndarray) -> np.ndarray:
    """|F* & M_eval| / |M_eval| (0 where M_eval is empty)."""
    region = _count(eval_mask)
    floor_in = _count(np.logical_and(floor, eval_mask))
    return np.divide(floor_in, region, out=np.zeros_like(region), where=region > 0)


def difficulty(r: np.ndarray | float) -> np.ndarray:
    """Difficulty D = (1 - r) / r; infinite where r = 0."""
    r = np.asarray(r, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(r > 0, (1.0 - r) / np.where(r > 0, r, 1.0), np.inf)


def upstream_tier(r: np.ndarray | float) -> np.ndarray:
    """Upstream tiers: ``easy`` r > 0.20, ``learnable`` 0.02 <= r <= 0.20, else ``negligible``."""
    r = np.asarray(r, dtype=np.float64)
    return np.where(r > EASY_MIN_R_COND, "easy",
                    np.where(r >= UPSTREAM_MIN_LEARNABLE, "learnable", "negligible"))


def benchmark_tier(r: np.ndarray | float) -> np.ndarray:
    """Benchmark tiers of the canonical release: ``easy`` r > 0.20, ``learnable``
    0.10 <= r <= 0.20, and ``below_release`` for r < 0.10 (not in the canonical release)."""
    r = np.asarray(r, dtype=np.float64)
    return np.where(r > EASY_MIN_R_COND, "easy",
                    np.where(r >= RELEASE_MIN_R_COND, "learnable", "below_release"))


def is_hard(r: np.ndarray | float, prevalence: np.ndarray | float) -> np.ndarray:
    """Hard subset: r_cond <= 0.20 and floor prevalence < 0.50."""
    return (np.asarray(r) <= HARD_MAX_R_COND) & (np.asarray(prevalence) < HARD_MAX_PREVALENCE)
