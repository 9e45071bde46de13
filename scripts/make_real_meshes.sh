#!/usr/bin/env bash
# A test set of meshes no one here made (#15): 27 objects that ship in pybullet's `pybullet_data`
# (PyPI: household objects — bunny, duck, teddy, mug, tray, lego brick, domino, torus, balls, toys — and
# thirteen of its random grasping objects), in a bank of their own and 30 scenes drawn from it with
# random looks. No shape of it was ever trained on and none belongs to a procedural category. Then
# `mov3d reconstruct` on every scene, scored against the truth beside the best constant shape fitted on
# these objects themselves (benchmarks/reconstruct_quality). Resumable; the meshes are not committed.
# Usage: bash scripts/make_real_meshes.sh [WORKDIR] [WORKERS]   (default: data/engine, 1 worker)
# Writes WORKDIR/pybullet-meshes/, WORKDIR/realbank/, WORKDIR/realmesh/ and WORKDIR/realmesh-quality.json.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
work=${1:-data/engine}
workers=${2:-1}
mov3d=.venv/bin/mov3d
meshes="$work/pybullet-meshes"
if [ ! -d "$meshes" ]; then
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  .venv/bin/pip download pybullet==3.2.7 --no-deps --only-binary :all: -d "$tmp" -q
  # the chosen files out of the wheel (a zip), flattened to one folder: table/table.obj -> table_table.obj
  .venv/bin/python - "$tmp" "$meshes" <<'PY'
import sys, zipfile
from pathlib import Path
tmp, dst = Path(sys.argv[1]), Path(sys.argv[2])
# (not the tables or the jenga block: their meshes are unit cubes that the URDFs scale)
files = ["bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "soccerball.obj", "sphere_smooth.obj",
         "torus/torus_textured.obj", "objects/mug.obj", "tray/tray_textured.obj", "lego/lego.obj",
         "domino/domino.obj", "toys/concave_box.obj", "toys/cylinder.obj", "toys/prism.obj",
         "toys/shape_sorter.obj"] + [f"random_urdfs/{i:03d}/{i:03d}.obj" for i in range(13)]
part = dst.with_name(dst.name + ".tmp")
part.mkdir(parents=True, exist_ok=True)
with zipfile.ZipFile(next(tmp.glob("pybullet-*.whl"))) as wheel:
    for f in files:
        (part / f.replace("/", "_")).write_bytes(wheel.read(f"pybullet_data/{f}"))
part.rename(dst)
PY
fi
$mov3d synth bank --n 0 --meshes "$meshes" --out "$work/realbank" --seed 5 --workers "$workers" --quiet
# seen-shape: every scene may draw any of the 27 (all of them are new to the model, whatever their split)
$mov3d synth scenes --n 30 --out "$work/realmesh" --bank "$work/realbank" --protocol seen-shape --seed 93 \
  --workers "$workers" --quiet
# a picture of the bank: front and side views of each shape's voxels, with its voxel count (docs/real-meshes.png)
.venv/bin/python - "$work/realbank" "$work/real-meshes.png" <<'PY'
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
out="$work/realmesh-quality.json"
if [ ! -f "$out" ]; then
  .venv/bin/python -m benchmarks reconstruct_quality --data "$work/realmesh" --splits train,val,test \
    --max-scenes 30 > "$out.tmp"
  mv "$out.tmp" "$out"
fi
cat "$out"
