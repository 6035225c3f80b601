"""Procedural scenes vs real 2D maps: layout statistics side by side, and generation time.

Generates ``--scenes`` procedural scenes (seed ``--seed``), times each one, computes the
layout statistics of :mod:`flatlands.scenes.layout_stats` on them and on the real maps
in ``../shared/data/real_maps`` (KTH: 0.10 m/px, walls only; IPA: 0.05 m/px, with
furniture), read straight from their PNGs (254 = floor, 0 = full-height obstacle, 205 =
invalid). Prints a markdown table of median [q25-q75] per statistic and source, plan
facts of the generated set, and generation time against the 0.1 s per scene target
(best of ``--repeats`` runs per scene; the statistics are timed apart).

Run: ``python benchmarks/bench_procedural_stats.py [--scenes 100] [--seed 0] [--repeats 3]
[--profile real]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from flatlands.scenes.layout_stats import SUMMARY_KEYS, LayoutStats, layout_stats, summarise
from flatlands.scenes.procedural import (
    KINDS,
    PROFILES,
    generate_scene_with_layout,
    profile_config,
)
from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

TARGET_S = 0.1
"""Generation-time target per scene at the default resolution."""

DEFAULT_REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_maps"

LABELS = {
    "room_area_m2": "room area (m²)",
    "rooms_per_100m2": "rooms per 100 m² of floor",
    "doors_per_room": "doorways per room",
    "window_prevalence": "floor prevalence, 10 m windows",
    "obstacle_fraction": "obstacle fraction of valid",
    "floor_area_m2": "floor area per scene (m²)",
}


def read_ros_png(png: Path) -> BEVScene:
    """A ROS map_server map as a scene: free = floor, occupied = full-height obstacle."""
    resolution = float(yaml.safe_load(png.with_suffix(".yaml").read_text())["resolution"])
    image = np.asarray(Image.open(png))
    floor, valid = image == 254, image != 205
    height = np.where(valid & ~floor, ROBOT_CEILING_M, 0.0).astype(np.float32)
    return BEVScene(floor=floor, height=height, valid=valid, resolution_m=resolution,
                    origin_m=(0.0, 0.0), metadata=SceneMetadata("real", png.stem))


def cell(summary: dict[str, tuple[float, float, float]], key: str) -> str:
    q25, q50, q75 = summary[key]
    digits = 0 if key == "floor_area_m2" else (1 if key == "room_area_m2" else 2)
    return f"{q50:.{digits}f} [{q25:.{digits}f}-{q75:.{digits}f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3,
                        help="generation runs per scene; the fastest is reported")
    parser.add_argument("--real-root", type=Path, default=DEFAULT_REAL)
    parser.add_argument("--profile", choices=tuple(PROFILES), default="default",
                        help="generator profile (flatlands build --profile)")
    args = parser.parse_args()
    config = profile_config(args.profile)

    seconds, by_kind = [], {kind: [] for kind in KINDS}
    stats_seconds = []
    layouts = []
    for index in range(args.scenes):
        best = float("inf")
        for _ in range(args.repeats):  # best of a few runs: the machine is shared
            start = time.perf_counter()
            scene, layout = generate_scene_with_layout(index, args.seed, config)
            best = min(best, time.perf_counter() - start)
        seconds.append(best)
        start = time.perf_counter()
        by_kind[layout.kind].append(layout_stats(scene))
        stats_seconds.append(time.perf_counter() - start)
        layouts.append((scene, layout))
    columns: dict[str, list[LayoutStats]] = {
        "procedural": [s for kind in KINDS for s in by_kind[kind]]}
    columns.update({kind: stats for kind, stats in by_kind.items() if stats})
    for name in ("kth", "ipa"):
        folder = args.real_root / name
        if folder.is_dir():
            columns[name.upper()] = [layout_stats(read_ros_png(p))
                                     for p in sorted(folder.glob("*.png"))]
        else:
            print(f"(no real maps at {folder}: column {name.upper()} left out)")
    summaries = {name: summarise(stats) for name, stats in columns.items()}

    header = " | ".join(f"{name} (n={len(columns[name])})" for name in columns)
    print(f"\n| statistic | {header} |")
    print("|---" * (len(columns) + 1) + "|")
    for key in SUMMARY_KEYS:
        print(f"| {LABELS[key]} | " + " | ".join(cell(summaries[n], key) for n in columns)
              + " |")

    plans = [layout for _, layout in layouts]
    widths = np.array([d.width for plan in plans for d in plan.doors])
    furniture = np.array([len(plan.furniture) for plan in plans])
    print(f"\nplan facts over {args.scenes} scenes (seed {args.seed}):")
    print("  kinds: " + ", ".join(f"{k} {len(v)}" for k, v in by_kind.items()))
    print(f"  rooms per scene (plan): median {np.median([p.n_groups for p in plans]):.0f}, "
          f"doors per scene: median {np.median([len(p.doors) for p in plans]):.0f}")
    print(f"  door widths: {widths.min():.2f}-{widths.max():.2f} m, median "
          f"{np.median(widths):.2f} m ({len(widths)} doors)")
    print(f"  furniture items per scene: median {np.median(furniture):.0f}, max "
          f"{furniture.max()}; unfurnished scenes: {(furniture == 0).sum()}")
    print(f"  scenes with a non-rectangular room: "
          f"{sum(bool(p.non_rectangular) for p in plans)}, with an open-plan opening: "
          f"{sum(bool(p.openings) for p in plans)}, with a cut building corner: "
          f"{sum(bool(p.corner_cuts) for p in plans)}")

    ms = np.array(seconds) * 1000
    cells = np.array([scene.floor.size for scene, _ in layouts]) / 1e6
    print(f"\ngeneration at {config.resolution_m} m (best of {args.repeats}): median "
          f"{np.median(ms):.1f} ms, p90 {np.percentile(ms, 90):.1f} ms, max {ms.max():.1f} ms "
          "per scene "
          f"(rasters {np.median(cells):.2f} M cells median, {cells.max():.2f} max); "
          f"target {TARGET_S * 1000:.0f} ms: median {TARGET_S * 1000 / np.median(ms):.1f}x "
          f"under, worst {TARGET_S * 1000 / ms.max():.1f}x under")
    for kind in KINDS:
        kind_ms = [m for m, plan in zip(ms, plans, strict=True) if plan.kind == kind]
        if kind_ms:
            print(f"  {kind}: median {np.median(kind_ms):.1f} ms, max {max(kind_ms):.1f} ms")
    print(f"layout statistics: median {np.median(stats_seconds) * 1000:.1f} ms per scene")


if __name__ == "__main__":
    main()
