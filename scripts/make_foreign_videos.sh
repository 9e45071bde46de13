#!/usr/bin/env bash
# Test videos from another physics engine and renderer (pybullet: Bullet + TinyRenderer, objects from
# pybullet_data), and every tracker scored on them: the check on footage that mov3d's generator did not make.
#
#   bash scripts/make_foreign_videos.sh WORKDIR [N] [SEEDS]
#
# Installs pybullet==3.2.7 into .venv (PyPI; not a dependency of the package), writes WORKDIR/foreignSEED/
# (N scenes a seed, default 30; seeds default "0 1": tune on seed 0, report seed 1) with
# scripts/foreign_scenes.py, a picture of each (WORKDIR/foreignSEED.png: 12 scenes, the objects' boxes), then
# `python -m benchmarks tracking ... --still` (the still floor of the first scene, and a distractor sliding on
# it) into WORKDIR/foreignSEED-tracking.json. Rerun to continue: scenes and
# tables already written are kept. ~6 s a scene and ~2 min of tracking a set on a 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:?usage: make_foreign_videos.sh WORKDIR [N] [SEEDS]}
n=${2:-30}
seeds=${3:-0 1}
py=.venv/bin/python
[ -x "$py" ] || { echo "no .venv: run bash scripts/setup.sh first" >&2; exit 2; }
$py -c "import pybullet" 2>/dev/null || .venv/bin/pip install -q pybullet==3.2.7
mkdir -p "$work"
for seed in $seeds; do
  data="$work/foreign$seed"
  $py scripts/foreign_scenes.py --out "$data" --n "$n" --seed "$seed" 2> >(grep -v "^b3\|argv\[\|build time" >&2)
  # a picture of the set: the middle frame of its first 12 scenes, each sounding object's box in green,
  # the distractors' in red
  [ -f "$data.png" ] || $py - "$data" "$data.png" <<'PY'
import json, sys
from pathlib import Path
from PIL import Image, ImageDraw
from mov3d.scenes.video import VideoReader
root, out = Path(sys.argv[1]), Path(sys.argv[2])
tiles = []
for d in sorted(root.glob("scene_*"))[:12]:
    meta = json.loads((d / "meta.json").read_text())
    frames = [f for _, f in VideoReader(d / "video.mp4").frames()]
    k = len(frames) // 3
    tile = Image.fromarray(frames[k]).resize((192, 192))
    draw, s = ImageDraw.Draw(tile), 192 / meta["config"]["width"]
    for boxes, colour in [(o["boxes"], (0, 230, 0)) for o in meta["objects"]] + [
            (x["boxes"], (230, 0, 0)) for x in meta["distractors"]]:
        x0, y0, x1, y1 = boxes[min(k, len(boxes) - 1)]
        if x1 > x0:
            draw.rectangle([x0 * s, y0 * s, x1 * s - 1, y1 * s - 1], outline=colour)
    tiles.append(tile)
sheet = Image.new("RGB", (6 * 192, -(-len(tiles) // 6) * 192), "white")
for i, tile in enumerate(tiles):
    sheet.paste(tile, ((i % 6) * 192, (i // 6) * 192))
sheet.save(out, optimize=True)
PY
  out="$work/foreign$seed-tracking.json"
  if [ ! -f "$out" ]; then
    $py -m benchmarks tracking --data "$data" --splits test --still --trackers gt,avot,motion,fused > "$out.tmp"
    mv "$out.tmp" "$out"
  fi
  $py - "$out" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"{r['data']}: {r['scenes']} scenes")
for row in r["table"]:
    if row["scenes"] == "all":
        c = r["object_count"][row["tracker"]]
        print(f"  {row['tracker']:8s} MOTA {row['mota']:7.3f}  IDF1 {row['idf1']:.3f}  FP {row['num_false_positives']:6.0f}"
              f"  misses {row['num_misses']:6.0f}  count right {c['right_share']:.2f}")
for kind, by_tracker in r.get("silent_videos", {}).items():
    print(f"  {kind}: " + ", ".join(f"{t} {v['tracks']} tracks" for t, v in by_tracker.items()))
PY
done
