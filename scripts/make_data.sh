#!/usr/bin/env bash
# The data engine's standard sets (see README, "Data at scale"): three shape banks and three randomized
# scene sets (seen-shape, generic objects, unseen-shape). Resumable: rerun the same command to continue where
# it stopped.
# Usage: [SEEN_MORE=N] bash scripts/make_data.sh [WORKDIR] [WORKERS]   (default: data/engine, 2 workers)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
work=${1:-data/engine}
workers=${2:-2}
mov3d=.venv/bin/mov3d
# the 14 furniture and vessel categories, named: without --categories a bank draws every category, which since
# session 17 includes the six generic families, and the 40-shape bank every seen-set model trained on was drawn
# from these 14 (a bank made with the default instead is another bank: other shapes, other figures)
furniture=bathtub,bed,chair,desk,dresser,monitor,night_stand,sofa,table,toilet,bowl,mug,bottle,hollow_box
# Sound20K's seen-shape protocol: a fixed set of 40 shapes shared by every split, scenes split by scene
$mov3d synth bank --n 40 --categories "$furniture" --out "$work/bank40" --seed 1 --workers "$workers" --quiet
$mov3d synth scenes --n 2000 --out "$work/seen" --bank "$work/bank40" --protocol seen-shape --seed 2 \
  --workers "$workers"
# SEEN_MORE=N: N more scenes of the same 40 shapes (another seed), whose training split is added to the seen set's
# with `mov3d train --extra-data` (scripts/train_scale.sh's *-more-* runs); the seen set's val/test stay the benchmark
if [ "${SEEN_MORE:-0}" -gt 0 ]; then
  $mov3d synth scenes --n "$SEEN_MORE" --out "$work/seen-more" --bank "$work/bank40" --protocol seen-shape --seed 4 \
    --workers "$workers"
fi
# generic objects (session 17): 60 shapes of the six families no furniture category covers (balls, blobs,
# rods, rings, blocks, compounds of primitives; 10 each, split by shape), and 300 scenes of them
# (unseen-shape: val/test scenes hold only shapes no training scene has). Their training split joins the
# seen set's in scripts/train_scale.sh's seen-generic-* runs: shapes of another kind than furniture
$mov3d synth bank --n 60 --categories ball,blob,rod,ring,block,compound --out "$work/genbank" --seed 17 \
  --workers "$workers" --quiet
$mov3d synth scenes --n 300 --out "$work/generic" --bank "$work/genbank" --seed 19 --workers "$workers"
# 400 procedural shapes of all 20 categories (the 14 and the six generic families, named so that a later default
# does not change the bank), each solved once (split by shape: ~320 train, 40 val, 40 test)
$mov3d synth bank --n 400 --categories "$furniture,ball,blob,rod,ring,block,compound" --out "$work/bank" --seed 0 \
  --workers "$workers" --quiet
# unseen-shape: test scenes hold only shapes no training scene has
$mov3d synth scenes --n 5000 --out "$work/unseen" --bank "$work/bank" --seed 3 --workers "$workers"
