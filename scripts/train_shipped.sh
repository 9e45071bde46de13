#!/usr/bin/env bash
# Retrain the weights shipped in src/mov3d/weights/ (see src/mov3d/weights/MODEL_CARD.md) on this CPU, all on
# the data engine's seen-shape set (random looks; bash scripts/make_data.sh ENGINE): the AVOT-style detector
# (with and without audio) and the tiny 3D-MOV AV model, then export (float16).
# Usage: [ENGINE=DIR] bash scripts/train_shipped.sh [WORKDIR]   (default: data/shipped; resumable; ENGINE:
# the folder of scripts/make_data.sh, data/engine by default)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
work=${1:-data/shipped}
mov3d=.venv/bin/mov3d
engine=${ENGINE:-data/engine}
# the detector at 192² (det-w24-i192 of scripts/train_tracker_scale.sh, ~17 min an epoch on one core), then
# fine-tuned with zoom out/in and colour jitter (det-w24-i192-ft-strong, 3 epochs of every 6th frame, ~14 min
# an epoch). The shipped one (session 12) fine-tuned session 8's det-w24-i192, which was trained on the first
# 1,411 generator-5 scenes of the same seeds; from nothing the first stage trains on the generator-7 set
$mov3d train-tracker --data "$engine/seen" --out "$work/detector-base" --width 24 --epochs 5 --frame-step 3 \
  --input-size 192
$mov3d train-tracker --data "$engine/seen" --out "$work/detector" --width 24 --epochs 3 --frame-step 6 \
  --input-size 192 --lr 5e-4 --augment strong --init "$work/detector-base/detector.pt"
$mov3d train-tracker --data "$engine/seen" --out "$work/detector-noaudio" --epochs 5 --frame-step 3 --no-audio
# the AV model end to end, the preset best's recipe (scripts/train_scale.sh's seen-tiny-e2e-strong-mix-lib-s0: 8
# epochs of 8,000 ten-frame windows, half of them hearing the scene's mix, a shape library of the training
# shapes; ~98 min on one core beside another run)
.venv/bin/python -m mov3d.datasets.preprocess "$engine/seen" --workers 2 --mix --quiet
$mov3d train --preset best --data "$engine/seen" --out "$work/av"
[ -f "$work/av/eval/results.json" ] || $mov3d eval --run "$work/av" --out "$work/av/eval"
.venv/bin/python scripts/export_weights.py --av "$work/av" --detector "$work/detector" \
  --detector-noaudio "$work/detector-noaudio"
# The AV model shipped now is that model fine-tuned further (src/mov3d/weights/MODEL_CARD.md): with generic
# objects in the extents frame (scripts/train_scale.sh seen-generic-ext-ft-s0, session 19), then 8 epochs on
# the 5,000-scene unseen-shape set (unseen5k-ext-ft-all-long-s0, session 26; both take their starting model out
# of git). From nothing: ENGINE=... RUNS=... ONLY="seen-generic-ext-ft-s0" bash scripts/train_scale.sh, then
# ONLY=unseen5k-ext-ft-all-long-s0 (after `mov3d synth scenes --n 5000 --out ENGINE/unseen5k --bank
# ENGINE/bank --seed 3`), then python scripts/export_weights.py --av RUNS/unseen5k-ext-ft-all-long-s0 (it reads
# the run's eval2k).
