"""Build statistics: counts per stage, source and split, tiers, histograms, view coverage.

Computed from the per-scene markers of a finished build, so a sharded build's statistics
are those of the whole data set, and identical whatever ``--workers``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from flatlands.quantities import benchmark_tier

UNIT_BINS: list[float] = [round(0.05 * i, 2) for i in range(21)]
"""Histogram bin edges for ratios in [0, 1]."""

AREA_BINS_M2: list[float] = [0, 10, 20, 40, 80, 160, 320, 640, 1280, 1e9]
"""Histogram bin edges of scene floor area (m²); the last bin is open-ended."""


def _histogram(values: Sequence[float], edges: Sequence[float]) -> dict[str, list]:
    counts, _ = np.histogram(np.asarray(values, dtype=np.float64), bins=np.asarray(edges))
    return {"edges": [float(e) for e in edges], "counts": [int(c) for c in counts]}


def _describe(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"n": 0, "mean": float("nan"), "median": float("nan")}
    array = np.asarray(values, dtype=np.float64)
    return {"n": int(array.size), "mean": float(array.mean()), "median": float(np.median(array))}


def summarize_markers(markers: Sequence[dict[str, Any]], settings: dict[str, Any]
                      ) -> dict[str, Any]:
    """Aggregate the markers of a whole build into the statistics dict (JSON-able)."""
    stages: Counter[str] = Counter()
    scenes_by: Counter[str] = Counter()
    observations_by: Counter[str] = Counter()
    figures: list[dict[str, Any]] = []
    sources_of: list[str] = []
    areas: list[float] = []
    errors = []
    for marker in sorted(markers, key=lambda m: m["key"]):
        if marker["error"]:
            errors.append({"key": marker["key"], "error": marker["error"]})
            continue
        for scene in marker["scenes"]:
            stages.update(scene["counts"])
            scenes_by[f"{marker['source']}/{marker['split']}"] += 1
            observations_by[f"{marker['source']}/{marker['split']}"] += len(scene["observations"])
            areas.append(scene["floor_area_m2"])
            figures.extend(scene["observations"])
            sources_of.extend([marker["source"]] * len(scene["observations"]))
    r_cond = [f["r_cond"] for f in figures]
    tiers = Counter(str(t) for t in benchmark_tier(np.asarray(r_cond))) if figures else Counter()
    per_source = {}
    for source in sorted(set(sources_of)):
        chosen = [f for f, s in zip(figures, sources_of, strict=True) if s == source]
        per_source[source] = {
            name: _describe([f[name] for f in chosen])
            for name in ("valid_coverage", "floor_coverage", "observed_floor_coverage",
                         "r_cond", "floor_prevalence")
        }
    return {
        "settings": settings,
        "scene_specs": {"planned": len(markers), "failed": len(errors)},
        "failed": errors,
        "stages": dict(sorted(stages.items())),
        "scenes": dict(sorted(scenes_by.items())),
        "observations": dict(sorted(observations_by.items())),
        "total_observations": len(figures),
        "tiers": {name: tiers.get(name, 0) for name in ("easy", "learnable", "below_release")},
        "histograms": {
            "floor_prevalence": _histogram([f["floor_prevalence"] for f in figures], UNIT_BINS),
            "r_cond": _histogram(r_cond, UNIT_BINS),
            "scene_floor_area_m2": _histogram(areas, AREA_BINS_M2),
        },
        "view_coverage": per_source,
    }


def _bars(histogram: dict[str, list], width: int = 40) -> list[str]:
    counts, edges = histogram["counts"], histogram["edges"]
    peak = max(counts) if counts and max(counts) > 0 else 1
    lines = []
    for low, high, count in zip(edges[:-1], edges[1:], counts, strict=True):
        high_text = "inf" if high >= 1e9 else f"{high:g}"
        lines.append(f"| [{low:g}, {high_text}) | {count} | {'#' * round(width * count / peak)} |")
    return lines


def render_stats(stats: dict[str, Any]) -> str:
    """The statistics as a Markdown page."""
    total = stats["total_observations"]
    lines = ["# Build statistics", "",
             f"Observations: {total}; scene specs: {stats['scene_specs']['planned']} "
             f"({stats['scene_specs']['failed']} failed and skipped).", "",
             "## Stages (all scenes)", "", "| counter | value |", "|---|---|"]
    lines += [f"| {name} | {value} |" for name, value in stats["stages"].items()]
    lines += ["", "## Per source and split", "", "| source/split | scenes | observations |",
              "|---|---|---|"]
    for key in sorted(set(stats["scenes"]) | set(stats["observations"])):
        lines.append(f"| {key} | {stats['scenes'].get(key, 0)} | "
                     f"{stats['observations'].get(key, 0)} |")
    lines += ["", "## Tiers", "", "| tier | observations | share |", "|---|---|---|"]
    for name, count in stats["tiers"].items():
        share = count / total if total else float("nan")
        lines.append(f"| {name} | {count} | {share:.3f} |")
    for name, title in (("floor_prevalence", "Floor prevalence on M_eval"),
                        ("r_cond", "r_cond"),
                        ("scene_floor_area_m2", "Scene floor area (m²)")):
        lines += ["", f"## {title}", "", "| bin | count | |", "|---|---|---|"]
        lines += _bars(stats["histograms"][name])
    lines += ["", "## View coverage per source (fraction of the 10 m x 10 m canvas)", "",
              "| source | valid mean | floor mean | observed floor mean | r_cond median |",
              "|---|---|---|---|---|"]
    for source, values in stats["view_coverage"].items():
        lines.append(
            f"| {source} | {values['valid_coverage']['mean']:.3f} | "
            f"{values['floor_coverage']['mean']:.3f} | "
            f"{values['observed_floor_coverage']['mean']:.3f} | "
            f"{values['r_cond']['median']:.3f} |")
    if stats["failed"]:
        lines += ["", "## Failed scenes", ""]
        lines += [f"- `{item['key']}`: {item['error']}" for item in stats["failed"]]
    return "\n".join(lines) + "\n"
