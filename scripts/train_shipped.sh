#!/usr/bin/env bash
# Retrain the weights shipped in src/mov3d/weights/ (see src/mov3d/weights/MODEL_CARD.md) on this CPU:
# a scene dataset, the AVOT-style detector (with and without audio) and the tiny 3D-MOV AV model.
# Usage: [ENGINE=DIR] bash scripts/train_shipped.sh [WORKDIR]   (default: data/shipped; resumable; ENGINE:
# the folder of scripts/make_data.sh, data/engine by default)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
work=${1:-data/shipped}
mov3d=.venv/bin/mov3d
cats=chair,table,mug,bowl,bottle,hollow_box,monitor,night_stand,toilet
$mov3d synth scenes --n 100 --out "$work/scenes" --seed 8 --objects 1-3 --duration 2 --categories $cats --workers 2
# more scenes (new shapes; their training split joins the 3D-MOV training, validation and test stay the first set's)
$mov3d synth scenes --n 100 --out "$work/scenes-more" --seed 9 --objects 1-3 --duration 2 --categories $cats --workers 2
# the detectors learn random looks: the data engine's seen-shape set (bash scripts/make_data.sh ENGINE)
engine=${ENGINE:-data/engine}
$mov3d train-tracker --data "$engine/seen" --out "$work/detector" --width 24 --epochs 5 --frame-step 3
$mov3d train-tracker --data "$engine/seen" --out "$work/detector-noaudio" --epochs 5 --frame-step 3 --no-audio
$mov3d train --preset tiny --data "$work/scenes" --extra-data "$work/scenes-more" --out "$work/av" --epochs 1 4 4 \
  --max-items 1000
.venv/bin/python - "$work" <<'PY'
import json, sys
from pathlib import Path
from mov3d.evaluate.report import evaluate_checkpoint
from mov3d.models.checkpoint import export_checkpoint
work = Path(sys.argv[1])
dest = Path("src/mov3d/weights")
ev = evaluate_checkpoint(work / "av" / "checkpoints" / "last.pt")
figures = {"data": "mov3d synth scenes --n 100 --seed 8, plus --n 100 --seed 9 whose training split joins the "
                   "training (see MODEL_CARD.md); test split: the seed-8 set's test scenes",
           "threshold_chosen_on_validation": ev["threshold"], "test": ev["results"]}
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
