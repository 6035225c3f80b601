#!/usr/bin/env bash
# README "Few-step sampling": the shipped fm_residual with Euler / Heun at 1-25 steps and
# fm_residual_distilled at its 2 steps, K = 4, open conditioning, against the U-Net and
# All-Floor on the same procedural test observations.
#
#   benchmarks/reproduce/few_step.sh [--full] [--work DIR]
#
# Small (default): a 100-scene build, every 4th test observation (25). --full: the card's
# 1000-scene build, every 16th (64 observations; Heun 25 alone takes about 4 minutes).
source "$(dirname "$0")/common.sh"
procedural_store
EVERY=$([ $FULL = 1 ] && echo 16 || echo 4)
OUT=$WORK/evals/few_step
run() {  # run NAME METHOD [OPTIONS...]
  local name=$1 method=$2
  shift 2
  echo "evaluating $name"
  flatlands evaluate --data "$PROC_STORE" --split test --every "$EVERY" --method "$method" \
    -K 4 --conditioning open --quiet --out "$OUT/$name" "$@" >/dev/null
}
run all_floor all_floor
run unet unet
names="all_floor unet"
for setting in euler:1 euler:2 heun:1 euler:4 heun:2 heun:4 heun:5 heun:25; do
  run "fm_residual-${setting/:/-}" fm_residual --solver "${setting%%:*}" --steps "${setting##*:}"
  names="$names fm_residual-${setting/:/-}"
done
run fm_residual_distilled fm_residual_distilled
names="$names fm_residual_distilled"
for metric in iou iou_best mes; do
  echo "== $metric"
  python "$HERE/table.py" --metric $metric --column "procedural test=$OUT/{method}" --methods $names
done
