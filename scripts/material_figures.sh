#!/usr/bin/env bash
# Material from sound, measured (#15; docs/results.md, session 29): the small scene sets these figures need,
# then on each set `python -m benchmarks reconstruct_quality` with the shipped model (the material a user reads
# from `mov3d reconstruct`, and the same run's onsets refitted with each part of the material rule taken out:
# its "material_accuracy_other_rules") and, on the two sets with per-object sources, `python -m benchmarks
# material_audio` (own source, the mix at the true impact times and at detected onsets). Resumable: each set
# and each figure is made once (a figure is written whole or not at all). ~35 min on 2 cores from nothing.
#   seen240    the first 240 scenes of scripts/make_data.sh's seen-shape set (a scene depends on its index and
#              the seed only): the set the rule's settings were chosen on (its val/test scenes)
#   unseen300  the first 300 scenes of make_data.sh's unseen-shape set (its 400-shape bank)
#   unlike, realmesh, rsmesh, newshapes, generic: the product sets of scripts/product_figures.sh
# Usage: [ENGINE=DIR] [WORKERS=N] bash scripts/material_figures.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
engine=${ENGINE:-data/engine}
workers=${WORKERS:-2}
mov3d=.venv/bin/mov3d
py=.venv/bin/python
out=$engine/material
mkdir -p "$out"
furniture=bathtub,bed,chair,desk,dresser,monitor,night_stand,sofa,table,toilet,bowl,mug,bottle,hollow_box
synth() { $mov3d synth "$@" --workers "$workers" --quiet; }
synth bank --n 40 --categories "$furniture" --out "$engine/bank40" --seed 1
synth scenes --n 240 --out "$engine/seen240" --bank "$engine/bank40" --protocol seen-shape --seed 2
synth bank --n 400 --categories "$furniture,ball,blob,rod,ring,block,compound" --out "$engine/bank" --seed 0
synth scenes --n 300 --out "$engine/unseen300" --bank "$engine/bank" --seed 3
synth scenes --n 40 --out "$engine/unlike" --seed 77 --floor-images held-out --camera-motion random \
  --bank "$engine/bank40" --protocol seen-shape
synth scenes --n 30 --seed 91 --out "$engine/newshapes" --categories "$furniture"
synth bank --n 60 --categories ball,blob,rod,ring,block,compound --out "$engine/genbank" --seed 17
synth scenes --n 300 --out "$engine/generic" --bank "$engine/genbank" --seed 19
# the real meshes' banks and scenes (pybullet's and robosuite's, from PyPI), without their own figures
BANK_ONLY=1 bash scripts/make_real_meshes.sh "$engine" "$workers" > /dev/null
synth scenes --n 30 --out "$engine/realmesh" --bank "$engine/realbank" --protocol seen-shape --seed 93
synth scenes --n 20 --out "$engine/rsmesh" --bank "$engine/rsbank" --protocol seen-shape --seed 95

figure() {  # NAME COMMAND...: OUT/NAME.json, once
  local name=$1
  shift
  if [ ! -f "$out/$name.json" ]; then
    "$@" > "$out/$name.json.tmp"
    mv "$out/$name.json.tmp" "$out/$name.json"
  fi
}
rq() { $py -m benchmarks reconstruct_quality "$@" --save-materials "$out/$name-materials.json"; }
figure rq_seen240 rq --data "$engine/seen240" --splits val,test --max-scenes 60
figure rq_unseen300 rq --data "$engine/unseen300" --splits val,test --max-scenes 80
figure rq_unlike rq --data "$engine/unlike" --splits train,val,test --max-scenes 40
figure rq_new rq --data "$engine/newshapes" --splits train,val --max-scenes 30
figure rq_real rq --data "$engine/realmesh" --splits train,val,test --max-scenes 30
figure rq_rs rq --data "$engine/rsmesh" --splits train,val,test --max-scenes 20
figure rq_generic rq --data "$engine/generic" --splits val,test --max-scenes 64
figure ma_seen240 $py -m benchmarks material_audio --data "$engine/seen240" --seeds 1
figure ma_unseen300 $py -m benchmarks material_audio --data "$engine/unseen300" --seeds 1
# one table of the material a user reads, per set and rule (benchmarks/reconstruct_quality's RULES)
$py - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
rules = ["session27", "own_only", "rise_only", "range_only", "no_own_modes", "no_rise", "range_45db"]
lines = ["| set | objects | " + " | ".join(rules) + " | mov3d reconstruct | network alone | majority |",
         "|---" * (len(rules) + 5) + "|"]
for f in sorted(out.glob("rq_*.json")):
    if f.stem.endswith("-materials"):
        continue
    d = json.loads(f.read_text())
    other = d.get("material_accuracy_other_rules") or {}
    lines.append(f"| {f.stem[3:]} | {d['matched_objects']} | " + " | ".join(str(other.get(r)) for r in rules)
                 + f" | {d['material_accuracy']} | {d['network_material_accuracy']} | {d['majority_material_accuracy']} |")
(out / "table.md").write_text("\n".join(lines) + "\n")
print((out / "table.md").read_text())
PY
