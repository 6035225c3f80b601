"""The paper's tables from per-observation records: a summary dict per method and
Markdown tables with one row per method (one method is the one-row case).

Statistics are mean and population std over observations (NaN ignored). For K > 1 the
fidelity, per-tier and hard-subset tables report the oracle best-of-K sample (the
best-IoU sample's UMR, IoU, F1), as the paper does; the first-sample table reports the
first sample of every method.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from flatlands.evaluation import calibration
from flatlands.evaluation.scoring import PATH_COLUMNS
from flatlands.files import format_stat
from flatlands.metrics import mean_std

Record = dict[str, Any]
Stat = list[float]  # [mean, std]

GROUPS: tuple[str, ...] = ("ID", "OOD")
TIERS: tuple[tuple[str, str], ...] = (
    ("easy", "ID"), ("easy", "OOD"), ("learnable", "ID"), ("learnable", "OOD"),
)


def _stat(records: Sequence[Record], column: str) -> Stat:
    values = np.array([r[column] for r in records], dtype=np.float64)
    mean, std = mean_std(values)
    return [mean, std]


def _group(records: Sequence[Record], group: str) -> list[Record]:
    return [r for r in records if bool(r["ood"]) == (group == "OOD")]


def _fidelity(records: Sequence[Record], best: bool) -> dict[str, Any]:
    suffix = "_best" if best else ""
    return {"n": len(records),
            **{name: _stat(records, name + suffix) for name in ("umr", "iou", "f1")}}


def _stochastic(records: Sequence[Record]) -> dict[str, Any]:
    return {"n": len(records),
            **{name: _stat(records, name) for name in ("mes", "iou_mean", "iou_best", "var")}}


def _k_curve(records: Sequence[Record], samples: int) -> list[Stat]:
    if not records:
        return [[float("nan"), float("nan")] for _ in range(samples)]
    curve = np.array([r["best_of_k"] for r in records], dtype=np.float64)
    return [list(mean_std(curve[:, k])) for k in range(curve.shape[1])]


def summarize(records: Sequence[Record], method: str, samples: int) -> dict[str, Any]:
    """Aggregate per-observation records into every table of the paper for one method.

    Args:
        records: per-observation dicts from :func:`flatlands.evaluation.scoring.score_batch`.
        method: the row label.
        samples: K.
    """
    best = samples > 1
    hard = [r for r in records if r["hard"]]
    sources = sorted({r["source"] for r in records})
    return {
        "method": method,
        "samples": samples,
        "n": len(records),
        "n_id": len(_group(records, "ID")),
        "n_ood": len(_group(records, "OOD")),
        "fidelity": {g: _fidelity(_group(records, g), best) for g in GROUPS},
        "stochastic": {g: _stochastic(_group(records, g)) for g in GROUPS},
        "first_sample": {**_fidelity(records, best=False),
                         "iou_mean": _stat(records, "iou_mean"), "mes": _stat(records, "mes")},
        "tiers": {
            f"{tier}-{g}": {
                **_fidelity(subset, best), **_stochastic(subset),
            }
            for tier, g in TIERS
            for subset in [[r for r in _group(records, g) if r["tier"] == tier]]
        },
        "sources": {
            source: {**_fidelity(subset, best), **_stochastic(subset),
                     "ood": int(any(r["ood"] for r in subset))}
            for source in sources
            for subset in [[r for r in records if r["source"] == source]]
        },
        "hard": {
            **_fidelity(hard, best), **_stochastic(hard),
            "n_id": len(_group(hard, "ID")), "n_ood": len(_group(hard, "OOD")),
            "r_cond": _stat(hard, "r_cond"), "floor_prevalence": _stat(hard, "floor_prevalence"),
        },
        "k_sensitivity": {g: _k_curve(_group(records, g), samples) for g in GROUPS},
        "boundary": {
            "var_interior": _stat(records, "var_interior"),
            "var_boundary": _stat(records, "var_boundary"),
        },
        **({"calibration": {column: _stat(records, column) for column in
                            ("free_precision", "free_recall")}}
           if records and "free_precision" in records[0] else {}),
        **({"probability": calibration.summary(records)}
           if records and "pbin" in records[0] else {}),
        **({"paths": {column: _stat(records, column) for column in PATH_COLUMNS
                      if all(column in r for r in records)}}
           if records and "path_feasible" in records[0] else {}),
    }


# --- Markdown -------------------------------------------------------------------------------

CURVE_THRESHOLDS: tuple[float, ...] = (0.5, 0.8, 0.95, 1.0)
"""Thresholds of the free-space curve shown in the tables (all of them are in the summary)."""


def _path_cells(summary: dict[str, Any]) -> list[str]:
    """The path-feasibility row's cells; an en dash for the free-cell planning an evaluation
    written before it lacks."""
    paths = summary["paths"]
    cells = [format_stat(paths[column]) if column in paths else "–" for column in PATH_COLUMNS]
    found, feasible = (paths.get(column, [math.nan])[0]
                       for column in ("path_found_free", "path_feasible_free"))
    trust = feasible / found if found > 0 else math.nan
    return [*cells, "–" if math.isnan(trust) else f"{trust:.3f}"]


def _curve_cells(summary: dict[str, Any]) -> list[str]:
    block = summary["probability"]
    points = {point["threshold"]: point for point in block["free_curve"]}

    def pair(point: dict[str, float]) -> str:
        if not np.isfinite(point["precision"]):
            return "–"
        return f"{point['precision']:.3f} / {point['recall']:.3f}"

    best = block["recall_at_precision"]
    reach = "–" if not np.isfinite(best["recall"]) else (
        f"{best['recall']:.3f} (t = {best['threshold']})")
    ece = block["reliability"]["ece"]
    return ["–" if not np.isfinite(ece) else f"{ece:.3f}",
            *[pair(points[t]) for t in CURVE_THRESHOLDS], reach]


def _sci(stat: Stat) -> str:
    return "–" if not np.isfinite(stat[0]) else f"{stat[0]:.2e}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _rows(summaries: Sequence[dict[str, Any]],
          cells: Callable[[dict[str, Any]], list[str]]) -> list[list[str]]:
    return [[s["method"], str(s["samples"]), *cells(s)] for s in summaries]


def render_tables(summaries: Sequence[dict[str, Any]]) -> str:
    """All tables as Markdown, one row per method summary."""
    parts: list[str] = ["# FlatLands evaluation", "", observation_counts(summaries), ""]
    for title, text in table_sections(summaries):
        parts.extend([f"## {title}", "", text, ""])
    return "\n".join(parts)


def observation_counts(summaries: Sequence[dict[str, Any]]) -> str:
    """One line: N (ID, OOD) per method."""
    if not summaries:
        raise ValueError("no summaries to render")
    counts = ", ".join(f"{s['method']}: N = {s['n']} (ID {s['n_id']}, OOD {s['n_ood']})"
                       for s in summaries)
    return f"Observations — {counts}."


def table_sections(summaries: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """The paper's tables as ``(title, Markdown note + table)`` pairs, one row per method."""
    if not summaries:
        raise ValueError("no summaries to render")
    sections: list[tuple[str, str]] = []

    def section(title: str, note: str, header: Sequence[str], rows: list[list[str]]) -> None:
        sections.append((title, f"{note}\n\n{_table(header, rows)}"))

    metric_heads = ["UMR ↓", "IoU ↑", "F1 ↑"]
    section(
        "Fidelity", "Mean ± std on M_eval; methods with K > 1 report the oracle best-of-K sample.",
        ["Method", "K", *[f"{g} {m}" for g in GROUPS for m in metric_heads]],
        _rows(summaries, lambda s: [format_stat(s["fidelity"][g][m]) for g in GROUPS
                                    for m in ("umr", "iou", "f1")]),
    )
    section(
        "Stochastic calibration", "MES: masked energy score; IoU_m: mean-of-K IoU; "
        "Var: mean per-cell variance on M_eval.",
        ["Method", "K", *[f"{g} {m}" for g in GROUPS for m in ("MES ↓", "IoU_m ↑", "Var")]],
        _rows(summaries, lambda s: [format_stat(s["stochastic"][g][m]) for g in GROUPS
                                    for m in ("mes", "iou_mean", "var")]),
    )
    section(
        "First-sample fidelity", "All test observations; the first sample of every method.",
        ["Method", "K", *metric_heads, "IoU_m ↑", "MES ↓"],
        _rows(summaries, lambda s: [format_stat(s["first_sample"][m], spread=False)
                                    for m in ("umr", "iou", "f1", "iou_mean", "mes")]),
    )
    tier_names = [f"{t}-{g}" for t, g in TIERS]
    sizes = "; ".join(f"{name} N = {summaries[0]['tiers'][name]['n']}" for name in tier_names)
    section(
        "Per tier: fidelity", f"Easy: r_cond > 0.20; Learnable: 0.10 <= r_cond <= 0.20. {sizes}.",
        ["Method", "K", *[f"{name} {m}" for name in tier_names for m in ("IoU ↑", "F1 ↑")]],
        _rows(summaries, lambda s: [format_stat(s["tiers"][name][m], spread=False)
                                    for name in tier_names for m in ("iou", "f1")]),
    )
    section(
        "Per tier: stochastic calibration", "MES, best-of-K IoU and Var per tier.",
        ["Method", "K", *[f"{name} {m}" for name in tier_names
                          for m in ("MES ↓", "IoU_b ↑", "Var")]],
        _rows(summaries, lambda s: [format_stat(s["tiers"][name][m], spread=False)
                                    for name in tier_names
                                    for m in ("mes", "iou_best", "var")]),
    )
    sources = sorted({name for s in summaries for name in s["sources"]})
    source_rows = []
    for s in summaries:
        for name in sources:
            entry = s["sources"].get(name)
            if entry is None:
                continue
            source_rows.append([
                s["method"], str(s["samples"]), name + (" (OOD)" if entry["ood"] else ""),
                str(entry["n"]),
                *[format_stat(entry[m]) for m in ("umr", "iou", "f1", "mes", "iou_mean", "var")],
            ])
    sections.append((
        "Per source data set", "Fidelity (best-of-K for K > 1) and stochastic summary.\n\n"
        + _table(["Method", "K", "Source", "N", *metric_heads, "MES ↓", "IoU_m ↑", "Var"],
                 source_rows)))
    hard = summaries[0]["hard"]
    section(
        "Hard subset",
        f"r_cond <= 0.20 and floor prevalence < 0.50: N = {hard['n']} (ID {hard['n_id']}, "
        f"OOD {hard['n_ood']}), mean r_cond {format_stat(hard['r_cond'], spread=False)}, "
        f"mean floor prevalence {format_stat(hard['floor_prevalence'], spread=False)}.",
        ["Method", "K", *metric_heads, "MES ↓", "IoU_b ↑", "IoU_m ↑", "Var"],
        _rows(summaries, lambda s: [format_stat(s["hard"][m]) for m in
                                    ("umr", "iou", "f1", "mes", "iou_best", "iou_mean", "var")]),
    )
    max_k = max(s["samples"] for s in summaries)
    k_rows = []
    for s in summaries:
        for g in GROUPS:
            curve = s["k_sensitivity"][g]
            k_rows.append([s["method"], g, *[format_stat(curve[k]) if k < len(curve) else "–"
                                            for k in range(max_k)]])
    sections.append((
        "K-sensitivity", "Best-of-k IoU over the first k samples.\n\n"
        + _table(["Method", "Split", *[f"k = {k + 1}" for k in range(max_k)]], k_rows)))

    def boundary_cells(s: dict[str, Any]) -> list[str]:
        interior, edge = s["boundary"]["var_interior"], s["boundary"]["var_boundary"]
        ratio = edge[0] / interior[0] if interior[0] > 0 else float("nan")
        return [_sci(interior), _sci(edge), "–" if not np.isfinite(ratio) else f"{ratio:.1f}×"]

    if all("calibration" in s for s in summaries):
        section(
            "Free-space calibration",
            "On M_eval: of the cells marked free (P(floor) >= 0.8, or the threshold the row "
            "names, and, K > 1, every sample floor; P the samples' mean or a deterministic "
            "model's own probability) the "
            "share truly floor (precision: the planner's safety), and of the truly free "
            "cells the share marked free (recall: its reach). Mean ± std over observations.",
            ["Method", "K", "free precision ↑", "free recall ↑"],
            _rows(summaries, lambda s: [format_stat(s["calibration"][m]) for m in (
                "free_precision", "free_recall")]),
        )
    if all("probability" in s for s in summaries):
        section(
            "Free-space curve",
            "P(floor) on M_eval pooled over every observation's cells: marking free each cell "
            "with P >= t, the share of marked cells truly floor (precision) and of truly "
            "floor cells marked (recall), as precision / recall; for a sampler P is the "
            "mean of its K samples, so P >= 1 is their agreement. The last column is the "
            f"highest recall at precision >= {calibration.TARGET_PRECISION} (its t). ECE: "
            "expected calibration error of P over the bins of the reliability diagram.",
            ["Method", "K", "ECE ↓", *[f"t = {t}" for t in CURVE_THRESHOLDS],
             f"recall at precision ≥ {calibration.TARGET_PRECISION}"],
            _rows(summaries, _curve_cells),
        )
    if all("paths" in s for s in summaries):
        section(
            "Path feasibility",
            "From the camera to goals on true floor in U & V (8-connected, no corner "
            "cutting, the robot's footprint free), planned on the first sample and on the "
            "cells the map marks free (as in the free-space calibration: the trinary map a "
            "planner gets): the share of goals with a path, the share whose "
            "path lies on true floor, a feasible path's length over the shortest in the "
            "truth, and of the paths found on the free cells the share feasible (the share "
            "of means: the planner's trust).",
            ["Method", "K", "goals", "found ↑", "feasible ↑", "length ratio",
             "free cells: found ↑", "feasible ↑", "length ratio", "feasible / found ↑"],
            _rows(summaries, _path_cells),
        )
    section(
        "Boundary variance", "Mean per-cell variance on the interior (>= 7 cells from GT "
        "non-floor) and boundary (within 7 cells of a floor edge) parts of U.",
        ["Method", "K", "Var interior", "Var boundary", "ratio"],
        _rows(summaries, boundary_cells),
    )
    return sections
