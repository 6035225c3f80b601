#!/usr/bin/env bash
# README "Fusion along trajectories": a robot drives a path through each procedural scene,
# its rendered frames are fused and the window completed after every frame; map IoU and
# feasible paths on the observed and the completed map, without and with odometry drift;
# then the speed of flatlands fuse on a rendered sequence.
#
#   benchmarks/reproduce/fusion.sh [--full] [--work DIR]
#
# Small (default): 2 scenes of 10 frames. --full: 10 scenes of 20 frames (about 40 minutes).
source "$(dirname "$0")/common.sh"
SCENES=$([ $FULL = 1 ] && echo 10 || echo 2)
FRAMES=$([ $FULL = 1 ] && echo 20 || echo 10)
METHODS="all_floor unet pconv_unet fm_residual"
flatlands e2e --from procedural --scenes "$SCENES" --trajectory --frames "$FRAMES" --seed 1 \
  --methods $METHODS -K 4 --quiet --out "$WORK/e2e/trajectory-$SCENES" >/dev/null
cat "$WORK/e2e/trajectory-$SCENES/trajectory_study.md"
flatlands e2e --from procedural --scenes "$SCENES" --trajectory --frames "$FRAMES" --seed 1 \
  --odometry-noise 0.02 0.5 --methods $METHODS -K 4 --quiet \
  --out "$WORK/e2e/trajectory-$SCENES-drift" >/dev/null
echo "== with --odometry-noise 0.02 0.5"
cat "$WORK/e2e/trajectory-$SCENES-drift/trajectory_study.md"
python "$HERE/../bench_fuse.py" --frames 20 --every 5
