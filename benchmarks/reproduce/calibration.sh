#!/usr/bin/env bash
# README "Free-space calibration": free precision / recall at the default rule and the
# free-space curve of the shipped U-Net, PConv-UNet, fm_residual (K = 4, Heun 5 and
# Euler 1; K = 16, Heun 5), its distilled 2-step sampler and the LaMa ensemble (K = 4)
# against All-Floor on KTH and the procedural test split, open
# conditioning (the curve and the reliability diagram are in each evaluation's tables.md;
# flatlands report draws them). Needs the shared real maps.
#
#   benchmarks/reproduce/calibration.sh [--full] [--work DIR] [--shared DIR]
#
# Small (default): a 100-scene build, every 4th observation of each. --full: the card's
# build, every 8th procedural test and every 2nd KTH observation (127 and 125): about
# 63 min here (each K = 16 evaluation 11 min, the multi-view part 7.5 min and its two
# builds 3.4 min).
#
# Then why KTH's target is out of reach: what M_eval's non-floor cells are and how far
# floor lies from F_obs (unseen_nonfloor.py), and the curves on multi-view KTH evidence
# (the KTH build with --extra-views 2 and 8: views from up to 8 earlier poses behind the
# camera united, as a robot that has looked from more places has them).
#
# Last, the planner's side on KTH (about 23 min --full, 16 of them fm_residual at K = 8 and
# 16): paths from the camera to 50 goals per observation planned on the cells each map
# marks free (evaluate --paths 50), for the U-Net at --free-threshold 0.8 to 0.95 and the
# samplers' agreement of K = 4, 8 and 16.
source "$(dirname "$0")/common.sh"
procedural_store
real_maps
EVERY_PROC=$([ $FULL = 1 ] && echo 8 || echo 4)
EVERY_KTH=$([ $FULL = 1 ] && echo 2 || echo 4)
OUT=$WORK/evals/calibration
for set in proc kth; do
  data=$([ $set = proc ] && echo "$PROC_STORE" || echo "$KTH")
  split=$([ $set = proc ] && echo test || echo all)
  every=$([ $set = proc ] && echo "$EVERY_PROC" || echo "$EVERY_KTH")
  for method in all_floor unet pconv_unet fm_residual fm_residual_distilled lama_ensemble; do
    echo "evaluating $method on $set"
    flatlands evaluate --data "$data" --split $split --every "$every" --method $method -K 4 \
      --conditioning open --quiet --out "$OUT/$method/$set" >/dev/null
  done
  flatlands evaluate --data "$data" --split $split --every "$every" --method fm_residual \
    --solver euler --steps 1 -K 4 --conditioning open --quiet \
    --out "$OUT/fm_residual-euler-1/$set" >/dev/null
  echo "evaluating fm_residual at K = 16 on $set"
  flatlands evaluate --data "$data" --split $split --every "$every" --method fm_residual \
    -K 16 --conditioning open --quiet --out "$OUT/fm_residual-k16/$set" >/dev/null
done
for metric in free_precision free_recall; do
  echo "== $metric (cells marked free at P(floor) >= 0.8 with the samples agreeing)"
  python "$HERE/table.py" --metric $metric --column "KTH=$OUT/{method}/kth" \
    --column "procedural=$OUT/{method}/proc" \
    --methods all_floor unet pconv_unet fm_residual fm_residual-euler-1 fm_residual-k16 \
    fm_residual_distilled lama_ensemble
done
for method in all_floor unet pconv_unet fm_residual fm_residual-euler-1 fm_residual-k16 \
    fm_residual_distilled lama_ensemble; do
  for set in kth proc; do
    echo "== $method on $set: the free-space curve"
    sed -n '/^## Free-space curve/,/^## /p' "$OUT/$method/$set/tables.md" | sed '$d'
  done
done

echo "== what the non-floor cells of M_eval are (KTH, then the multi-view KTH builds)"
for n in 2 8; do
  [ -f "$WORK/data/kth_mv$n/stats.json" ] || flatlands build --from rosmap \
    "$SHARED/real_maps/kth" --source-name KTH --ood-source KTH --extra-views $n --quiet \
    --out "$WORK/data/kth_mv$n"
done
python "$HERE/unseen_nonfloor.py" "$KTH" "$WORK/data/kth_mv2" "$WORK/data/kth_mv8" \
  --every "$EVERY_KTH"
for n in 2 8; do
  for method in all_floor unet fm_residual; do
    echo "evaluating $method on kth_mv$n"
    flatlands evaluate --data "$WORK/data/kth_mv$n" --split all --every "$EVERY_KTH" \
      --method $method -K 4 --conditioning open --quiet --out "$OUT/$method/kth_mv$n" >/dev/null
  done
  flatlands evaluate --data "$WORK/data/kth_mv$n" --split all --every "$EVERY_KTH" \
    --method unet --checkpoint unet-mv2-open-128 -K 4 --conditioning open --quiet \
    --out "$OUT/unet-mv2/kth_mv$n" >/dev/null
  for method in all_floor unet unet-mv2 fm_residual; do
    echo "== $method on kth_mv$n: the free-space curve"
    sed -n '/^## Free-space curve/,/^## /p' "$OUT/$method/kth_mv$n/tables.md" | sed '$d'
  done
done

echo "== planning on the map's free cells (KTH, 50 goals per observation)"
PATHS=$OUT/paths
runs=()
for method in all_floor pconv_unet; do
  flatlands evaluate --data "$KTH" --split all --every "$EVERY_KTH" --method $method \
    --conditioning open --paths 50 --quiet --out "$PATHS/$method" >/dev/null
  runs+=("$PATHS/$method")
done
for t in 0.8 0.85 0.88 0.9 0.92 0.95; do
  flatlands evaluate --data "$KTH" --split all --every "$EVERY_KTH" --method unet \
    --conditioning open --paths 50 --free-threshold $t --quiet --out "$PATHS/unet-$t" >/dev/null
  runs+=("$PATHS/unet-$t")
done
for method in fm_residual fm_residual_distilled; do
  echo "evaluating $method with paths"
  flatlands evaluate --data "$KTH" --split all --every "$EVERY_KTH" --method $method -K 4 \
    --conditioning open --paths 50 --quiet --out "$PATHS/$method" >/dev/null
  runs+=("$PATHS/$method")
done
for k in 8 16; do  # more samples that must agree: a more cautious map
  echo "evaluating fm_residual at K = $k with paths"
  flatlands evaluate --data "$KTH" --split all --every "$EVERY_KTH" --method fm_residual \
    -K $k --conditioning open --paths 50 --quiet --out "$PATHS/fm_residual-k$k" >/dev/null
  runs+=("$PATHS/fm_residual-k$k")
done
flatlands evaluate --compare "${runs[@]}" --out "$PATHS/compare" |
  sed -n '/^## Path feasibility/,/^## /p' | sed '$d'
