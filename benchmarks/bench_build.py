"""Whole-build throughput: accepted and kept observations per second of `flatlands build`.

    python benchmarks/bench_build.py --scenes 40 --workers 1 2

Builds procedural scenes into temporary folders (scene generation, camera sampling,
egocentric rasterisation, viewshed, pooling, filters and atomic release writes all
included) and prints the rates per worker count. Goal: >= 10 accepted observations/s on
a 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from flatlands.build.runner import BuildConfig, build


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = BuildConfig(kind="procedural", scenes=args.scenes, seed=args.seed)
    print(f"{'workers':>8} {'seconds':>8} {'attempts/s':>11} {'accepted/s':>11} {'kept/s':>8}")
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            result = build(config, out, workers=workers, progress=False)
            seconds = time.perf_counter() - start
        stages = result["stats"]["stages"]
        print(f"{workers:>8} {seconds:>8.1f} {stages['attempts'] / seconds:>11.1f} "
              f"{stages['accepted'] / seconds:>11.1f} {stages['kept'] / seconds:>8.1f}")


if __name__ == "__main__":
    main()
