"""What limits a shape-library model on a seen-shape set (Sound20K's protocol): does its head fail to name
the shape on the windows it was trained on too (under-fitting: capacity, optimisation) or only on new ones
(over-fitting: looks, poses, trajectories it has not seen)? On windows of the training and the test split
(the same windows ``mov3d eval`` makes: no augmentation), for a model with ``--shape-weight``:

- ``top1`` / ``top5``: the head's first (first five) choices hold the target's library entry,
- ``named_iou``: voxel IoU of the head's first choice with the target (a wrong but similar shape scores high),
- ``iou``: the model's output at its threshold against the target (what ``mov3d eval`` reports),
- ``library``: how alike the library's shapes are — each one's IoU with the nearest other one.

``--objects N``: per object instead of per window, on every window of the first N scenes of each split, as
``mov3d reconstruct`` pools a track (it averages the windows' occupancies): ``mean_occupancy_iou`` (that
average at the model's threshold), and the head's softmax averaged over the object's windows — ``top1`` and
``retrieved_iou``, the IoU of that average's first choice with the target (what a hard retrieval of one
library shape would score).

``--without audio|frames``: the same with that input zeroed (what each modality carries, and whether the
gap between the splits is in it).

    python -m benchmarks shape_recognition --data SEEN [--model M] [--max-items 1500] [--objects 40]
        [--without audio|frames]
"""

from __future__ import annotations

import argparse

import numpy as np


def run(argv: list[str]) -> dict:
    import torch
    from torch.utils.data import DataLoader
    from tqdm import tqdm

    from mov3d.datasets.build import build_dataset
    from mov3d.errors import ParameterError
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.models.checkpoint import input_spec_of, load_checkpoint
    from mov3d.models.presets import frames_per_window
    from mov3d.reconstruct import default_model

    parser = argparse.ArgumentParser(prog="python -m benchmarks shape_recognition", description=__doc__)
    parser.add_argument("--data", required=True, help="a seen-shape scene set (its .preprocess cache filled)")
    parser.add_argument("--model", default=None, help="a 3D-MOV checkpoint with a shape library (default: shipped)")
    parser.add_argument("--splits", default="train,test")
    parser.add_argument("--max-items", type=int, default=1500, help="windows per split, spread over it")
    parser.add_argument("--without", choices=["audio", "frames"], default=None,
                        help="zero this input of every window (default: both given)")
    parser.add_argument("--objects", type=int, default=0, help="also per object: every window of the first this "
                        "many scenes of each split, pooled per object (0: not)")
    args = parser.parse_args(argv)
    torch.set_grad_enabled(False)
    path = args.model or default_model()
    model, ckpt = load_checkpoint(path)
    if getattr(model, "shape_head", None) is None:
        raise ParameterError(f"{path} has no shape library (train it with --shape-weight)")
    model.eval()
    run_config = ckpt["config"]
    threshold = float(ckpt.get("threshold") or 0.4)
    library = model.library.flatten(1).float()
    inter = library @ library.T
    union = library.sum(1)[:, None] + library.sum(1)[None] - inter
    alike = (inter / union).fill_diagonal_(-1).max(1).values.numpy()
    out = {"model": str(path), "data": args.data, "without": args.without, "threshold": threshold,
           "n_shapes": len(library),
           "library": {"nearest_other_iou_mean": float(alike.mean()), "nearest_other_iou_min": float(alike.min()),
                       "nearest_other_iou_max": float(alike.max())}, "splits": {}}
    made = dict(window=frames_per_window(run_config["preset"], run_config.get("window") or 0), seed=0,
                spec=input_spec_of(ckpt), augment=False)  # the windows mov3d eval makes
    for split in args.splits.split(","):
        data = build_dataset(args.data, split, max_items=args.max_items, **made)
        rows = {k: [] for k in ("top1", "top5", "named_iou", "iou")}
        for batch in tqdm(DataLoader(data, 16, shuffle=False), desc=split, unit="batch"):
            res = model(*_inputs(batch, args.without))
            target = batch["voxels"] > 0.5
            index = model.library_index(batch["voxels"])
            order = res["shape_logits"].argsort(1, descending=True)
            keep = index >= 0
            rows["top1"] += (order[:, 0] == index)[keep].tolist()
            rows["top5"] += (order[:, :5] == index[:, None]).any(1)[keep].tolist()
            rows["named_iou"] += voxel_iou(library[order[:, 0]].view_as(target), target)[:, 0].tolist()
            rows["iou"] += voxel_iou(torch.sigmoid(res["occupancy_logits"]), target, threshold)[:, 0].tolist()
        out["splits"][split] = {"windows": len(data), **{k: float(np.mean(v)) if v else None for k, v in rows.items()}}
        if args.objects:
            out["splits"][split]["per_object"] = _per_object(model, library, threshold, args.without, build_dataset(
                args.data, split, max_samples=args.objects, **made))
    return out


def _inputs(batch, without: str | None):
    """(frames, audio) of a batch, the one named ``without`` zeroed."""
    frames, audio = batch["frames"], batch["audio"]
    return (frames * 0 if without == "frames" else frames), (audio * 0 if without == "audio" else audio)


def _per_object(model, library, threshold: float, without: str | None, data) -> dict:
    """Windows pooled per (scene, object) of ``data`` (a SceneDataset, in order)."""
    import torch
    from torch.utils.data import DataLoader
    from tqdm import tqdm

    from mov3d.metrics.voxel import voxel_iou

    pooled: dict[tuple[str, int], list] = {}
    i = 0
    for batch in tqdm(DataLoader(data, 16, shuffle=False), desc="per object", unit="batch"):
        res = model(*_inputs(batch, without))
        soft = torch.softmax(res["shape_logits"], 1)
        occupancy = torch.sigmoid(res["occupancy_logits"])
        for j in range(len(soft)):
            name, k = data.items[i][0], data.items[i][1]
            i += 1
            entry = pooled.setdefault((name, k), [0, 0.0, 0.0, batch["voxels"][j] > 0.5])
            entry[0] += 1
            entry[1] = entry[1] + soft[j]
            entry[2] = entry[2] + occupancy[j]

    rows = {k: [] for k in ("top1", "retrieved_iou", "mean_occupancy_iou")}
    for n, soft, occupancy, target in pooled.values():
        index = int(model.library_index(target[None].float())[0])
        first = int(soft.argmax())
        if index >= 0:
            rows["top1"].append(first == index)
        rows["retrieved_iou"].append(float(voxel_iou(library[first].view_as(target), target)[0, 0]))
        rows["mean_occupancy_iou"].append(float(voxel_iou(occupancy / n, target, threshold)[0, 0]))
    return {"objects": len(pooled), "windows": i, **{k: float(np.mean(v)) if v else None for k, v in rows.items()}}
