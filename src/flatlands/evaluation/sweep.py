"""Sampler sweep folders: one evaluation per guidance scale or step count, and one table
(:func:`flatlands.workflows.sweep.sweep` runs them).

``OUT/<parameter>_<value>/`` holds an ordinary ``flatlands evaluate`` output per value (each
resumable on its own); ``OUT/sweep.md`` and ``OUT/sweep.json`` gather them: per value the
best-of-K IoU (IoU_b), MES, mean-of-K IoU, Var and best-of-K UMR on the ID and OOD splits,
and the sampler's NFE per sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flatlands.evaluation.tables import GROUPS
from flatlands.files import atomic_write_json, atomic_write_text, format_stat, nan_to_none

SWEEP_PARAMETERS: tuple[str, ...] = ("guidance", "steps")
SWEEP_TABLE = "sweep.md"
SWEEP_JSON = "sweep.json"


def value_folder(out: str | Path, parameter: str, value: float | int) -> Path:
    """Where the evaluation of one sweep value goes: ``OUT/guidance_2`` or ``OUT/steps_25``."""
    return Path(out) / f"{parameter}_{value:g}"



def render_sweep(rows: Sequence[dict[str, Any]], parameter: str) -> str:
    """The sweep table as Markdown (one row per value)."""
    first = rows[0]["summary"]
    head = "s" if parameter == "guidance" else "steps"
    columns = [f"{g} {m}" for g in GROUPS for m in ("IoU_b ↑", "MES ↓", "IoU_m ↑", "Var",
                                                     "UMR_b ↓")]
    lines = [f"# {first['method'].split(' [')[0]}: {parameter} sweep", "",
             f"K = {first['samples']}; N = {first['n']} (ID {first['n_id']}, OOD "
             f"{first['n_ood']}); IoU_b and UMR_b: the oracle best-of-K sample.", "",
             "| " + " | ".join([head, "NFE / sample", *columns]) + " |",
             "|" + "|".join("---" for _ in range(len(columns) + 2)) + "|"]
    for row in rows:
        summary = row["summary"]
        cells = []
        for group in GROUPS:
            stochastic, fidelity = summary["stochastic"][group], summary["fidelity"][group]
            cells += [format_stat(stochastic["iou_best"]), format_stat(stochastic["mes"]),
                      format_stat(stochastic["iou_mean"]), format_stat(stochastic["var"]),
                      format_stat(fidelity["umr"])]
        nfe = "–" if row["nfe"] is None else str(row["nfe"])
        lines.append("| " + " | ".join([f"{row['value']:g}", nfe, *cells]) + " |")
    return "\n".join(lines) + "\n"


def write_sweep(rows: Sequence[dict[str, Any]], parameter: str, out: str | Path) -> None:
    """Write ``OUT/sweep.md`` and ``OUT/sweep.json``."""
    out = Path(out)
    atomic_write_text(out / SWEEP_TABLE, render_sweep(rows, parameter))
    atomic_write_json(out / SWEEP_JSON, nan_to_none(
        {"parameter": parameter, "rows": [
            {"value": row["value"], "settings": row["settings"], "nfe": row["nfe"],
             "folder": str(value_folder(out, parameter, row["value"])),
             "stochastic": row["summary"]["stochastic"],
             "fidelity": row["summary"]["fidelity"]} for row in rows]}))
