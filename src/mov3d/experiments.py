"""``mov3d experiments paper``: every method the paper compares, trained (or reused) and evaluated
on the same data — single-view shapes at 1 and 5 views (the paper's ShapeNet table) and scenes at
10 views (its Sound20K table) — with the paper's numbers beside ours.

Methods: the mean-shape floor, 3D-MOV A, V and AV (add, concat, MFB), the T-L network fused with
audio, 3D-R2N2 (visual only). Each run is a normal ``mov3d train`` run folder under
``OUT/runs/SETTING/METHOD``; rerunning the command resumes unfinished runs and reuses finished
ones. Data: ``--single`` / ``--scenes`` folders, or generated into ``OUT/data`` at the scale's size.
Writes ``results.md/.csv/.json``, ``iou_vs_views.png``, ``categories.png`` and, per run,
``eval/SETTING/METHOD/`` (the ``mov3d eval`` report with its gallery).
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

from mov3d.errors import MovError, UnknownNameError

# (setting, method) -> the paper's IoU (Table I); None where the paper reports nothing.
PAPER = {("single-1", "3d-mov-a"): 0.212, ("single-1", "3d-mov-v"): 0.227, ("single-1", "tl+audio"): 0.180,
         ("single-1", "3d-mov-av-add"): 0.326, ("single-5", "3d-mov-v"): 0.225, ("single-5", "3d-mov-av-add"): 0.310,
         ("scenes-10", "3d-mov-a"): 0.372, ("scenes-10", "3d-mov-v"): 0.657, ("scenes-10", "3d-mov-av-add"): 0.698}

METHODS: dict[str, dict] = {
    "mean": {"model": "mean"},
    "3d-mov-a": {"model": "3d-mov", "variant": "a"},
    "3d-mov-v": {"model": "3d-mov", "variant": "v"},
    "3d-mov-av-add": {"model": "3d-mov", "variant": "av", "fusion": "add"},
    "3d-mov-av-concat": {"model": "3d-mov", "variant": "av", "fusion": "concat"},
    "3d-mov-av-mfb": {"model": "3d-mov", "variant": "av", "fusion": "mfb"},
    "tl+audio": {"model": "tl"},
    "3d-r2n2": {"model": "r2n2"},
}
SETTINGS = {"single-1": ("single", 1), "single-5": ("single", 5), "scenes-10": ("scenes", 10)}


@dataclass
class Scale:
    single_n: int
    scenes_n: int
    epochs: tuple[int, int, int]
    max_items: int = 0


SCALES = {"quick": Scale(120, 30, (2, 6, 4), 600), "paper": Scale(2000, 600, (20, 40, 20))}


def _make_data(out: Path, kind: str, scale: Scale, progress: bool) -> Path:
    from mov3d.datasets.synth import synth
    from mov3d.scenes.sample import SceneConfig
    from mov3d.scenes.single import SingleConfig

    root = out / "data" / kind
    if kind == "single":
        config = SingleConfig(views=5, hits=5, image_size=96, hit_duration_s=2.0)
        synth("single", root, n=scale.single_n, seed=11, config=config, progress=progress)
    else:
        synth("scenes", root, n=scale.scenes_n, seed=12, config=SceneConfig(duration_s=2.0), progress=progress)
    return root


def run_experiments(out: str | os.PathLike, *, single: str | None = None, scenes: str | None = None,
                    scale: str = "quick", methods: list[str] | None = None, settings: list[str] | None = None,
                    preset: str = "tiny", epochs: tuple[int, int, int] | None = None, progress: bool = True,
                    device: str = "cpu", extra_data: tuple[str, ...] = ()) -> dict:
    from mov3d.evaluate.report import evaluate_checkpoint, write_eval_report
    from mov3d.train.trainer import TrainConfig, train

    if scale not in SCALES:
        raise UnknownNameError(f"unknown scale {scale!r}; known: {', '.join(SCALES)}")
    methods = methods or list(METHODS)
    settings = settings or list(SETTINGS)
    for m in methods:
        if m not in METHODS:
            raise UnknownNameError(f"unknown method {m!r}; known: {', '.join(METHODS)}")
    for s in settings:
        if s not in SETTINGS:
            raise UnknownNameError(f"unknown setting {s!r}; known: {', '.join(SETTINGS)}")
    out = Path(out)
    sc = SCALES[scale]
    data = {"single": Path(single) if single else None, "scenes": Path(scenes) if scenes else None}
    earlier = _earlier(out)  # a table in ``out`` grows: rows of other settings/methods are kept
    rows = []
    notes = []
    for setting in settings:
        kind, views = SETTINGS[setting]
        if data[kind] is None:
            data[kind] = _make_data(out, kind, sc, progress)
        root = data[kind]
        from mov3d.datasets.torch_data import read_manifest

        manifest = read_manifest(root)
        if manifest.get("kind") != kind:
            raise MovError(f"{root} holds a '{manifest.get('kind')}' dataset; the {setting} setting needs '{kind}'")
        if kind == "single":
            available = int(manifest["config"].get("views", 1))
            if views > available:
                notes.append(f"{setting}: the data has {available} views per shape; using {available}")
                views = available
        extra = tuple(str(d) for d in extra_data if read_manifest(d).get("kind") == kind)
        for method in methods:
            spec = METHODS[method]
            config = TrainConfig(data=str(root), preset=preset, epochs=tuple(epochs or sc.epochs),
                                 max_items=sc.max_items,
                                 views=views if kind == "single" else 1, window=views if kind == "scenes" else 0,
                                 device=device, extra_data=extra, **spec)
            run = out / "runs" / setting / method
            train(config, run, progress=progress)
            evaluation = evaluate_checkpoint(run / "checkpoints" / "last.pt", root, views=config.views, gallery=6,
                                             device=device)
            write_eval_report(out / "eval" / setting / method, evaluation)  # per-run tables, bars, gallery
            summary = evaluation["results"]["all"]
            t = evaluation["threshold"]
            row = {"setting": setting, "method": method, "protocol": evaluation["protocol"], "views": views,
                   "threshold": t,
                   "iou": summary[f"iou@{t:g}"], "iou@0.3": summary["iou@0.3"], "iou@0.4": summary["iou@0.4"],
                   "bce": summary["bce"], "material_accuracy": summary.get("material_accuracy"),
                   "paper_iou": PAPER.get((setting, method)), "test_items": summary["n"],
                   "cases": {k.split("/", 1)[1]: v[f"iou@{t:g}"] for k, v in evaluation["results"].items()
                             if k.startswith("case/")},
                   "categories": {k.split("/", 1)[1]: v[f"iou@{t:g}"] for k, v in evaluation["results"].items()
                                  if k.startswith("category/")}}
            rows.append(row)
            _write(out, *_merge(earlier, rows, notes))
    return {"rows": rows, "notes": notes}


def _earlier(out: Path) -> dict:
    """Rows and notes of a results.json already in ``out`` (none if there is none or it is damaged)."""
    try:
        data = json.loads((out / "results.json").read_text())
        return {"rows": list(data["rows"]), "notes": list(data.get("notes", []))}
    except (OSError, ValueError, KeyError, TypeError):
        return {"rows": [], "notes": []}


def _merge(earlier: dict, rows: list[dict], notes: list[str]) -> tuple[list[dict], list[str]]:
    """This run's rows replace earlier rows of the same (setting, method); the table is in the order of
    SETTINGS, then METHODS."""
    new = {(r["setting"], r["method"]) for r in rows}
    kept = [r for r in earlier["rows"] if (r.get("setting"), r.get("method")) not in new]
    order = {(s, m): (i, j) for i, s in enumerate(SETTINGS) for j, m in enumerate(METHODS)}
    merged = sorted(kept + rows, key=lambda r: order.get((r["setting"], r["method"]), (99, 99)))
    return merged, list(dict.fromkeys(earlier["notes"] + notes))


def _write(out: Path, rows: list[dict], notes: list[str]) -> None:
    from mov3d.evaluate.report import _fmt as f
    from mov3d.fileio import atomic_file

    (out).mkdir(parents=True, exist_ok=True)
    with atomic_file(out / "results.json") as tmp:
        tmp.write_text(json.dumps({"rows": rows, "notes": notes}, indent=1) + "\n")
    keys = ["setting", "method", "protocol", "views", "threshold", "iou", "iou@0.3", "iou@0.4", "bce",
            "material_accuracy", "paper_iou", "test_items"]
    with atomic_file(out / "results.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([r.get(k) if r.get(k) is not None else "" for k in keys])
    lines = ["| setting | method | protocol | IoU (val-chosen t) | t | IoU@0.3 | IoU@0.4 | BCE | material acc. | "
             "paper IoU |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:  # rows of runs before protocols were recorded are unseen-shape (split by shape)
        lines.append(f"| {r['setting']} | {r['method']} | {r.get('protocol', 'unseen-shape')} | {f(r['iou'])} | "
                     f"{f(r['threshold'])} | {f(r['iou@0.3'])} | {f(r['iou@0.4'])} | {f(r['bce'])} | "
                     f"{f(r['material_accuracy'])} | {f(r['paper_iou'])} |")
    case_keys = sorted({k for r in rows for k in r["cases"]})
    lines += ["", "IoU by case (the paper says sound helps for hollow/concave, transparent and occluded objects):",
              "", "| setting | method | " + " | ".join(case_keys) + " |", "|---|---|" + "---|" * len(case_keys)]
    for r in rows:
        lines.append(f"| {r['setting']} | {r['method']} | " + " | ".join(f(r["cases"].get(k)) for k in case_keys)
                     + " |")
    if notes:
        lines += ["", *[f"- {n}" for n in notes]]
    with atomic_file(out / "results.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    _plot_views(out / "iou_vs_views.png", rows)
    _plot_categories(out / "categories.png", rows)


def _plot_categories(path: Path, rows: list[dict]) -> None:
    """Grouped bars: test IoU per category, one bar per (setting, method)."""
    import numpy as np

    from mov3d.viz import pyplot, save_figure

    cats = sorted({c for r in rows for c in r["categories"]})
    if not cats:
        return
    width = 0.8 / max(len(rows), 1)
    fig, ax = pyplot().subplots(figsize=(max(5, 1.1 * len(cats) + 2), 3.6), dpi=100)
    for i, r in enumerate(rows):
        ax.bar(np.arange(len(cats)) + i * width, [r["categories"].get(c, 0.0) for c in cats], width,
               label=f"{r['method']} ({r['setting']})")
    ax.set_xticks(np.arange(len(cats)) + 0.4 - width / 2, cats, rotation=45)
    ax.set_ylabel("test IoU")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=6, ncol=2)
    save_figure(fig, path, tight=True)


def _plot_views(path: Path, rows: list[dict]) -> None:
    """Test IoU against views: one colour per method, circles for single-view data, squares for scenes."""
    from mov3d.viz import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    colours = plt.get_cmap("tab10")
    top = 0.0
    for i, method in enumerate(dict.fromkeys(r["method"] for r in rows)):
        pts = sorted((r["views"], r["iou"], r["setting"]) for r in rows if r["method"] == method)
        label = method  # on the method's first line only
        for kind, marker in (("single", "o"), ("scenes", "s")):
            xs = [p[0] for p in pts if p[2].startswith(kind)]
            ys = [p[1] for p in pts if p[2].startswith(kind)]
            if xs:
                ax.plot(xs, ys, marker=marker, color=colours(i % 10), label=label)
                label = None
                top = max(top, *ys)
    ax.set_xlabel("views (circles: single-view data; squares: scenes, frames per window)")
    ax.set_ylabel("test IoU (val-chosen threshold)")
    ax.set_ylim(0, min(1.0, top + 0.1))
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    save_figure(fig, path, tight=True)
