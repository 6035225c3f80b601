#!/usr/bin/env bash
# README "Shipped models": every method's first-sample IoU in both conditionings on the
# procedural test split, KTH and the IPA evaluation half, with the share of All-Floor's
# error removed; learned methods score their shipped model for the conditioning, else the
# open-trained one (a method with none prints a dash), and the open-trained U-Net is also
# scored in the paper conditioning. Needs the shared real maps.
#
#   benchmarks/reproduce/zoo.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): a 100-scene procedural build, every 4th observation of each set (the
# 50-step samplers: 4 of each), about 20 minutes on 2 cores and 15 more per 50-step
# sampler. --full: the card's 1000-scene build; the deterministic methods, uniform_random
# and the LaMa ensemble (K = 4, one network pass per member) on the full sets (about 12
# minutes here); the samplers (K = 4, their default settings) with All-Floor and the U-Net
# on the card's subsets: the residual samplers on every 8th procedural test, every 2nd KTH
# and every IPA observation (about 26 minutes), the 50-step samplers on every 32nd, 8th
# and 8th (16–45 s per observation on the machines here: 22 min for diffusion in one
# conditioning, some 2–6 hours for the three in both).
source "$(dirname "$0")/common.sh"
procedural_store
real_maps
DETERMINISTIC="all_obstacle all_floor nn_propagation unet pconv_unet lama"

# score TAG EVERY_PROC EVERY_KTH EVERY_IPA METHOD...: evaluations into $WORK/evals/TAG
score() {
  local tag=$1 proc=$2 kth=$3 ipa=$4
  shift 4
  for conditioning in open paper; do
    for method in "$@"; do
      echo "evaluating $method ($conditioning) into $WORK/evals/$tag"
      evaluate_method "$method" "$PROC_STORE" test "$proc" "$WORK/evals/$tag/$method/proc-$conditioning" "$conditioning"
      evaluate_method "$method" "$KTH" all "$kth" "$WORK/evals/$tag/$method/kth-$conditioning" "$conditioning"
      evaluate_method "$method" "$IPA" test "$ipa" "$WORK/evals/$tag/$method/ipa-$conditioning" "$conditioning"
    done
  done
}

# open_trained_unet TAG EVERY_PROC EVERY_KTH EVERY_IPA: the open-trained U-Net in the paper
# conditioning (the U-Net table's "paper: U-Net (open-trained)" column; `unet` there is
# unet-paper-128), into $WORK/evals/TAG/unet-open-trained
open_trained_unet() {
  local tag=$1 folder
  folder=$(shipped unet open)
  [ -n "$folder" ] || return 0
  echo "evaluating the open-trained unet (paper) into $WORK/evals/$tag"
  evaluate_method unet "$PROC_STORE" test "$2" "$WORK/evals/$tag/unet-open-trained/proc-paper" paper 4 "$folder"
  evaluate_method unet "$KTH" all "$3" "$WORK/evals/$tag/unet-open-trained/kth-paper" paper 4 "$folder"
  evaluate_method unet "$IPA" test "$4" "$WORK/evals/$tag/unet-open-trained/ipa-paper" paper 4 "$folder"
  echo
  echo "== $tag: the open-trained U-Net, paper conditioning, first-sample IoU"
  python "$HERE/table.py" --metric iou --baseline all_floor --methods unet-open-trained \
    --column "proc paper=$WORK/evals/$tag/{method}/proc-paper" \
    --column "kth paper=$WORK/evals/$tag/{method}/kth-paper" \
    --column "ipa paper=$WORK/evals/$tag/{method}/ipa-paper"
}

# show TAG METHOD...: the tables of one tag
show() {
  local tag=$1
  shift
  local columns=()
  for conditioning in open paper; do
    for set in proc kth ipa; do
      columns+=(--column "$set $conditioning=$WORK/evals/$tag/{method}/$set-$conditioning")
    done
  done
  echo
  echo "== $tag: observations per set"
  python "$HERE/table.py" --metric n "${columns[@]}" --methods all_floor
  echo "== $tag: first-sample IoU (share of All-Floor's error removed)"
  python "$HERE/table.py" --metric iou "${columns[@]}" --baseline all_floor --methods "$@"
  echo "== $tag: best of K IoU"
  python "$HERE/table.py" --metric iou_best "${columns[@]}" --methods "$@"
  echo "== $tag: MES (a deterministic method's is its 1 - IoU)"
  python "$HERE/table.py" --metric mes "${columns[@]}" --methods "$@"
}

if [ $FULL = 0 ]; then
  score small 4 4 4 $DETERMINISTIC uniform_random fm_residual fm_residual_distilled
  score small-fifty-step 32 64 32 all_floor unet lama_ensemble diffusion flow_matching fm_xattn
  show small $DETERMINISTIC uniform_random fm_residual fm_residual_distilled
  show small-fifty-step all_floor unet lama_ensemble diffusion flow_matching fm_xattn
  open_trained_unet small 4 4 4
else
  score full 1 1 1 $DETERMINISTIC uniform_random lama_ensemble
  score residual 8 2 1 all_floor unet uniform_random fm_residual fm_residual_distilled
  score fifty-step 32 8 8 all_floor unet diffusion flow_matching fm_xattn
  show full $DETERMINISTIC uniform_random lama_ensemble
  show residual all_floor unet uniform_random fm_residual fm_residual_distilled
  show fifty-step all_floor unet diffusion flow_matching fm_xattn
  open_trained_unet full 1 1 1
fi
