#!/usr/bin/env bash
# README "Through the whole chain": rendered frames (depth and floor labels at each
# observation's pose) -> the front end -> every shipped model, open conditioning, scored
# on the front end's evidence and on the pipeline's, against All-Floor; then the front
# end's outlier rule at other settings with the U-Net, and the observed floor cells of the
# NYU frame rgb_00000 under the paper's outlier rule and the depth rule (needs the shared
# RGB-D frames).
#
#   benchmarks/reproduce/chain.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): 10 scenes. --full: 40 scenes of 4 poses, seed 11 (65 accepted frames;
# 2.7 min here).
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
NYU=$SHARED/rgbd/nyu
if [ -f "$NYU/rgb_00000.jpg" ]; then
  for rule in paper depth; do
    printf "NYU rgb_00000, --outlier-rule %s: " "$rule"
    flatlands complete "$NYU/rgb_00000.jpg" --depth "$NYU/depth_00000.png" --depth-scale 1000 \
      --intrinsics 518.8579 519.46961 325.58245 253.73617 --floor geometric \
      --outlier-rule "$rule" --method all_floor --overwrite --out "$WORK/nyu-$rule"
  done
else
  echo "the NYU frames are not at $NYU (--shared DIR): their counts skipped"
fi
