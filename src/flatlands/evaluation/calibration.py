"""How far a method's P(floor) can be trusted: probability histograms, the free-space
precision/recall curve and the reliability diagram's numbers (issue 16).

Every cell of M_eval = U & V falls into one probability bin (:data:`PROBABILITY_EDGES`):
bin ``i`` holds ``EDGES[i] <= P < EDGES[i + 1]``, and the last bin holds ``P >= 1`` (for a
sampler's mean of K samples: every sample floor). Per bin and observation :func:`histogram`
counts the cells, the truly floor cells among them and sums their P. Summed over a data set
these give, with no other pass over the maps:

- the reliability diagram: per bin the mean P against the share of cells truly floor, and
  the expected calibration error ``ECE = sum_i (n_i / n) |mean P_i - floor share_i|``;
- the free-space curve: marking free every cell with ``P >= EDGES[i]``, the share of marked
  cells truly floor (precision, the planner's safety) and of truly free cells marked
  (recall, its reach), pooled over cells (micro), one point per edge.

The curve's rule is ``P >= t`` alone. For a sampler's mean ``P >= 1`` is the samples'
agreement, so its last point is the agreement rule of ``flatlands complete``; for a
deterministic model (K = 1) agreement always holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

PROBABILITY_EDGES: tuple[float, ...] = (
    0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0,
)
"""Lower edges of the probability bins; finer near 1, where a planner's threshold lies."""

EDGE_TOLERANCE: float = 1e-6
"""P within this below an edge counts as on it (float32 rounding of k / K)."""

HISTOGRAM_KEYS: tuple[str, ...] = ("cells", "floor", "p_sum")
"""Per-bin quantities of :func:`histogram` (cell count, truly floor count, sum of P)."""

TARGET_PRECISION: float = 0.98
"""Issue 16's free precision target (:func:`recall_at_precision`)."""


def histogram_columns() -> list[str]:
    """The per-observation CSV columns of the histogram: ``pbin<i>_<key>``."""
    return [f"pbin{i:02d}_{key}" for key in HISTOGRAM_KEYS
            for i in range(len(PROBABILITY_EDGES))]


def histogram(probability: np.ndarray, floor: np.ndarray, region: np.ndarray
              ) -> dict[str, np.ndarray]:
    """Per-observation probability histograms on ``region``.

    Args:
        probability: float ``(N, H, W)`` P(floor) in [0, 1].
        floor: bool ``(N, H, W)`` the truth F*; region: bool ``(N, H, W)`` (M_eval).

    Returns:
        ``"cells"`` and ``"floor"`` int64 ``(N, B)``, ``"p_sum"`` float64 ``(N, B)``, with
        ``B = len(PROBABILITY_EDGES)``.
    """
    bins = len(PROBABILITY_EDGES)
    count = probability.shape[0]
    # the tolerance keeps a float32 k / K on its edge (float32(0.7) < 0.7) in the upper bin
    index = np.searchsorted(np.asarray(PROBABILITY_EDGES), probability + EDGE_TOLERANCE,
                            side="right") - 1
    index = np.clip(index, 0, bins - 1)
    # one bincount over (observation, bin) pairs of the region's cells
    flat = (np.arange(count)[:, None, None] * bins + index)[region]
    size = count * bins
    cells = np.bincount(flat, minlength=size)
    floors = np.bincount(flat, weights=floor[region], minlength=size)
    p_sum = np.bincount(flat, weights=probability[region].astype(np.float64), minlength=size)
    return {"cells": cells.reshape(count, bins).astype(np.int64),
            "floor": np.rint(floors).reshape(count, bins).astype(np.int64),
            "p_sum": p_sum.reshape(count, bins)}


def pooled(records: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray] | None:
    """The histograms of ``records`` summed (``"cells"``, ``"floor"``, ``"p_sum"``, each
    float64 ``(B,)``), or None when the records carry none."""
    if not records or "pbin" not in records[0]:
        return None
    return {key: np.sum([np.asarray(r["pbin"][key], dtype=np.float64) for r in records],
                        axis=0)
            for key in HISTOGRAM_KEYS}


def free_curve(total: Mapping[str, np.ndarray]) -> list[dict[str, float]]:
    """Micro precision and recall of ``P >= t`` for each ``t`` of :data:`PROBABILITY_EDGES`
    (NaN precision where nothing is marked, NaN recall where nothing is floor)."""
    marked = np.cumsum(total["cells"][::-1])[::-1]
    correct = np.cumsum(total["floor"][::-1])[::-1]
    floor = float(total["floor"].sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        precision = np.where(marked > 0, correct / marked, np.nan)
    recall = correct / floor if floor > 0 else np.full(len(marked), np.nan)
    return [{"threshold": t, "precision": float(p), "recall": float(r)}
            for t, p, r in zip(PROBABILITY_EDGES, precision, recall, strict=True)]


def recall_at_precision(curve: Sequence[Mapping[str, float]],
                        precision: float = TARGET_PRECISION) -> dict[str, float]:
    """The curve's point of highest recall whose precision is at least ``precision``
    (``{"threshold", "precision", "recall"}``; NaN values where no point reaches it)."""
    reaching = [p for p in curve if np.isfinite(p["precision"]) and p["precision"] >= precision]
    if not reaching:
        return {"threshold": float("nan"), "precision": float("nan"), "recall": float("nan")}
    return dict(max(reaching, key=lambda p: (p["recall"], -p["threshold"])))


def reliability(total: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The reliability diagram's numbers: per bin the mean P, the share truly floor and the
    cell count (NaN in empty bins), and the expected calibration error ``"ece"``."""
    cells = total["cells"]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_p = np.where(cells > 0, total["p_sum"] / cells, np.nan)
        share = np.where(cells > 0, total["floor"] / cells, np.nan)
    used = cells > 0
    ece = (float(np.sum(cells[used] * np.abs(mean_p[used] - share[used])) / cells.sum())
           if used.any() else float("nan"))
    return {"edges": list(PROBABILITY_EDGES), "mean_p": mean_p.tolist(),
            "floor_share": share.tolist(), "cells": cells.tolist(), "ece": ece}


def summary(records: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The summary's ``"probability"`` block: ``reliability``, ``free_curve`` and
    ``recall_at_precision`` (at :data:`TARGET_PRECISION`), or None without histograms."""
    total = pooled(records)
    if total is None:
        return None
    curve = free_curve(total)
    return {"reliability": reliability(total), "free_curve": curve,
            "recall_at_precision": {"precision": TARGET_PRECISION,
                                    **recall_at_precision(curve)}}


__all__ = [
    "EDGE_TOLERANCE",
    "HISTOGRAM_KEYS",
    "PROBABILITY_EDGES",
    "TARGET_PRECISION",
    "free_curve",
    "histogram",
    "histogram_columns",
    "pooled",
    "recall_at_precision",
    "reliability",
    "summary",
]
