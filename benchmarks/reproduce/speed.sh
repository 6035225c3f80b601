#!/usr/bin/env bash
# README "Packed store vs PNG folders", "Metrics speed" and "Data construction": the
# store's random reads, the vectorised metrics, the viewshed against its brute-force
# oracle, the build's throughput, and the procedural layout statistics against the real
# maps (the last needs the shared real maps and is skipped without them). Run it with
# nothing else on the machine.
#
#   benchmarks/reproduce/speed.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): fewer observations, repeats and scenes. --full: the README's sizes.
source "$(dirname "$0")/common.sh"
if [ $FULL = 1 ]; then
  python "$HERE/../bench_store.py" --n 1000 --repeats 5
  python "$HERE/../bench_metrics.py"
  python "$HERE/../bench_visibility.py"
  python "$HERE/../bench_build.py" --scenes 40
else
  python "$HERE/../bench_store.py" --n 200 --repeats 2
  python "$HERE/../bench_metrics.py"
  python "$HERE/../bench_visibility.py" --quick
  python "$HERE/../bench_build.py" --scenes 8
fi
if [ -d "$SHARED/real_maps/kth" ]; then
  python "$HERE/../bench_procedural_stats.py" --real-root "$SHARED/real_maps" \
    --scenes "$([ $FULL = 1 ] && echo 100 || echo 20)"
else
  echo "procedural statistics: skipped, the real maps are not at $SHARED/real_maps"
fi
