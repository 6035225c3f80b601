#!/usr/bin/env bash
# README "Shipped models": every method's first-sample IoU in both conditionings on the
# procedural test split, KTH and the IPA evaluation half, with the share of All-Floor's
# error removed; learned methods score their shipped model (a method with none prints a
# dash). Needs the shared real maps.
#
#   benchmarks/reproduce/zoo.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): a 100-scene procedural build, every 4th observation of each set, one
# table (about 20 minutes on 2 cores). --full: the card's 1000-scene build; the
# deterministic methods on the full sets, the samplers (K = 4, their default settings) with
# All-Floor and the U-Net on every 16th procedural and every 4th KTH and IPA observation.
source "$(dirname "$0")/common.sh"
procedural_store
real_maps
DETERMINISTIC="all_obstacle all_floor nn_propagation unet pconv_unet lama"
SAMPLERS="uniform_random lama_ensemble diffusion flow_matching fm_xattn fm_residual fm_residual_distilled"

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
  score small 4 4 4 $DETERMINISTIC $SAMPLERS
  show small $DETERMINISTIC $SAMPLERS
else
  score full 1 1 1 $DETERMINISTIC
  score samplers 16 4 4 all_floor unet $SAMPLERS
  show full $DETERMINISTIC
  show samplers all_floor unet $SAMPLERS
fi
