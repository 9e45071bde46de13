#!/usr/bin/env bash
# Training at scale on the data engine's sets (#15): what limits the scene reconstructor, measured on
# the seen-shape set (Sound20K's protocol) first: baselines, the stage recipe (the paper's decoder on
# frozen autoencoder features vs end to end), capacity (tiny vs the paper's size), data size (nested
# subsets of the training scenes), the shape library (--shape-weight) and seeds; runs named unseen-* train
# on the unseen-shape set (ENGINE/unseen) instead. Each run is resumable (rerun this script); RUNS/*/eval
# holds `mov3d eval` of each finished run, RUNS/baselines.json (baselines-unseen.json) the trivial baselines.
# Usage: [ENGINE=DIR] [RUNS=DIR] [ONLY="name ..."] bash scripts/train_scale.sh
# Two runs at once, one per core (~13 min per 8,000-window epoch of the tiny model each):
#   OMP_NUM_THREADS=1 ONLY=seen-tiny-e2e-s0 bash scripts/train_scale.sh &
#   OMP_NUM_THREADS=1 ONLY=seen-tiny-e2e-v-s0 bash scripts/train_scale.sh &
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
engine=${ENGINE:-data/engine}
runs=${RUNS:-data/runs}
mov3d=.venv/bin/mov3d
mkdir -p "$runs"
# every scene decoded into the training cache once, on both cores (checks only, when it is already there),
# with the mix's patches for --mix-audio; the trivial baselines of each set once
prepare() {  # SET (seen or unseen)
  local data="$engine/$1" out="$runs/baselines.json" extra=()
  [ "$1" = seen ] || out="$runs/baselines-$1.json"
  if [ "$1" = unseen5k ] || [ "$1" = unseen2k ]; then  # its runs' frame, on the windows their `mov3d eval --max-items 2000` scores
    out="$runs/baselines-$1-extents-2k.json" extra=(--target-frame extents --max-items 2000)
  fi
  .venv/bin/python -m mov3d.datasets.preprocess "$data" --workers "${WORKERS:-2}" --mix --quiet
  if [ "$1" = seen ] && [ -d "$engine/seen-more" ]; then  # SEEN_MORE=N bash scripts/make_data.sh
    .venv/bin/python -m mov3d.datasets.preprocess "$engine/seen-more" --workers "${WORKERS:-2}" --mix --quiet
  fi
  if [ ! -f "$out" ]; then  # written whole or not at all (two runs may start at once)
    .venv/bin/python -m mov3d.evaluate.baselines "$data" "${extra[@]}" > "$out.$$"
    mv "$out.$$" "$out"
  fi
}
common=(--window 10 --max-items 8000 --val-items 2000 --quiet)
declare -A grid=(
  [seen-tiny-staged-s0]="--preset tiny --epochs 1 3 3 --seed 0"
  [seen-tiny-e2e-s0]="--preset tiny --epochs 0 0 9 --seed 0"
  [seen-tiny-e2e-s1]="--preset tiny --epochs 0 0 9 --seed 1"
  [seen-tiny-e2e-v-s0]="--preset tiny --epochs 0 0 9 --seed 0 --variant v"
  [seen-tiny-e2e-400-s0]="--preset tiny --epochs 0 0 9 --seed 0 --max-samples 400"
  [seen-tiny-e2e-800-s0]="--preset tiny --epochs 0 0 9 --seed 0 --max-samples 800"
  [seen-3dmov-e2e-s0]="--preset 3d-mov --epochs 0 0 9 --seed 0"
  [seen-tiny-e2e-strong-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong"
  [seen-3dmov-e2e-strong-s0]="--preset 3d-mov --epochs 0 0 9 --seed 0 --augment strong"
  [seen-tiny-e2e-strong-mix-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5"
  [seen-tiny-e2e-strong-mix-s1]="--preset tiny --epochs 0 0 8 --seed 1 --augment strong --mix-audio 0.5"
  [seen-tiny-e2e-strong-mix-lib-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5"
  [seen-tiny-e2e-strong-mix-lib-s1]="--preset tiny --epochs 0 0 8 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5"
  [seen-3dmov-e2e-strong-mix-lib-s0]="--preset 3d-mov --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5"
  # the data curve of the shipped recipe: the first 400 / 800 of the 1,600 training scenes
  [seen-tiny-e2e-strong-mix-lib-400-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-samples 400"
  [seen-tiny-e2e-strong-mix-lib-800-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-samples 800"
  # more scenes of the same shapes (SEEN_MORE=N bash scripts/make_data.sh): half of each epoch from each set
  [seen-tiny-e2e-strong-mix-lib-more-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --extra-data $engine/seen-more"
  [seen-mid-e2e-strong-mix-lib-s0]="--preset mid --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5"
  # session 11's shipped model fine-tuned (--init; taken out of git) one epoch with the generic objects' training
  # scenes beside the seen set's, half of the epoch from each; the library grows to both sets' training shapes
  # (session 17: ties or wins on every set of shapes it never trained on, loses on the 40 seen-set shapes; shipped)
  [seen-generic-ft-s0]="--preset best --epochs 0 0 1 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/generic --init $runs/3d-mov-av-session11.pt"
  [seen-generic-ft-s1]="--preset best --epochs 0 0 1 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/generic --init $runs/3d-mov-av-session11.pt"
  # the same, its shapes asked for in the extents frame (--inputs target_frame=extents: axes by descending
  # extent, no "up"; session 18)
  [seen-generic-ext-ft-s0]="--preset best --epochs 0 0 1 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/generic --init $runs/3d-mov-av-session11.pt --inputs target_frame=extents"
  [seen-generic-ext-ft-s1]="--preset best --epochs 0 0 1 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/generic --init $runs/3d-mov-av-session11.pt --inputs target_frame=extents"
  # a second epoch of the shipped one (seed 0) on other windows (--seed 2 draws them), at half the rate (session 19)
  [seen-generic-ext-ft-e2]="--preset best --epochs 0 0 1 --seed 2 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 2.5e-4 --extra-data $engine/generic --init $runs/seen-generic-ext-ft-s0/checkpoints/last.pt --inputs target_frame=extents"
  # the unseen-shape protocol (scripts/make_data.sh's unseen set: test shapes in no training scene)
  # the model shipped in session 19 (extents frame) fine-tuned one epoch on the unseen set's training scenes: ~320
  # shapes of the 14 categories instead of the seen set's 40 (does shape variety read boxes of kinds it never saw?
  # session 20); its library becomes those training shapes
  [unseen-ext-ft-s0]="--preset best --epochs 0 0 1 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  [unseen-ext-ft-s1]="--preset best --epochs 0 0 1 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  # the data curve on the 5,000-scene unseen-shape set (session 24; ENGINE/unseen5k, made by `mov3d synth scenes --n 5000
  # --out ENGINE/unseen5k --bank ENGINE/bank --seed 3`): the shipped model (session 19) fine-tuned 2 epochs of 4,000
  # windows on the first 1,000 or 2,000 of the 4,047 training scenes, or on all of them: the same steps, the same
  # 2,000 validation windows of shapes in no training scene
  [unseen5k-ext-ft-1k-s0]="--preset best --epochs 0 0 2 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --max-samples 1000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  [unseen5k-ext-ft-1k-s1]="--preset best --epochs 0 0 2 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --max-samples 1000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  [unseen5k-ext-ft-2k-s0]="--preset best --epochs 0 0 2 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --max-samples 2000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  [unseen5k-ext-ft-all-s0]="--preset best --epochs 0 0 2 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  # longer (session 25): the same fine-tune as unseen5k-ext-ft-all-s0 for 12 epochs of 4,000 windows instead of 2
  # (does the 2-epoch budget hold it at the shipped model's level?); and on the seen-shape protocol, the shipped
  # model fine-tuned 12 epochs on the seen set's training scenes and ENGINE/patterns' (the same 40 shapes, 1,200
  # more scenes with busy floors and moving cameras; half of each epoch from each): how far toward the paper's
  # seen-shape 0.698 does naming the 40 shapes it has seen go?
  # -all-long-s0 is the AV model shipped in session 26: asked for 12 epochs, stopped and exported after 8
  # (validation flat from 6); the learning rate is constant, so 8 epochs asked give the same model
  [unseen5k-ext-ft-all-long-s0]="--preset best --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  # its second seed, 8 epochs: where -all-long-s0 was stopped and scored (session 25)
  [unseen5k-ext-ft-all-long-s1]="--preset best --epochs 0 0 8 --seed 1 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  [seen-patterns-ext-ft-long-s0]="--preset best --epochs 0 0 12 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 2000 --lr 5e-4 --extra-data $engine/patterns --init $runs/3d-mov-av-session19.pt --inputs target_frame=extents"
  # session 30: does shape variety reach the scenes? ENGINE/unseen2k is the first 2,000 scenes of unseen5k (`mov3d
  # synth scenes --n 2000 --out ENGINE/unseen2k --bank ENGINE/bank --seed 3`); ENGINE/single1600 and the single-view
  # run RUNS/single-3dmov-av-s0 are scripts/train_single.sh's (1,281 training shapes of six categories, the paper's
  # widths). Each epoch: 4,000 scene windows and the 1,281 single-view items (5 views each: hence --window 5).
  # -sv-extra: the paper's widths started from that single-view model; -ft-extra: the shipped model (session 26)
  # fine-tuned with the single-view shapes joined in (its library grows to both sets' training shapes); session 30
  # stopped -sv-extra after 2 of its 4 epochs (docs/results.md, session 30: resumable)
  [unseen2k-sv-extra-s0]="--preset 3d-mov --window 5 --epochs 0 0 4 --seed 0 --augment strong --mix-audio 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/single1600 --init $runs/single-3dmov-av-s0/checkpoints/last.pt --inputs target_frame=extents"
  [unseen2k-ft-extra-s0]="--preset best --window 5 --epochs 0 0 4 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --extra-data $engine/single1600 --init src/mov3d/weights/3d-mov-av.pt --inputs target_frame=extents"
  # the control of -ft-extra: the same fine-tune without the single-view items
  [unseen2k-ft-s0]="--preset best --window 5 --epochs 0 0 4 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5 --max-items 4000 --lr 5e-4 --init src/mov3d/weights/3d-mov-av.pt --inputs target_frame=extents"
  [unseen-tiny-e2e-strong-mix-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5"
  [unseen-tiny-e2e-strong-mix-lib-s0]="--preset tiny --epochs 0 0 8 --seed 0 --augment strong --mix-audio 0.5 --shape-weight 0.5"
)
# what the seen-generic-* runs need besides the seen set: the generic objects of scripts/make_data.sh in the
# training cache, and their starting point, the AV model shipped from session 11 to 16, out of git (whole or not
# at all)
prepare_generic() {
  .venv/bin/python -m mov3d.datasets.preprocess "$engine/generic" --workers "${WORKERS:-2}" --mix --quiet
  if [ ! -f "$runs/3d-mov-av-session11.pt" ]; then
    git show 17252c9:src/mov3d/weights/3d-mov-av.pt > "$runs/3d-mov-av-session11.pt.$$"
    mv "$runs/3d-mov-av-session11.pt.$$" "$runs/3d-mov-av-session11.pt"
  fi
}
prepare_shipped19() {  # the AV model shipped in session 19, out of git (whole or not at all)
  if [ ! -f "$runs/3d-mov-av-session19.pt" ]; then
    git show e2faf9e:src/mov3d/weights/3d-mov-av.pt > "$runs/3d-mov-av-session19.pt.$$"
    mv "$runs/3d-mov-av-session19.pt.$$" "$runs/3d-mov-av-session19.pt"
  fi
}
prepare_patterns() {  # the seen-shape runs' second set (made by scripts/train_tracker_scale.sh) in the training cache
  .venv/bin/python -m mov3d.datasets.preprocess "$engine/patterns" --workers "${WORKERS:-2}" --mix --quiet
}
declare -A prepared=()
for name in ${ONLY:-${!grid[@]}}; do
  set_name=${name%%-*}  # seen-... or unseen-...
  [ -n "${prepared[$set_name]:-}" ] || prepare "$set_name"
  prepared[$set_name]=1
  case $name in seen-generic-*) prepare_generic ;; unseen-ext-* | unseen5k-ext-*) prepare_shipped19 ;; esac
  case $name in seen-patterns-*) prepare_patterns; prepare_shipped19 ;; esac
  # shellcheck disable=SC2086
  $mov3d train --data "$engine/$set_name" "${common[@]}" ${grid[$name]} --out "$runs/$name"
  report=eval cut=()
  if [ "$set_name" = unseen5k ] || [ "$set_name" = unseen2k ]; then  # ~30,000 test windows: 2,000 of each split, as session 24 scored them
    report=eval2k cut=(--max-items 2000)
  fi
  [ -f "$runs/$name/$report/results.json" ] || $mov3d eval --run "$runs/$name" "${cut[@]}" --out "$runs/$name/$report"
done
