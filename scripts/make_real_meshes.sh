#!/usr/bin/env bash
# Test sets of meshes no one here made (#15), each in a bank of its own and scenes drawn from it with random
# looks, then `mov3d reconstruct` on every scene, scored against the truth beside the best constant shape
# fitted on these objects themselves (benchmarks/reconstruct_quality). Resumable; the meshes are not committed.
#   pybullet: 27 objects that ship in pybullet's `pybullet_data` (PyPI: household objects — bunny, duck, teddy,
#     mug, tray, lego brick, domino, torus, balls, toys — and thirteen of its random grasping objects); 30 scenes.
#     Session 17 designed the generic shape families after seeing the model fail on it: it is no longer blind.
#   robosuite: the 7 household objects of robosuite's assets (PyPI: bottle, bread, can, cereal box, handles,
#     lemon, milk carton), never looked at before the families were fixed; 20 scenes.
# Usage: [BANK_ONLY=1] bash scripts/make_real_meshes.sh [WORKDIR] [WORKERS] [SETS]   (default: data/engine, 1 worker,
# "pybullet robosuite"). Writes, per set, WORKDIR/{pybullet,robosuite}-meshes/, the bank (realbank/, rsbank/),
# the scenes (realmesh/, rsmesh/), the quality figures (realmesh-quality.json, rsmesh-quality.json) and a
# picture of the bank (real-meshes.png, rs-meshes.png: docs/ shows them).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
work=${1:-data/engine}
workers=${2:-1}
sets=${3:-pybullet robosuite}
mov3d=.venv/bin/mov3d

extract() {  # PACKAGE==VERSION PREFIX-IN-WHEEL DST FILE...: the chosen files out of the wheel, flattened
  local spec=$1 prefix=$2 dst=$3
  shift 3
  [ -d "$dst" ] && return 0
  local tmp
  tmp=$(mktemp -d)
  .venv/bin/pip download "$spec" --no-deps --only-binary :all: -d "$tmp" -q
  # (a/b.obj -> a_b.obj), written beside and renamed whole
  .venv/bin/python - "$tmp" "$prefix" "$dst" "$@" <<'PY'
import sys, zipfile
from pathlib import Path
tmp, prefix, dst, files = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), sys.argv[4:]
part = dst.with_name(dst.name + ".tmp")
part.mkdir(parents=True, exist_ok=True)
with zipfile.ZipFile(next(tmp.glob("*.whl"))) as wheel:
    for f in files:
        (part / f.replace("/", "_")).write_bytes(wheel.read(f"{prefix}/{f}"))
part.rename(dst)
PY
  rm -rf "$tmp"
}

mesh_set() {  # MESHES BANK SCENES N SEED QUALITY PICTURE
  local meshes=$1 bank=$2 scenes=$3 n=$4 seed=$5 out=$6 picture=$7
  $mov3d synth bank --n 0 --meshes "$meshes" --out "$bank" --seed 5 --workers "$workers" --quiet
  [ -z "${BANK_ONLY:-}" ] || return 0  # the meshes and their bank only (scripts/train_single.sh's test set)
  # seen-shape: every scene may draw any of the meshes (all of them are new to the model, whatever their split)
  $mov3d synth scenes --n "$n" --out "$scenes" --bank "$bank" --protocol seen-shape --seed "$seed" \
    --workers "$workers" --quiet
  # a picture of the bank: front and side views of each shape's voxels, with its voxel count
  .venv/bin/python - "$bank" "$picture" <<'PY'
import json, sys
from pathlib import Path
from PIL import Image, ImageDraw
from mov3d.shapes.grid import VoxelGrid
from mov3d.viz import voxel_views
root, out = Path(sys.argv[1]), Path(sys.argv[2])
tiles = []
for d in sorted(root.glob("mesh_*")):
    occ = VoxelGrid.load(d / "voxels.npz").occupancy
    name = Path(json.loads((d / "shape.json").read_text())["source"]).stem
    tile = Image.new("RGB", (192, 112), "white")
    tile.paste(Image.fromarray(voxel_views(occ, size_px=96)[:, :192]), (0, 0))
    ImageDraw.Draw(tile).text((3, 99), f"{name[:22]} ({int(occ.sum())})", fill=(40, 40, 40))
    tiles.append(tile)
sheet = Image.new("RGB", (6 * 192, -(-len(tiles) // 6) * 112), "white")
for i, tile in enumerate(tiles):
    sheet.paste(tile, ((i % 6) * 192, (i // 6) * 112))
sheet.save(out, optimize=True)
PY
  if [ ! -f "$out" ]; then
    .venv/bin/python -m benchmarks reconstruct_quality --data "$scenes" --splits train,val,test \
      --max-scenes "$n" > "$out.tmp"
    mv "$out.tmp" "$out"
  fi
  cat "$out"
}

for set in $sets; do
  case $set in
    pybullet)
      # (not the tables or the jenga block: their meshes are unit cubes that the URDFs scale)
      extract pybullet==3.2.7 pybullet_data "$work/pybullet-meshes" bunny.obj duck.obj teddy2_VHACD_CHs.obj \
        soccerball.obj sphere_smooth.obj torus/torus_textured.obj objects/mug.obj tray/tray_textured.obj \
        lego/lego.obj domino/domino.obj toys/concave_box.obj toys/cylinder.obj toys/prism.obj \
        toys/shape_sorter.obj $(for i in $(seq -f %03g 0 12); do echo "random_urdfs/$i/$i.obj"; done)
      mesh_set "$work/pybullet-meshes" "$work/realbank" "$work/realmesh" 30 93 "$work/realmesh-quality.json" \
        "$work/real-meshes.png" ;;
    robosuite)
      # (not its cube, cylinder and sphere8: primitives, not objects)
      extract robosuite==1.4.1 robosuite/models/assets/objects/meshes "$work/robosuite-meshes" bottle.stl \
        bread.stl can.stl cereal.stl handles.stl lemon.stl milk.stl
      mesh_set "$work/robosuite-meshes" "$work/rsbank" "$work/rsmesh" 20 95 "$work/rsmesh-quality.json" \
        "$work/rs-meshes.png" ;;
    *) echo "unknown set $set (pybullet, robosuite)" >&2; exit 2 ;;
  esac
done
