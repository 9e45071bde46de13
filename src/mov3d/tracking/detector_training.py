"""Training the AVOT-style detector on a scene dataset (``mov3d train-tracker``).

Adam with a one-cycle schedule, a fixed seed, horizontal-flip augmentation (``augment="strong"``: with
zoom out/in and colour jitter too); each epoch is validated by the detection F1 at IoU 0.5 (score
threshold 0.5). ``init``: start from another run's ``detector.pt`` (fine-tuning; same width, input size
and neck). The run folder holds ``config.json``,
``env.json`` (git commit, versions), ``log.csv``, ``checkpoints/last.pt`` (weights, optimizer and
schedule after each epoch: rerunning the same command resumes there and ends where an uninterrupted
run does) and ``detector.pt`` (constructor arguments + weights, loadable with ``weights_only=True``).
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError


@dataclass
class DetectorConfig:
    data: str = ""
    use_audio: bool = True
    width: int = 16
    input_size: int = 128
    neck: str = "none"
    epochs: int = 6
    batch_size: int = 32
    lr: float = 2e-3
    seed: int = 0
    frame_step: int = 2
    augment: str = "flip"
    init: str = ""

    def validate(self) -> DetectorConfig:
        if self.epochs < 1 or self.batch_size < 1 or self.frame_step < 1 or not self.lr > 0 or self.width < 4:
            raise ParameterError("epochs, batch_size, lr, frame_step must be positive and width >= 4")
        if self.input_size % 32:
            raise ParameterError(f"input_size must be a multiple of 32, got {self.input_size}")
        from mov3d.tracking.data import AUGMENTS

        if self.augment not in AUGMENTS:
            raise ParameterError(f"augment must be one of {', '.join(AUGMENTS)}, got {self.augment!r}")
        if self.init and not Path(self.init).is_file():
            raise ParameterError(f"init: no detector weights at {self.init}")
        return self


def detection_f1(model, data, *, score_threshold: float = 0.5, iou: float = 0.5, batch_size: int = 64) -> dict:
    """Precision, recall and F1 of the detections against the visible ground-truth boxes."""
    import torch

    from mov3d.tracking.boxes import iou_matrix

    tp = fp = fn = 0
    size = (data.size, data.size)
    for start in range(0, len(data), batch_size):
        idx = range(start, min(start + batch_size, len(data)))
        images = np.stack([data.arrays[data.items[i][0]]["frames"][data.items[i][1]] for i in idx])
        audio = np.stack([data.arrays[data.items[i][0]]["patches"][data.items[i][1]] for i in idx])
        with torch.no_grad():
            dets = model.detect(images, audio.astype(np.float32), size, score_threshold=score_threshold)
        for i, (boxes, _) in zip(idx, dets, strict=True):
            gt = data.gt_boxes(i)
            matched = _matched_pairs(iou_matrix(boxes, gt), iou)
            tp += matched
            fp += len(boxes) - matched
            fn += len(gt) - matched
    precision = tp / max(tp + fp, 1)
    recall = tp / max(tp + fn, 1)
    return {"precision": precision, "recall": recall, "f1": 2 * precision * recall / max(precision + recall, 1e-9)}


def _matched_pairs(iou: np.ndarray, threshold: float) -> int:
    """Boxes paired one-to-one (Hungarian, most overlap) with IoU >= ``threshold``."""
    from scipy.optimize import linear_sum_assignment

    if iou.size == 0:
        return 0
    rows, cols = linear_sum_assignment(-iou)
    return int((iou[rows, cols] >= threshold).sum())


def train_detector(config: DetectorConfig, out: str | os.PathLike, *, progress: bool = True) -> dict:
    """Train (or resume) and save ``out/detector.pt``; returns the last validation figures."""
    import torch

    from mov3d.config import run_environment
    from mov3d.fileio import atomic_file
    from mov3d.tracking.data import DetectionDataset
    from mov3d.tracking.detector import AVOTDetector

    config.validate()
    out = Path(out)
    torch.manual_seed(config.seed)
    model = AVOTDetector(config.use_audio, config.width, config.input_size, config.neck)
    if config.init:
        _initialise(model, config.init)
    train = DetectionDataset(config.data, "train", size=config.input_size, augment=config.augment,
                             seed=config.seed, frame_step=config.frame_step)
    try:
        val = DetectionDataset(config.data, "val", size=config.input_size)
    except MovError:
        val = None
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    steps = config.epochs * -(-len(train) // config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.lr, total_steps=steps, pct_start=0.15)
    start, metrics = _resume(out / "checkpoints" / "last.pt", config, model, optimizer, schedule)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(asdict(config), indent=2) + "\n")
    (out / "env.json").write_text(json.dumps(run_environment(), indent=2) + "\n")
    log_path = out / "log.csv"
    if start == 0 or not log_path.is_file():
        log_path.write_text("epoch,train_loss,precision,recall,f1\n")
    for epoch in range(start, config.epochs):
        train_loss = _detector_epoch(model, train, optimizer, schedule, config, epoch, progress)
        metrics = detection_f1(model, val) if val is not None else {}
        with open(log_path, "a", newline="") as fh:
            csv.writer(fh).writerow([epoch + 1, round(train_loss, 5), *[round(metrics.get(k, float("nan")), 4)
                                                                        for k in ("precision", "recall", "f1")]])
        with atomic_file(out / "checkpoints" / "last.pt") as tmp:
            torch.save({"config": asdict(config), "epoch": epoch + 1, "metrics": metrics,
                        "state_dict": model.state_dict(), "optimizer": optimizer.state_dict(),
                        "schedule": schedule.state_dict()}, tmp)
    with atomic_file(out / "detector.pt") as tmp:
        torch.save({"kind": "mov3d-detector", "args": model.constructor_args(), "config": asdict(config),
                    "metrics": metrics, "state_dict": model.state_dict()}, tmp)
    return metrics


def _initialise(model, path: str) -> None:
    """Load another detector's weights into ``model``, which must be built with the same arguments."""
    start = load_detector(path)
    if start.constructor_args() != model.constructor_args():
        raise MovError(f"init: {path} is a detector with {start.constructor_args()}, this run builds "
                       f"{model.constructor_args()}; give the same --width, --input-size, --neck and audio")
    model.load_state_dict(start.state_dict())


def _resume(path: Path, config: DetectorConfig, model, optimizer, schedule) -> tuple[int, dict]:
    """The epoch to start from (0, or the last finished one's count) and its metrics, with the
    weights, optimizer and schedule restored from ``path`` when it exists."""
    if not path.is_file():
        return 0, {}
    from mov3d.fileio import load_torch_file

    ckpt = load_torch_file(path, "detector checkpoint")
    from dataclasses import fields

    defaults = {f.name: f.default for f in fields(DetectorConfig)}  # a field added since keeps its default
    if {**defaults, **(ckpt.get("config") or {})} != asdict(config):
        raise MovError(f"{path} belongs to a run with another config ({ckpt.get('config')}); use a new --out")
    model.load_state_dict(ckpt["state_dict"])
    optimizer.load_state_dict(ckpt["optimizer"])
    schedule.load_state_dict(ckpt["schedule"])
    return int(ckpt["epoch"]), dict(ckpt.get("metrics") or {})


def _detector_epoch(model, train, optimizer, schedule, config: DetectorConfig, epoch: int, progress: bool) -> float:
    """One epoch; returns the mean training loss per image."""
    import torch
    from tqdm import tqdm

    from mov3d.tracking.detector import detection_loss

    train.set_epoch(epoch)
    loader = torch.utils.data.DataLoader(train, config.batch_size, shuffle=True,
                                         generator=torch.Generator().manual_seed(config.seed * 100 + epoch))
    model.train()
    total = count = 0.0
    bar = tqdm(loader, desc=f"detector {epoch + 1}/{config.epochs}", disable=not progress)
    for batch in bar:
        parts = detection_loss(model(batch["image"], batch["audio"]), batch["labels"], batch["targets"])
        loss = parts["objectness"] + parts["box"]
        if not torch.isfinite(loss):
            raise MovError(f"the detector loss became {loss.item()} in epoch {epoch + 1}; lower --lr")
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        total += loss.item() * len(batch["image"])
        count += len(batch["image"])
        bar.set_postfix(loss=f"{loss.item():.3f}")
    return total / max(count, 1)


def load_detector(path: str | os.PathLike):
    """An :class:`~mov3d.tracking.detector.AVOTDetector` from ``detector.pt``; clear errors otherwise."""
    from mov3d.fileio import load_torch_file
    from mov3d.tracking.detector import AVOTDetector

    ckpt = load_torch_file(path, "detector weights")
    if ckpt.get("kind") != "mov3d-detector":
        raise MovError(f"{path} is not mov3d detector weights (train them with `mov3d train-tracker`)")
    from mov3d.fileio import build_checked, load_weights

    model = build_checked(AVOTDetector, ckpt.get("args"), path, "detector")
    load_weights(model, ckpt.get("state_dict"), path, "detector")
    return model.eval()
