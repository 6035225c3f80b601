"""Print a results table from ``flatlands evaluate`` output folders.

One row per method, one column per evaluation; each cell is a metric of the folder
``COLUMN_PATTERN`` with ``{method}`` replaced by the row's method. With ``--baseline M``
each cell also gives the share of M's error (1 - IoU) the method removes, as the README's
zoo table does. A missing folder is a dash, so a table of methods not yet shipped still
prints.

Run::

    python benchmarks/reproduce/table.py --metric iou \\
        --column "proc open=work/evals/{method}/proc-open" \\
        --column "KTH open=work/evals/{method}/kth-open" \\
        --methods all_floor unet pconv_unet --baseline all_floor

Metrics: ``iou``, ``umr``, ``f1`` (first sample), ``iou_best``, ``mes``, ``var`` (over the
K samples), ``free_precision``, ``free_recall`` (free-space calibration), ``n``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

FIRST_SAMPLE = ("iou", "umr", "f1")
STOCHASTIC = ("iou_best", "mes", "var")
CALIBRATION = ("free_precision", "free_recall")
METRICS = (*FIRST_SAMPLE, *STOCHASTIC, *CALIBRATION, "n")


def metric(summary: dict[str, Any], name: str) -> float:
    """``name`` of an evaluate ``summary.json`` (the pooled mean over every observation)."""
    if name == "n":
        return float(summary["n"])
    if name in FIRST_SAMPLE:
        return _number(summary["first_sample"][name][0])
    if name in CALIBRATION:
        return _number(summary["calibration"][name][0])
    if name in STOCHASTIC:
        blocks = [summary["stochastic"][part] for part in ("ID", "OOD")
                  if summary["stochastic"][part]["n"]]
        total = sum(block["n"] for block in blocks)
        return sum(_number(block[name][0]) * block["n"] for block in blocks) / total
    raise ValueError(f"unknown metric {name!r} (one of {', '.join(METRICS)})")


def _number(value: Any) -> float:
    return math.nan if value is None else float(value)


def read_summary(folder: str | Path) -> dict[str, Any] | None:
    """The folder's ``summary.json``, or None when the evaluation is not there."""
    path = Path(folder) / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else None


def cell(value: float, baseline: float | None = None, decimals: int = 3) -> str:
    """``0.843`` or, against a baseline IoU, ``0.843 (11 %)`` (its error removed)."""
    if math.isnan(value):
        return "–"
    text = f"{value:.{decimals}f}"
    if baseline is not None and not math.isnan(baseline) and baseline < 1:
        text += f" ({round(100 * (value - baseline) / (1 - baseline))} %)"
    return text


def table(methods: list[str], columns: list[tuple[str, str]], name: str,
          baseline: str | None = None) -> str:
    """The Markdown table: rows ``methods``, columns ``(label, pattern)``."""
    lines = ["| method | " + " | ".join(label for label, _ in columns) + " |",
             "|---" * (len(columns) + 1) + "|"]
    for method in methods:
        cells = []
        for _, pattern in columns:
            summary = read_summary(pattern.format(method=method))
            if summary is None:
                cells.append("–")
                continue
            reference = None
            if baseline is not None and method != baseline:
                base = read_summary(pattern.format(method=baseline))
                reference = metric(base, name) if base is not None else None
            cells.append(cell(metric(summary, name), reference,
                              decimals=0 if name == "n" else 3))
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--metric", choices=METRICS, default="iou")
    parser.add_argument("--column", action="append", required=True, metavar="LABEL=PATTERN",
                        help="a column: its label and the evaluate folder, {method} for the row")
    parser.add_argument("--methods", nargs="+", required=True)
    parser.add_argument("--baseline", default=None,
                        help="method whose error (1 - IoU) the cells' share refers to")
    args = parser.parse_args()
    columns = []
    for item in args.column:
        label, separator, pattern = item.partition("=")
        if not separator or "{method}" not in pattern:
            parser.error(f"--column {item!r} is not LABEL=PATTERN with {{method}}")
        columns.append((label, pattern))
    print(table(args.methods, columns, args.metric, args.baseline))


if __name__ == "__main__":
    main()
