#!/usr/bin/env bash
# README "Latency on this CPU": milliseconds per observation of the shipped methods (K = 1
# and 4, one and two threads, PyTorch and ONNX Runtime) with their MES and best of 4 on the
# same observations, then the front end's stages on one 640 x 480 RGB-D frame (the shared
# NYU frame, skipped without it). Run it with nothing else on the machine.
#
#   benchmarks/reproduce/latency.sh [--full] [--work DIR]
#
# Small (default): 4 observations, 3 s per cell. --full: 8 observations, 8 s per cell.
source "$(dirname "$0")/common.sh"
procedural_store
N=$([ $FULL = 1 ] && echo 8 || echo 4)
BUDGET=$([ $FULL = 1 ] && echo 8 || echo 3)
python "$HERE/../bench_latency.py" --methods all_floor unet pconv_unet fm_residual \
  --variant fm_residual:euler:1 --variant fm_residual:heun:2 --variant fm_residual:euler:4 \
  --data "$PROC_STORE" --every 128 --observations "$N" --budget-s "$BUDGET" --skip-frontend
python "$HERE/../bench_latency.py" --methods unet fm_residual_distilled \
  --variant fm_residual:euler:2 --variant fm_residual:heun:25 --threads 2 --runtimes torch \
  --data "$PROC_STORE" --every 128 --observations "$N" --budget-s "$BUDGET" --skip-frontend
python "$HERE/../bench_latency.py" --methods all_floor --threads 2 --repeats 9  # the front end
