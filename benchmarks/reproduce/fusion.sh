#!/usr/bin/env bash
# README "Fusion along trajectories": a robot drives a path through each procedural scene,
# its rendered frames are fused and the window completed after every frame; map IoU and
# feasible paths on the observed and the completed map, without and with odometry drift;
# the speed of flatlands fuse on a rendered sequence; then the multi-view U-Net against the
# single-view one on multi-view windows and single views. `unet` is the shipped variant for
# fused maps (unet-mv2-open-128, trained on multi-view evidence), `unet=unet-open-128` the
# single-view U-Net. Needs the shared real maps.
#
#   benchmarks/reproduce/fusion.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): 2 scenes of 10 frames; 100-scene builds (one with --extra-views 2) and
# every 4th single view. --full: 10 scenes of 20 frames (9.4 min here), the card's
# 1000-scene builds (about 45 min each) and the full single-view sets (2 min).
source "$(dirname "$0")/common.sh"
SCENES=$([ $FULL = 1 ] && echo 10 || echo 2)
FRAMES=$([ $FULL = 1 ] && echo 20 || echo 10)
METHODS="all_floor unet unet=unet-open-128 pconv_unet fm_residual"
flatlands e2e --from procedural --scenes "$SCENES" --trajectory --frames "$FRAMES" --seed 1 \
  --methods $METHODS -K 4 --quiet --out "$WORK/e2e/trajectory-$SCENES" >/dev/null
cat "$WORK/e2e/trajectory-$SCENES/trajectory_study.md"
flatlands e2e --from procedural --scenes "$SCENES" --trajectory --frames "$FRAMES" --seed 1 \
  --odometry-noise 0.02 0.5 --methods $METHODS -K 4 --quiet \
  --out "$WORK/e2e/trajectory-$SCENES-drift" >/dev/null
echo "== with --odometry-noise 0.02 0.5"
cat "$WORK/e2e/trajectory-$SCENES-drift/trajectory_study.md"
python "$HERE/../bench_fuse.py" --frames 20 --every 5

# The multi-view U-Net (unet-mv2-open-128) against the single-view one (unet-open-128) and
# All-Floor on the same observations, open conditioning: multi-view windows (the test split
# of an --extra-views 2 build, every 16th) and single views (the procedural test split,
# all of KTH, the IPA evaluation half; small: every 4th).
MV_SCENES=$([ $FULL = 1 ] && echo 1000 || echo 100)
MV=$WORK/data/proc_mv2_$MV_SCENES
[ -f "$MV/stats.json" ] || flatlands build --from procedural --scenes "$MV_SCENES" --seed 0 \
  --extra-views 2 --workers 2 --quiet --out "$MV"
procedural_store
real_maps
EVERY=$([ $FULL = 1 ] && echo 1 || echo 4)
MODELS="all_floor unet-open-128 unet-mv2-open-128"
for model in $MODELS; do
  method=$([ "$model" = all_floor ] && echo all_floor || echo unet)
  echo "evaluating $model into $WORK/evals/multiview/$model"
  evaluate_method "$method" "$MV" test 16 "$WORK/evals/multiview/$model/mv-open" open 1 "$model"
  evaluate_method "$method" "$PROC_STORE" test "$EVERY" "$WORK/evals/multiview/$model/proc-open" open 1 "$model"
  evaluate_method "$method" "$KTH" all "$EVERY" "$WORK/evals/multiview/$model/kth-open" open 1 "$model"
  evaluate_method "$method" "$IPA" test "$EVERY" "$WORK/evals/multiview/$model/ipa-open" open 1 "$model"
done
echo "== the multi-view U-Net: first-sample IoU, open conditioning"
python "$HERE/table.py" --metric iou --baseline all_floor --methods $MODELS \
  --column "multi-view windows=$WORK/evals/multiview/{method}/mv-open" \
  --column "proc=$WORK/evals/multiview/{method}/proc-open" \
  --column "KTH=$WORK/evals/multiview/{method}/kth-open" \
  --column "IPA=$WORK/evals/multiview/{method}/ipa-open"
