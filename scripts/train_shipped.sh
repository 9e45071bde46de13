#!/usr/bin/env bash
# Retrain the weights shipped in src/mov3d/weights/ (see src/mov3d/weights/MODEL_CARD.md) on this CPU:
# a scene dataset, the AVOT-style detector (with and without audio) and the tiny 3D-MOV AV model.
# Usage: bash scripts/train_shipped.sh [WORKDIR]   (default: data/shipped; resumable)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
work=${1:-data/shipped}
mov3d=.venv/bin/mov3d
$mov3d synth scenes --n 100 --out "$work/scenes" --seed 8 --objects 1-3 --duration 2 \
  --categories chair,table,mug,bowl,bottle,hollow_box,monitor,night_stand,toilet --workers 2
$mov3d train-tracker --data "$work/scenes" --out "$work/detector" --epochs 8
$mov3d train-tracker --data "$work/scenes" --out "$work/detector-noaudio" --epochs 8 --no-audio
$mov3d train --preset tiny --data "$work/scenes" --out "$work/av" --epochs 1 4 4 --max-items 2000
.venv/bin/python - "$work" <<'PY'
import json, sys
from pathlib import Path
from mov3d.evaluate.report import evaluate_checkpoint
from mov3d.train.trainer import export_checkpoint
work = Path(sys.argv[1])
dest = Path("src/mov3d/weights")
ev = evaluate_checkpoint(work / "av" / "checkpoints" / "last.pt")
figures = {"threshold": ev["threshold"], "test": ev["results"]["all"]}
export_checkpoint(work / "av" / "checkpoints" / "last.pt", dest / "3d-mov-av.pt", threshold=ev["threshold"],
                  figures=figures)
import torch
for name in ("detector", "detector-noaudio"):  # float16 weights: half the bytes in git
    ck = torch.load(work / name / "detector.pt", weights_only=True)
    ck["state_dict"] = {k: (v.half() if v.is_floating_point() else v) for k, v in ck["state_dict"].items()}
    torch.save(ck, dest / f"{name}.pt")
(dest / "figures.json").write_text(json.dumps(figures, indent=1) + "\n")
print(json.dumps(figures, indent=1))
PY
