"""Export trained runs into src/mov3d/weights/ (float16): the 3D-MOV AV model with its validation-chosen
threshold and test figures (figures.json), and optionally the detectors. Used by scripts/train_shipped.sh.

    python scripts/export_weights.py --av RUN [--detector RUN] [--detector-noaudio RUN] [--data-note TEXT]
    python scripts/export_weights.py --onnx-only   # the ONNX copies (mov3d.runtime) of the weights there
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    import torch

    from mov3d.evaluate.report import evaluate_checkpoint
    from mov3d.models.checkpoint import export_checkpoint
    from mov3d.runtime import export_copy

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--av", type=Path, help="a `mov3d train` run folder (3D-MOV AV)")
    parser.add_argument("--detector", type=Path, help="a `mov3d train-tracker` run folder (with audio)")
    parser.add_argument("--detector-noaudio", type=Path, help="a `mov3d train-tracker --no-audio` run folder")
    parser.add_argument("--data-note", default="", help="what the AV model was trained on (into figures.json)")
    parser.add_argument("--onnx-only", action="store_true",
                        help="only (re)write the ONNX copies of the weights already in src/mov3d/weights")
    args = parser.parse_args()
    dest = Path(__file__).resolve().parent.parent / "src" / "mov3d" / "weights"
    if args.onnx_only:
        for name in ("3d-mov-av", "detector", "detector-noaudio"):
            export_copy(dest / f"{name}.pt")
        print("ONNX copies written:", ", ".join(sorted(p.name for p in dest.glob("*.onnx"))))
        return
    if not (args.av or args.detector or args.detector_noaudio):
        parser.error("nothing to export: give --av, --detector or --detector-noaudio")
    for run in (args.av, args.detector, args.detector_noaudio):
        if run is not None and not run.is_dir():
            parser.error(f"{run} is not a run folder")
    if args.av:
        ckpt = args.av / "checkpoints" / "last.pt"
        done = args.av / "eval" / "results.json"  # `mov3d eval --run RUN --out RUN/eval`, when it ran
        if not done.is_file():  # scripts/train_scale.sh's unseen5k runs: 2,000 windows of each split
            done = args.av / "eval2k" / "results.json"
        # test split, threshold chosen on validation
        ev = json.loads(done.read_text()) if done.is_file() else evaluate_checkpoint(ckpt)
        figures = {"data": args.data_note or json.loads((args.av / "config.json").read_text())["data"],
                   "protocol": ev.get("protocol"), "threshold_chosen_on_validation": ev["threshold"],
                   "test": ev["results"]}
        export_checkpoint(ckpt, dest / "3d-mov-av.pt", threshold=ev["threshold"], figures=figures)
        export_copy(dest / "3d-mov-av.pt")  # the copy `mov3d reconstruct` runs without torch
        (dest / "figures.json").write_text(json.dumps(figures, indent=1) + "\n")
        print(json.dumps(figures["test"]["all"], indent=1))
    for name, run in (("detector", args.detector), ("detector-noaudio", args.detector_noaudio)):
        if run is not None:  # float16 weights: half the bytes in git
            ck = torch.load(run / "detector.pt", weights_only=True)
            ck["state_dict"] = {k: (v.half() if v.is_floating_point() else v) for k, v in ck["state_dict"].items()}
            torch.save(ck, dest / f"{name}.pt")
            export_copy(dest / f"{name}.pt")
            print(f"{name}: {ck.get('metrics')}")


if __name__ == "__main__":
    main()
