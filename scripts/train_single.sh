#!/usr/bin/env bash
# Single-view reconstruction at scale (#15's single-view targets: 1 view ≥ 0.45, 5 views ≥ 0.52): the paper's
# "ShapeNet" columns on a set five times the quick table's (1,600 procedural shapes of the table's six categories,
# one sample each, split by shape: ~1,280 / 160 / 160), trained end to end. The set's first 300 samples are the
# quick table's data/single5 (the same seeds and config), so its test shapes include that table's.
# Each run is resumable (rerun this script); RUNS/NAME/eval-1v and eval-5v hold `mov3d eval` at 1 and 5 views,
# RUNS/baselines-single*.json the trivial baselines (mean shape, best constant, category mean) of the 1-view items.
# Usage: [ENGINE=DIR] [RUNS=DIR] [ONLY="name ..."] bash scripts/train_single.sh
# Two runs at once, one per core, once the sets are made (ONLY=none bash scripts/train_single.sh):
#   OMP_NUM_THREADS=1 ONLY=single-tiny-av-s0 bash scripts/train_single.sh &
#   OMP_NUM_THREADS=1 ONLY=single-tiny-v-s0 bash scripts/train_single.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
engine=${ENGINE:-data/engine}
runs=${RUNS:-data/runs}
mov3d=.venv/bin/mov3d
data=$engine/single1600
mkdir -p "$runs" "$engine"
prepare() {  # the sets and their baselines (resumable: rerun to continue)
  # ~3 s a sample on one core (its modal solve), ~45 min on two; a finished set is only checked
  printf '%s\n' '{"views": 5, "hits": 2, "image_size": 96, "res": 32, "hit_duration_s": 2.0,' \
    ' "categories": ["chair", "table", "bowl", "mug", "bottle", "hollow_box"]}' > "$engine/single5.json"
  $mov3d synth single --n 1600 --seed 1 --workers "${WORKERS:-2}" --out "$data" --config "$engine/single5.json" --quiet
  # test sets unlike the training shapes: real meshes of pybullet's and robosuite's assets (PyPI; other categories
  # beside a mug, a tray, a bottle and boxes; scripts/make_real_meshes.sh's banks), rendered and struck as the
  # training samples are; no training split (30% validation: the threshold, 70% test)
  BANK_ONLY=1 bash scripts/make_real_meshes.sh "$engine" "${WORKERS:-2}" > /dev/null
  printf '%s\n' '{"views": 5, "hits": 2, "image_size": 96, "res": 32, "hit_duration_s": 2.0,' \
    ' "split_fractions": [0.0, 0.3, 0.7]}' > "$engine/single-unlike.json"
  for set in pybullet:realbank:150 robosuite:rsbank:60; do
    IFS=: read -r name bank n <<< "$set"
    $mov3d synth single --n "$n" --seed 11 --bank "$engine/$bank" --protocol seen-shape --workers "${WORKERS:-2}" \
      --out "$engine/single-$name" --config "$engine/single-unlike.json" --quiet
  done
  if [ ! -f "$runs/baselines-single.json" ]; then  # written whole or not at all
    .venv/bin/python -m mov3d.evaluate.baselines "$data" > "$runs/baselines-single.json.$$"
    mv "$runs/baselines-single.json.$$" "$runs/baselines-single.json"
  fi
  for set in pybullet robosuite; do  # the means of the model's training shapes; the best constant of the set's own
    out=$runs/baselines-single-$set.json
    if [ ! -f "$out" ]; then
      .venv/bin/python -m mov3d.evaluate.baselines "$engine/single-$set" --train-data "$data" > "$out.$$"
      mv "$out.$$" "$out"
    fi
  done
  touch "$engine/single-sets.done"
}
# once, before any run (two runs started at once would both write the sets: prepare them first with ONLY=none)
[ -f "$engine/single-sets.done" ] || prepare
common=(--epochs 0 0 30 --quiet)
declare -A grid=(
  # end to end (the scene runs' finding: the paper's staged recipe does not move in a CPU budget), 1 view per item
  [single-tiny-av-s0]="--preset tiny --seed 0"
  [single-tiny-av-s1]="--preset tiny --seed 1"
  [single-tiny-v-s0]="--preset tiny --seed 0 --variant v"
  # capacity: the paper's widths (32/64/64 channels, a 256-d code; ~1.5x tiny's time a step here) and the one between
  [single-3dmov-av-s0]="--preset 3d-mov --seed 0"
  [single-mid-av-s0]="--preset mid --seed 0"
  # the paper's widths fine-tuned 4 epochs at five views per item (from single-3dmov-av-s0; half the rate): the
  # LSTM over views sees more than one step (session 28's 5-view figure)
  [single-3dmov-av-5v-ft-s0]="--preset 3d-mov --seed 0 --views 5 --epochs 0 0 4 --lr 5e-4 --init $runs/single-3dmov-av-s0/checkpoints/last.pt"
  # five views per item (the LSTM over views); scored at 1 and 5 views
  [single-tiny-av-5v-s0]="--preset tiny --seed 0 --views 5"
  # the data curve: the quick table's 240 training shapes only (its data/single5's training split), as many steps
  [single-tiny-av-240-s0]="--preset tiny --seed 0 --max-samples 240 --epochs 0 0 160"
  # ... and as many epochs (450 steps): against the full set's run at the same steps (its log.csv)
  [single-tiny-av-240-450steps-s0]="--preset tiny --seed 0 --max-samples 240"
)
# in this order (the fine-tune starts from single-3dmov-av-s0)
order=(single-tiny-av-s0 single-tiny-av-s1 single-tiny-v-s0 single-3dmov-av-s0 single-3dmov-av-5v-ft-s0 single-mid-av-s0
       single-tiny-av-5v-s0 single-tiny-av-240-s0 single-tiny-av-240-450steps-s0)
for name in ${ONLY:-${order[*]}}; do
  [ "$name" != none ] || continue
  [ -n "${grid[$name]:-}" ] || { echo "unknown run $name (${!grid[*]})" >&2; exit 2; }
  # shellcheck disable=SC2086
  $mov3d train --data "$data" "${common[@]}" ${grid[$name]} --out "$runs/$name"
  for v in 1 5; do
    [ -f "$runs/$name/eval-${v}v/results.json" ] || $mov3d eval --run "$runs/$name" --views "$v" --out "$runs/$name/eval-${v}v"
    for set in pybullet robosuite; do
      [ -f "$runs/$name/eval-$set-${v}v/results.json" ] ||
        $mov3d eval --run "$runs/$name" --data "$engine/single-$set" --views "$v" --out "$runs/$name/eval-$set-${v}v"
    done
  done
done
