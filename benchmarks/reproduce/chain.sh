#!/usr/bin/env bash
# README "Through the whole chain": rendered frames (depth and floor labels at each
# observation's pose) -> the front end -> every shipped model, open conditioning, scored
# on the front end's evidence and on the pipeline's, against All-Floor; then the front
# end's outlier rule at other settings with the U-Net.
#
#   benchmarks/reproduce/chain.sh [--full] [--work DIR]
#
# Small (default): 10 scenes. --full: 40 scenes of 4 poses, seed 11 (65 accepted frames).
source "$(dirname "$0")/common.sh"
SCENES=$([ $FULL = 1 ] && echo 40 || echo 10)
run() {  # run NAME [OPTIONS...]
  local name=$1
  shift
  echo "running the chain: $name"
  flatlands e2e --from procedural --scenes "$SCENES" --per-scene 4 --seed 11 --quiet \
    --out "$WORK/e2e/chain-$SCENES-$name" "$@" >/dev/null
  cat "$WORK/e2e/chain-$SCENES-$name/end_to_end.md"
}
run shipped --methods all_floor unet pconv_unet lama fm_residual_distilled --samples 4
run outlier-3 --methods all_floor unet --outlier-std-ratio 3
run outlier-6 --methods all_floor unet --outlier-std-ratio 6
run outlier-depth --methods all_floor unet --outlier-rule depth
