"""A study's result files: ``multi_solution.csv`` (one row per case x method),
``multi_solution.json`` (cases, per-method mean and std over cases, the rows) and
``multi_solution.md`` (the paper's table)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flatlands.errors import FlatLandsDataError
from flatlands.files import (
    atomic_write_json,
    atomic_write_text,
    csv_text,
    format_stat,
)
from flatlands.metrics import (
    COVERAGE_THRESHOLD,
    mean_std,
)

CSV_FILE = "multi_solution.csv"


JSON_FILE = "multi_solution.json"


MARKDOWN_FILE = "multi_solution.md"


METRICS: tuple[str, ...] = ("d_pg", "d_gp", "d_sym", "coverage", "diversity")
"""The distributional metrics, in table order."""


CSV_COLUMNS: tuple[str, ...] = ("case", "method", "K", *METRICS)


METRIC_HEADERS: dict[str, str] = {"d_pg": "d_p→g", "d_gp": "d_g→p", "d_sym": "d_sym ↓",
                                  "coverage": "Cov. ↑", "diversity": "Div. ↑"}


def method_summary(label: str, k: int, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {"method": label, "samples": k, "n": len(rows),
            **{name: list(mean_std([r[name] for r in rows])) for name in METRICS}}


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    return csv_text(CSV_COLUMNS, rows)


def write_study(out: str | Path, summary: dict[str, Any]) -> None:
    """Write the three result files of ``summary`` (:func:`run_study`'s) into ``out``."""
    out = Path(out)
    atomic_write_text(out / CSV_FILE, _csv_text(summary["rows"]))
    atomic_write_json(out / JSON_FILE, summary)
    atomic_write_text(out / MARKDOWN_FILE, render_study(summary))


def load_study(out: str | Path) -> dict[str, Any]:
    """Read ``OUT/multi_solution.json`` back (the summary
    :func:`flatlands.workflows.multi_solution.run_study` returned).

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

