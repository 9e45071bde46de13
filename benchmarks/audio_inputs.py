"""What the audio input is worth to a 3D-MOV model, and what it costs that a user's video has only the mix:
on a scene set's test objects (ground-truth boxes, each object's track windowed as ``mov3d reconstruct``
does, :func:`mov3d.reconstruct.predict_object`), voxel IoU at the model's threshold and the network's
material accuracy when every window hears

- ``own``: the object's own sound (the paper's protocol, and ``mov3d eval``),
- ``mix``: the scene's soundtrack (every object and the floor: what reconstruct gives it),
- ``silence``: nothing (what the visual path alone carries).

Paired over the same objects: mean differences with their standard errors.

    python -m benchmarks audio_inputs --data SCENES [--model M] [--splits test] [--max-scenes 40]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def run(argv: list[str]) -> dict:
    from tqdm import tqdm

    from mov3d.datasets.inputs import InputSpec, crops_from_uint8
    from mov3d.datasets.preprocess import scene_arrays, scene_mix_arrays
    from mov3d.datasets.torch_data import read_manifest
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.models.presets import frames_per_window
    from mov3d.reconstruct import load_predictor, predict_object
    from mov3d.shapes.grid import to_frame

    parser = argparse.ArgumentParser(prog="python -m benchmarks audio_inputs", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", default=None, help="a 3D-MOV checkpoint (default: the shipped model)")
    parser.add_argument("--splits", default="test")
    parser.add_argument("--max-scenes", type=int, default=40)
    args = parser.parse_args(argv)
    root = Path(args.data)
    predictor, ckpt = load_predictor(args.model)
    spec = InputSpec.from_dict(ckpt["input_spec"])
    window = frames_per_window(ckpt["config"]["preset"], ckpt["config"].get("window") or 0)
    level = float(ckpt.get("threshold") or 0.4)
    manifest = read_manifest(root)
    names = [n for n, s in sorted(manifest["splits"].items()) if s in args.splits.split(",")
             and (root / n / "meta.json").is_file()][: args.max_scenes or None]
    iou = {k: [] for k in ("own", "mix", "silence")}
    right = {k: [] for k in ("own", "mix", "silence")}
    for name in tqdm(names, desc="audio inputs", unit="scene"):
        sample = root / name
        meta = json.loads((sample / "meta.json").read_text())
        arrays = scene_arrays(sample, spec=spec)
        mix = scene_mix_arrays(sample, spec=spec)["patches"]
        for k, obj in enumerate(meta["objects"]):
            visible = np.flatnonzero(np.asarray(obj["in_view"], bool))
            if not len(visible):
                continue
            crops = crops_from_uint8(arrays["crops"][k][visible])
            truth = to_frame(arrays["voxels"][k], spec.target_frame)[None]  # the frame the model answers in
            for key, patches in (("own", arrays["patches"][k][visible]), ("mix", mix[visible]),
                                 ("silence", np.zeros_like(mix[visible]))):
                pred = predict_object(predictor, window, crops, patches.astype(np.float32))
                iou[key].append(float(voxel_iou(pred.occupancy[None], truth, [level])[0, 0]))
                if pred.material is not None:
                    right[key].append(int(np.argmax(pred.material)) == int(arrays["materials"][k]))

    def paired(a: str, b: str) -> dict:
        d = np.asarray(iou[a]) - np.asarray(iou[b])
        return {"mean": round(float(d.mean()), 4), "standard_error": round(float(d.std(ddof=1) / np.sqrt(len(d))), 4)}

    return {"benchmark": "audio_inputs", "data": str(root), "model": str(args.model or "shipped"),
            "runtime": ckpt["runtime"], "splits": args.splits, "scenes": len(names), "objects": len(iou["own"]),
            "threshold": level,
            "iou": {k: round(float(np.mean(v)), 4) for k, v in iou.items()},
            "material_accuracy": {k: round(float(np.mean(v)), 4) for k, v in right.items() if v},
            "own_minus_mix": paired("own", "mix"), "mix_minus_silence": paired("mix", "silence")}
