#!/usr/bin/env bash
# The detector at scale (#14): AVOT-style detectors trained on every finished scene of the seen-shape set
# of scripts/make_data.sh (random looks) with the shipped detector's recipe (5 epochs, every 3rd frame), a
# width ablation, a larger input (192²: small objects, see benchmarks/detector_misses.py; shipped since
# session 8), a feature-pyramid neck, and the tracking tables of issue #14 for each:
# (a) 30 random-look val/test scenes of that set, (b) 40 scenes made unlike training (pictures never used
# in training on the floor, a panning or hand-held camera in two scenes of three), (c) the silent videos.
# Session 22: session 12's detector fine-tuned on scenes whose floors may be busy procedural patterns
# (ENGINE/patterns, made below), scored also on the pybullet sets of scripts/make_foreign_videos.sh
# (ENGINE/foreign0-2, where they exist: footage from another engine and renderer).
# Resumable: each training resumes from its last epoch, each benchmark is skipped once its JSON exists.
# Usage: [ENGINE=DIR] [RUNS=DIR] [ONLY="name ..."] [SHIPPED=0] bash scripts/train_tracker_scale.sh
# (two at once, one per core: OMP_NUM_THREADS=1 ONLY=det-w16 ... & OMP_NUM_THREADS=1 ONLY=det-w24 SHIPPED=0 ...,
# after the unlike set exists)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
engine=${ENGINE:-data/engine}
runs=${RUNS:-data/runs}
mov3d=.venv/bin/mov3d
mkdir -p "$runs"
# (b): the same 40-shape bank, other looks; made once (resumable like every synth)
$mov3d synth scenes --n 40 --out "$engine/unlike" --seed 77 --floor-images held-out --camera-motion random \
  --bank "$engine/bank40" --protocol seen-shape --workers 2 --quiet
# table SET OUT ARGS...: the tracking benchmark on (a) 30 random-look val/test scenes of the seen set and its
# silent videos, or (b) the unlike set; skipped once OUT exists (written whole: a failed run leaves none)
table() {
  local set=$1 out=$2
  shift 2
  [ -f "$out" ] && return
  if [ "$set" = a ]; then
    .venv/bin/python -m benchmarks tracking --data "$engine/seen" --splits val,test --max-scenes 30 --still "$@" \
      > "$out.tmp"
  elif [ "$set" = b ]; then
    .venv/bin/python -m benchmarks tracking --data "$engine/unlike" --splits train,val,test "$@" > "$out.tmp"
  else  # f0, f1, f2: the pybullet sets
    .venv/bin/python -m benchmarks tracking --data "$engine/foreign${set#f}" --splits test --still "$@" > "$out.tmp"
  fi
  mv "$out.tmp" "$out"
}
# committed NAME REV: the path of the shipped detector as committed at REV, written once to RUNS/detector-NAME.pt
# (a failed `git show` leaves no file behind, and stops the script)
committed() {
  local file="$runs/detector-$1.pt"
  [ -f "$file" ] || git show "$2:src/mov3d/weights/detector.pt" > "$file" || { rm -f "$file"; return 1; }
  echo "$file"
}
# the starts of the fine-tuning rows: session 8's detector; session 22's rows: session 12's (shipped in sessions
# 12-21); session 23's row: session 22's (shipped since)
session8=$(committed session8 84e3f9d)
session12=$(committed session12 06e3019)
session22=$(committed session22 60ba8b7)
finetune="--width 24 --epochs 3 --frame-step 6 --input-size 192 --lr 5e-4 --init $session8"
declare -A grid=(
  [det-w16]="--width 16 --epochs 5 --frame-step 3"
  [det-w24]="--width 24 --epochs 5 --frame-step 3"
  [det-w24-i192]="--width 24 --epochs 5 --frame-step 3 --input-size 192"
  [det-w24-fpn]="--width 24 --epochs 5 --frame-step 3 --neck fpn"
  # session 12: session 8's shipped detector (det-w24-i192 trained on the first 1,411 generator-5 scenes) fine-tuned
  # on the whole generator-7 set, every 6th frame, with flips only or with zoom out/in and colour jitter (shipped)
  [det-w24-i192-ft]="$finetune"
  [det-w24-i192-ft-strong]="$finetune --augment strong"
  [det-w24-i192-ft-strong-s1]="$finetune --augment strong --seed 1"
  # session 22: session 12's detector, 2 more epochs on the patterns set (its train split: 960 scenes); -s1 a
  # second seed. det-ft-patterns is shipped since session 22
  [det-ft-patterns]="--width 24 --epochs 2 --frame-step 6 --input-size 192 --lr 3e-4 --augment strong
    --init $session12"
  [det-ft-patterns-s1]="--width 24 --epochs 2 --frame-step 6 --input-size 192 --lr 3e-4 --augment strong
    --init $session12 --seed 1"
  # session 23: session 22's detector, 2 more epochs on the same set, zoomed out more often and further (small
  # objects: what the pybullet sets' misses are)
  [det-ft-small]="--width 24 --epochs 2 --frame-step 6 --input-size 192 --lr 3e-4 --augment small
    --init $session22"
)
declare -A data_of=([det-ft-patterns]=patterns [det-ft-patterns-s1]=patterns [det-ft-small]=patterns)
# the patterns set: random looks whose image floors are mostly busy procedural patterns (1 scene in 5 has an
# image floor), every camera motion
if [[ " ${ONLY:-${!grid[*]}} " == *" det-ft-"* ]]; then
  $mov3d synth scenes --n 1200 --out "$engine/patterns" --bank "$engine/bank40" --protocol seen-shape --seed 5 \
    --floor-images train+patterns --camera-motion random --workers 2 --quiet
fi
for name in ${ONLY:-${!grid[@]}}; do
  # shellcheck disable=SC2086
  $mov3d train-tracker --data "$engine/${data_of[$name]:-seen}" --out "$runs/$name" ${grid[$name]} --quiet
  for set in a b f0 f1 f2; do
    [[ $set != f* || -f "$engine/foreign${set#f}/manifest.json" ]] || continue
    table "$set" "$runs/$name/tracking-$set.json" --trackers avot,fused --weights "$runs/$name/detector.pt"
  done
done
# the shipped detector and the baselines, on the same scenes
[ "${SHIPPED:-1}" = 1 ] || exit 0
for set in a b; do
  table "$set" "$runs/shipped-tracking-$set.json" --trackers gt,avot,motion,fused
done
