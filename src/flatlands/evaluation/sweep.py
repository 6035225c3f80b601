"""Sampler sweeps: one evaluation per guidance scale or step count, and one table.

``OUT/<parameter>_<value>/`` holds an ordinary ``flatlands evaluate`` output per value (each
resumable on its own); ``OUT/sweep.md`` and ``OUT/sweep.json`` gather them: per value the
best-of-K IoU (IoU_b), MES, mean-of-K IoU, Var and best-of-K UMR on the ID and OOD splits,
and the sampler's NFE per sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.evaluation.tables import GROUPS
from flatlands.files import atomic_write_json, atomic_write_text, format_stat, nan_to_none

SWEEP_PARAMETERS: tuple[str, ...] = ("guidance", "steps")
SWEEP_TABLE = "sweep.md"
SWEEP_JSON = "sweep.json"


def value_folder(out: str | Path, parameter: str, value: float | int) -> Path:
    """Where the evaluation of one sweep value goes: ``OUT/guidance_2`` or ``OUT/steps_25``."""
    return Path(out) / f"{parameter}_{value:g}"


def sweep(
    data: str | Path,
    method: str,
    checkpoint: str | None,
    parameter: str,
    values: Sequence[float | int],
    out: str | Path,
    *,
    samples: int = 4,
    seed: int = 0,
    fixed: dict[str, Any] | None = None,
    method_options: dict[str, Any] | None = None,
    **evaluate_options: Any,
) -> list[dict[str, Any]]:
    """Evaluate ``method`` once per value of ``parameter`` and write the sweep table.

    Args:
        data: release folder, zip or packed store.
        method, checkpoint: the sampler and its training run.
        parameter: ``guidance`` (scale s) or ``steps`` (sampler steps).
        values: the values to try (e.g. 0.5 1 2 3 5, or 5 10 25 50).
        out: sweep folder.
        samples, seed: K and the run seed (the same noise for every value).
        fixed: the other sampler option held fixed (e.g. ``{"steps": 50}``; None = default).
        method_options: more constructor options (``device``, ``batch_size``).
        **evaluate_options: passed to :func:`flatlands.evaluation.runner.evaluate`
            (``split``, ``limit``, ``batch_size``, ``ood_sources``, ``progress``, ...).

    Returns:
        one row per value: ``{"value", "nfe", "summary"}``.
    """
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"cannot sweep {parameter!r}; choose one of {SWEEP_PARAMETERS}")
    if not values:
        raise ValueError("no values to sweep")
    rows: list[dict[str, Any]] = []
    for value in values:
        options = {**(fixed or {}), **(method_options or {}), parameter: value}
        source = method_source(method, checkpoint, samples, seed, **options)
        summary = evaluate(data, source, value_folder(out, parameter, value),
                           **evaluate_options)
        rows.append({"value": value, "settings": source.method.settings(),
                     "nfe": getattr(source.method, "nfe", None), "summary": summary})
    write_sweep(rows, parameter, out)
    return rows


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
