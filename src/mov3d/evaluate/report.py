"""``mov3d eval``: a trained run (or checkpoint) on a dataset's validation and test splits — the
occupancy threshold chosen on validation, test IoU there and at the paper's 0.3 and 0.4, BCE,
material accuracy, per category and per case; markdown, CSV and JSON, a per-category bar chart
and a gallery of inputs, reconstructions and ground truth."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from mov3d.errors import MovError


def evaluate_checkpoint(checkpoint: str | os.PathLike, data: str | os.PathLike | None = None, *,
                        views: int | None = None, gallery: int = 8, device: str = "cpu", max_items: int = 0) -> dict:
    """Validation-chosen threshold, then the test summary. ``data`` defaults to the run's own; the
    inputs are made with the checkpoint's input spec, the windows and views are the run's. ``max_items``:
    at most this many windows (views) of each split, spread evenly over it, the same ones every time (0: all;
    a 5,000-scene set has ~30,000 test windows)."""
    from mov3d.datasets.build import build_dataset
    from mov3d.metrics import evaluate_model
    from mov3d.models.checkpoint import input_spec_of, load_checkpoint
    from mov3d.models.presets import frames_per_window

    model, ckpt = load_checkpoint(checkpoint)
    run = ckpt["config"]
    root = str(data or run["data"])
    views = views or int(run.get("views", 1))
    made = dict(window=frames_per_window(run["preset"], run.get("window") or 0), views=views, seed=run.get("seed", 0),
                spec=input_spec_of(ckpt), augment=False, required=False, max_items=max_items)
    val, test = build_dataset(root, "val", **made), build_dataset(root, "test", **made)
    if test is None:
        raise MovError(f"{root} has no test split to evaluate on")
    threshold = 0.4
    if val is not None:
        threshold = evaluate_model(model, val, device=device)[0].best_threshold()
    acc, shown = evaluate_model(model, test, gallery=gallery, device=device)
    return {"checkpoint": str(checkpoint), "model": ckpt["model_name"], "model_args": ckpt["model_args"],
            "data": root, "protocol": protocol_of(root), "views": views, "max_items": max_items, "threshold": threshold,
            "notes": ckpt["notes"],
            "results": acc.summary(threshold), "material_confusion": acc.material_confusion(), "gallery": shown}


def protocol_of(root: str | os.PathLike) -> str:
    """How a dataset's splits were made: ``unseen-shape`` (split by shape; every dataset made without a
    bank) or ``seen-shape`` (drawn from a bank's fixed shapes, split by scene), from its manifest."""
    from mov3d.datasets.torch_data import read_manifest

    return str(read_manifest(root).get("config", {}).get("protocol", "unseen-shape"))


def write_eval_report(out: str | os.PathLike, evaluation: dict) -> Path:
    """results.json/.csv/.md, categories.png, gallery.png in ``out``."""
    from mov3d.fileio import atomic_dir

    with atomic_dir(out) as tmp:
        rows = evaluation["results"]
        t = evaluation["threshold"]
        keys = ["n", f"iou@{t:g}", "iou@0.3", "iou@0.4", "bce", "material_accuracy"]
        keys += [k for k in ("category_accuracy", "shape_accuracy") if any(k in r for r in rows.values())]
        keys = list(dict.fromkeys(keys))
        (tmp / "results.json").write_text(json.dumps({k: v for k, v in evaluation.items() if k != "gallery"},
                                                     indent=1) + "\n")
        with open(tmp / "results.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", *keys])
            for g, r in rows.items():
                w.writerow([g, *[r.get(k, "") for k in keys]])
        lines = [f"# {evaluation['model']} on {evaluation['data']} (test split, protocol "
                 f"{evaluation.get('protocol', 'unseen-shape')}, {evaluation['views']} view(s))", "",
                 f"Threshold chosen on validation: {t:g}."
                 + (f" At most {evaluation['max_items']} items of each split, spread over it."
                    if evaluation.get("max_items") else ""), "", "| group | " + " | ".join(keys) + " |",
                 "|---" * (len(keys) + 1) + "|"]
        for g, r in rows.items():
            lines.append(f"| {g} | " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
        confusion = evaluation.get("material_confusion")
        if confusion and sum(map(sum, confusion["counts"])):
            names = confusion["materials"]
            lines += ["", "Material confusion (rows: true material, columns: predicted; counts of test items):", "",
                      "| true \\ predicted | " + " | ".join(names) + " | recall |", "|---" * (len(names) + 2) + "|"]
            for name, row in zip(names, confusion["counts"], strict=True):
                recall = confusion["accuracy"][name]
                lines.append(f"| {name} | " + " | ".join(str(c) for c in row) + f" | {_fmt(recall)} |")
        (tmp / "results.md").write_text("\n".join(lines) + "\n")
        _category_bars(tmp / "categories.png", rows, f"iou@{t:g}")
        if evaluation["gallery"]:
            _gallery(tmp / "gallery.png", evaluation["gallery"], t)
    return Path(out)


def _fmt(v) -> str:
    if v is None or v == "":
        return ""
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def _category_bars(path: Path, rows: dict, key: str) -> None:
    from mov3d.viz import pyplot, save_figure

    cats = sorted(k for k in rows if k.startswith("category/"))
    fig, ax = pyplot().subplots(figsize=(max(4, 0.7 * len(cats) + 2), 3.2), dpi=100)
    ax.bar([c.split("/", 1)[1] for c in cats], [rows[c][key] for c in cats], color="#5b7bd5")
    ax.set_ylabel(f"test IoU ({key})")
    ax.set_ylim(0, 1)
    ax.tick_params(axis="x", rotation=45)
    save_figure(fig, path, tight=True)


def _gallery(path: Path, items: list, threshold: float) -> None:
    from mov3d.shapes.voxelize import occupancy_to_mesh
    from mov3d.viz import draw_mesh, pyplot, save_figure

    n = len(items)
    fig = pyplot().figure(figsize=(6, 2 * n), dpi=90)
    for i, (frame, prob, target, category) in enumerate(items):
        ax = fig.add_subplot(n, 3, 3 * i + 1)
        ax.imshow(frame, cmap="gray", vmin=0, vmax=1)
        ax.set_axis_off()
        ax.set_title(category, fontsize=8)
        for j, (grid, name) in enumerate(((prob >= threshold, "prediction"), (target > 0.5, "ground truth"))):
            ax = fig.add_subplot(n, 3, 3 * i + 2 + j, projection="3d")
            if grid.any():
                mesh = occupancy_to_mesh(grid)
                draw_mesh(ax, mesh.vertices, mesh.faces)
            ax.set_axis_off()
            ax.set_title(name, fontsize=8)
    save_figure(fig, path, tight=True)


def checkpoint_of(run: str | os.PathLike) -> Path:
    run = Path(run)
    path = run / "checkpoints" / "last.pt" if run.is_dir() else run
    if not path.is_file():
        raise MovError(f"{run}: no checkpoint (expected RUN/checkpoints/last.pt or a .pt file)")
    return path


__all__ = ["protocol_of", "evaluate_checkpoint", "write_eval_report", "checkpoint_of"]
