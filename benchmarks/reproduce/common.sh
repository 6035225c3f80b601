# Sourced by the reproduce scripts: options, the work folder and the data sets.
#
#   --full       the size the README's table was measured at (default: a small run)
#   --work DIR   where data, runs and evaluations go (default: work/reproduce)
#   --shared DIR the project's shared data with real_maps/ (default: ../shared/data)
#
# Every step is resumable: a rerun skips what is finished.
set -euo pipefail
FULL=0
WORK=work/reproduce
SHARED=../shared/data
while [ $# -gt 0 ]; do
  case "$1" in
    --full) FULL=1 ;;
    --work) WORK=$2; shift ;;
    --shared) SHARED=$2; shift ;;
    -h|--help) sed -n '2,/^$/p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "$(basename "$0"): unknown option $1 (--full, --work DIR, --shared DIR)" >&2; exit 2 ;;
  esac
  shift
done
mkdir -p "$WORK"
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}

# The procedural build of the card (1000 scenes, seed 0), packed; small: 100 scenes.
procedural_store() {
  local scenes=$([ $FULL = 1 ] && echo 1000 || echo 100)
  PROC_STORE=$WORK/store_proc_$scenes
  if [ ! -f "$PROC_STORE/manifest.json" ]; then
    flatlands build --from procedural --scenes "$scenes" --seed 0 --workers 2 --quiet \
      --out "$WORK/data/proc_$scenes"
    flatlands pack --quiet "$WORK/data/proc_$scenes" "$PROC_STORE"
  fi
}

# KTH (evaluation only, all of it OOD) and the IPA halves from the shared real maps.
real_maps() {
  if [ ! -d "$SHARED/real_maps/kth" ]; then
    echo "$(basename "$0"): the real maps are not at $SHARED/real_maps (--shared DIR)" >&2
    exit 2
  fi
  KTH=$WORK/data/kth
  IPA=$WORK/data/ipa
  [ -f "$KTH/stats.json" ] || flatlands build --from rosmap "$SHARED/real_maps/kth" \
    --source-name KTH --ood-source KTH --quiet --out "$KTH"
  [ -f "$IPA/stats.json" ] || flatlands build --from rosmap "$SHARED/real_maps/ipa" \
    --source-name IPA --split-file "$HERE/../../docs/splits/ipa_halves.txt" --quiet --out "$IPA"
}

# The folder of METHOD's shipped model for CONDITIONING: that conditioning's default, else
# the open-conditioning one (every shipped model but unet-paper-128 is trained in the open
# conditioning); empty when none ships.
shipped() {
  python -c "import sys
from flatlands.methods.registry import shipped_checkpoint
for conditioning in dict.fromkeys([sys.argv[2], 'open']):
    try:
        print(shipped_checkpoint(sys.argv[1], conditioning))
        break
    except ValueError:
        pass" "$1" "$2"
}

# evaluate_method METHOD DATA SPLIT EVERY OUT CONDITIONING [K [CHECKPOINT]]: one
# evaluation, resumable; a learned method scores CHECKPOINT, else its shipped model for the
# conditioning, and is skipped when none ships.
evaluate_method() {
  local method=$1 data=$2 split=$3 every=$4 out=$5 conditioning=$6 k=${7:-4}
  local checkpoint=()
  case "$method" in
    all_floor|all_obstacle|nn_propagation|uniform_random) ;;
    *) local folder=${8:-}
       [ -n "$folder" ] || folder=$(shipped "$method" "$conditioning")
       if [ -z "$folder" ]; then echo "  $method: no shipped model, skipped"; return 0; fi
       checkpoint=(--checkpoint "$folder") ;;
  esac
  flatlands evaluate --data "$data" --split "$split" --every "$every" --method "$method" \
    "${checkpoint[@]}" -K "$k" --conditioning "$conditioning" --quiet --out "$out" >/dev/null
}
