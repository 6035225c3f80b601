"""The trajectory study's table of method means, as Markdown: one formatter for the study's
own ``trajectory_study.md`` and for the report, which reads ``trajectory_study.json``.

Studies written before the free-space scores (issue 16) have no ``free_precision``,
``free_recall``, ``recall_at_098``, ``found_free`` or ``feasible_free`` in their means;
their cells read an en dash.
"""

from __future__ import annotations

import math
from typing import Any

MISSING = "–"
"""A cell whose figure the study does not hold (or, for recall at precision 0.98, where no
point of the curve reaches it)."""

MEANS_HEADER = (
    "| method | K | scenes | final IoU, observed | final IoU, completed | frames saved | "
    "feasible paths, observed | feasible paths, completed | path length / shortest | "
    "paths on free cells, found / feasible | free precision / recall | recall at precision "
    "0.98 |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|")


def recall_cell(recall: float, threshold: float) -> str:
    """A table cell for a curve's recall at precision 0.98: ``0.123 (t = 0.99)``, or an en
    dash where no point reaches it."""
    return MISSING if math.isnan(recall) else f"{recall:.3f} (t = {threshold:g})"


def _pair_cell(means: dict[str, Any], first: str, second: str, spec: str) -> str:
    """``first / second`` of ``means`` in format ``spec``, or an en dash for an older study."""
    if second not in means:
        return MISSING
    return f"{means[first]:{spec}} / {means[second]:{spec}}"


def _recall_cell(means: dict[str, Any]) -> str:
    if "recall_at_098" not in means:
        return MISSING
    return recall_cell(means["recall_at_098"], means["threshold_at_098"])


def means_row(entry: dict[str, Any]) -> str:
    """One method's row: ``entry`` is a study's ``methods`` item (``method``, ``samples``,
    ``scenes``, ``means``)."""
    means = entry["means"]
    return (f"| {entry['method']} | {entry['samples']} | {len(entry['scenes'])} | "
            f"{means['final_iou']:.3f} | {means['final_iou_completed']:.3f} | "
            f"{means['frames_saved']:.0%} | {means['feasible_observed']:.0%} | "
            f"{means['feasible_completed']:.0%} | {means['length_ratio_completed']:.3f} | "
            f"{_pair_cell(means, 'found_free', 'feasible_free', '.0%')} | "
            f"{_pair_cell(means, 'free_precision', 'free_recall', '.3f')} | "
            f"{_recall_cell(means)} |")


def means_table(study: dict[str, Any]) -> str:
    """The methods' means of a study summary (``trajectory_study.json``'s content)."""
    return "\n".join([MEANS_HEADER, *(means_row(entry) for entry in study["methods"])])


__all__ = ["MEANS_HEADER", "MISSING", "means_row", "means_table", "recall_cell"]
