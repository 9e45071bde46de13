#!/usr/bin/env bash
# What a trained AV run does as the product (#15): export it (float16, the validation-chosen threshold of
# RUN/eval, which `mov3d eval --run RUN --out RUN/eval` writes) to RUN/exported.pt, then `mov3d reconstruct`
# on the videos of six sets scored against their truth (benchmarks reconstruct_quality: tracked boxes, the
# mix) and the model on ground-truth boxes with its own sound, the mix and silence (benchmarks
# audio_inputs). Writes RUN/rq_seen.json, rq_unlike.json, rq_new.json, rq_real.json, rq_rs.json,
# rq_generic.json, rq_generic_test.json, rq_unseen.json, audio_inputs.json (each skipped when there, and each set skipped when
# it is not made), and beside each rq_*.json its objects' predicted probabilities and true voxels (rq_*.npz,
# benchmarks reconstruct_quality --save-grids) for analyses that need no rerun, and RUN/box_oracles.json
# (benchmarks box_oracles on those grids). The
# sets: ENGINE/seen (val+test, SEEN_SCENES=60 scenes), ENGINE/unlike (40 scenes, `mov3d synth scenes --n 40
# --out ENGINE/unlike --seed 77 ...`, README "Data at scale"), ENGINE/newshapes (`mov3d synth scenes --n 30
# --seed 91 --categories` the 14 of ModelNet10 and vessels since the generic families exist, train+val: shapes
# no training set holds), ENGINE/realmesh (`bash scripts/make_real_meshes.sh ENGINE`: 30 scenes of 27 meshes
# from pybullet_data, which no one here made), ENGINE/rsmesh (the same script: 20 scenes of robosuite's 7
# household objects) and ENGINE/generic (generic-family shapes in no training scene, scripts/make_data.sh:
# rq_generic its first 30 val+test scenes, all of them validation scenes; rq_generic_test its 34 test scenes)
# and ENGINE/unseen (scripts/make_data.sh's unseen-shape set of the 400-shape bank: rq_unseen its first 40 test
# scenes, whose shapes no training scene of that set holds).
# Usage: [ENGINE=DIR] [SEEN_SCENES=N] [AUDIO_INPUTS=0 (skip audio_inputs)] bash scripts/product_figures.sh RUN
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:?usage: bash scripts/product_figures.sh RUN}
engine=${ENGINE:-data/engine}
py=.venv/bin/python
[ -f "$run/eval/results.json" ] || .venv/bin/mov3d eval --run "$run" --out "$run/eval"
if [ ! -f "$run/exported.pt" ]; then
  $py - "$run" <<'PY'
import json, sys
from pathlib import Path
from mov3d.models.checkpoint import export_checkpoint
run = Path(sys.argv[1])
ev = json.loads((run / "eval" / "results.json").read_text())
export_checkpoint(run / "checkpoints" / "last.pt", run / "exported.pt", threshold=ev["threshold"])
PY
fi
figures() {  # NAME DATA SPLITS SCENES
  if [ ! -f "$run/$1.json" ] && [ -f "$2/manifest.json" ]; then
    $py -m benchmarks reconstruct_quality --data "$2" --splits "$3" --max-scenes "$4" --model "$run/exported.pt" \
      --save-grids "$run/$1.npz" > "$run/$1.json.tmp"
    mv "$run/$1.json.tmp" "$run/$1.json"
  fi
}
figures rq_seen "$engine/seen" val,test "${SEEN_SCENES:-60}"
figures rq_unlike "$engine/unlike" train,val,test 40
figures rq_new "$engine/newshapes" train,val 30
figures rq_real "$engine/realmesh" train,val,test 30
figures rq_rs "$engine/rsmesh" train,val,test 20
figures rq_generic "$engine/generic" val,test 30
figures rq_generic_test "$engine/generic" test 34
figures rq_unseen "$engine/unseen" test 40
if [ "${AUDIO_INPUTS:-1}" = 1 ] && [ ! -f "$run/audio_inputs.json" ]; then
  $py -m benchmarks audio_inputs --data "$engine/seen" --max-scenes 40 --model "$run/exported.pt" \
    > "$run/audio_inputs.json.tmp"
  mv "$run/audio_inputs.json.tmp" "$run/audio_inputs.json"
fi
# how much of each set's error is the objects' boxes (benchmarks box_oracles on the saved grids; seconds),
# rewritten each time from the grids there
sets=()
for f in "$run"/rq_*.npz; do
  [ -f "$f" ] || continue
  name=$(basename "$f" .npz)
  sets+=("${name#rq_}=$f")
done
if [ ${#sets[@]} -gt 0 ]; then
  $py -m benchmarks box_oracles --model "$run/exported.pt" --sets "${sets[@]}" > "$run/box_oracles.json.tmp"
  mv "$run/box_oracles.json.tmp" "$run/box_oracles.json"
fi
for f in rq_seen rq_unlike rq_new rq_real rq_rs rq_generic rq_generic_test rq_unseen; do
  [ -f "$run/$f.json" ] || continue
  $py -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], 'IoU', d['mean_iou'], 'best constant', \
d['best_constant_shape']['iou'], 'material', d['material_accuracy'], 'objects', d['matched_objects'], '/', d['true_objects'])" \
    "$run/$f.json" "$f"
done
