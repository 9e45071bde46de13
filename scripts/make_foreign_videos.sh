#!/usr/bin/env bash
# Test videos from another physics engine and renderer (pybullet: Bullet + TinyRenderer, objects from
# pybullet_data), and every tracker scored on them: the check on footage that mov3d's generator did not make.
#
#   bash scripts/make_foreign_videos.sh WORKDIR [N] [SEEDS]
#
# Installs pybullet==3.2.7 into .venv (PyPI; not a dependency of the package), writes WORKDIR/foreignSEED/
# (N scenes a seed, default 30; seeds default "0 1": tune on seed 0, report seed 1) with
# scripts/foreign_scenes.py, then `python -m benchmarks tracking ... --still` (the still floor of the first
# scene, and a distractor sliding on it) into WORKDIR/foreignSEED-tracking.json. Rerun to continue: scenes and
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
