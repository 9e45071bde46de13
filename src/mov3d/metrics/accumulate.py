"""Streaming evaluation: per-item IoU on a grid of thresholds, BCE, material accuracy (and category
accuracy, for a model with a category head; shape accuracy over the items whose target is in the
model's shape library, for a model with one), summed
overall, per category and per case (hollow/concave, transparent, occluded), mergeable across DDP
ranks (:meth:`Accumulator.all_reduce`), and the threshold chosen on validation data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mov3d.shapes.categories import CATEGORIES

THRESHOLDS = tuple(round(t, 2) for t in np.arange(0.05, 0.96, 0.05))
# open (a visible cavity) or closed (a sealed one), as each category declares (Category.hollow)
HOLLOW = frozenset(name for name, category in CATEGORIES.items() if category.hollow != "solid")
TRANSPARENT = frozenset({"glass", "polycarbonate"})  # rendered see-through (alpha 0.3 and 0.55)


def cases(category: str, material: str, occluded: bool) -> list[str]:
    """The paper's named cases an item belongs to."""
    out = ["hollow/concave" if category in HOLLOW else "solid/convex"]
    out.append("transparent" if material in TRANSPARENT else "opaque")
    if occluded:
        out.append("occluded")
    return out


@dataclass
class _Sums:
    iou: np.ndarray = field(default_factory=lambda: np.zeros(len(THRESHOLDS)))
    bce: float = 0.0
    correct: float = 0.0
    with_material: float = 0.0
    n: float = 0.0
    category_correct: float = 0.0
    with_category: float = 0.0
    shape_correct: float = 0.0
    with_shape: float = 0.0

    def add(self, iou: np.ndarray, bce: float, correct: bool | None, category_correct: bool | None = None,
            shape_correct: bool | None = None) -> None:
        self.iou += iou
        self.bce += bce
        self.n += 1
        if correct is not None:
            self.correct += float(correct)
            self.with_material += 1
        if category_correct is not None:
            self.category_correct += float(category_correct)
            self.with_category += 1
        if shape_correct is not None:
            self.shape_correct += float(shape_correct)
            self.with_shape += 1

    def vector(self) -> np.ndarray:
        return np.concatenate([self.iou, [self.bce, self.correct, self.with_material, self.category_correct,
                                          self.with_category, self.shape_correct, self.with_shape,
                                          self.n]])  # the count last

    @classmethod
    def from_vector(cls, v: np.ndarray) -> _Sums:
        k = len(THRESHOLDS)
        bce, correct, with_material, category_correct, with_category, shape_correct, with_shape, n = (
            float(x) for x in v[k:k + 8])
        return cls(v[:k].copy(), bce, correct, with_material, n, category_correct, with_category, shape_correct,
                   with_shape)


class Accumulator:
    """``update(probabilities, targets, material_logits, materials, categories, occluded,
    category_logits, shape_hits)`` per batch (category logits index
    :func:`mov3d.shapes.categories.category_names`; ``shape_hits`` per item: True/False whether the
    shape-library head named the target's entry, None where the target is no library shape)."""

    def __init__(self, material_names: list[str] | None = None):
        from mov3d.acoustics.materials import MATERIAL_NAMES

        self.material_names = list(material_names or MATERIAL_NAMES)
        self.groups: dict[str, _Sums] = {}
        m = len(self.material_names)
        self.confusion = np.zeros((m, m), np.int64)  # [true material, predicted material] counts

    def _group(self, key: str) -> _Sums:
        return self.groups.setdefault(key, _Sums())

    def update(self, probabilities, targets, material_logits=None, materials=None, categories=None,
               occluded=None, category_logits=None, shape_hits=None) -> None:
        import torch

        from mov3d.metrics.voxel import voxel_iou
        from mov3d.shapes.categories import category_ids

        p = torch.as_tensor(probabilities).float().clamp(1e-7, 1 - 1e-7)
        t = torch.as_tensor(targets).float()
        iou = voxel_iou(p, t > 0.5, list(THRESHOLDS)).cpu().numpy()
        bce = torch.nn.functional.binary_cross_entropy(p, t, reduction="none").flatten(1).mean(1).cpu().numpy()
        correct = None
        if material_logits is not None and materials is not None:
            predicted = torch.as_tensor(material_logits).argmax(1).cpu().numpy()
            truth = torch.as_tensor(materials).cpu().numpy()
            correct = predicted == truth
            m = len(self.material_names)
            ok = (truth >= 0) & (truth < m) & (predicted < m)
            np.add.at(self.confusion, (truth[ok], predicted[ok]), 1)
        category_hits = None
        if category_logits is not None and categories is not None:
            category_hits = torch.as_tensor(category_logits).argmax(1).cpu().numpy() == category_ids(categories)
        for i in range(len(iou)):
            c = None if correct is None else bool(correct[i])
            category = categories[i] if categories is not None else ""
            material = self.material_names[int(materials[i])] if materials is not None else ""
            keys = ["all", f"category/{category}"] + ([f"material/{material}"] if material else []) + [
                f"case/{x}" for x in
                                                       cases(category, material, bool(occluded[i]) if occluded
                                                             is not None else False)]
            cc = None if category_hits is None else bool(category_hits[i])
            sc = None if shape_hits is None or shape_hits[i] is None else bool(shape_hits[i])
            for key in keys:
                self._group(key).add(iou[i], float(bce[i]), c, cc, sc)

    def all_reduce(self) -> None:
        """Sum every group over the DDP ranks (each rank must call it; groups are unioned first)."""
        import torch
        import torch.distributed as dist

        if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
            return
        keys: list[list[str]] = [None] * dist.get_world_size()  # type: ignore[list-item]
        dist.all_gather_object(keys, sorted(self.groups))
        union = sorted(set().union(*keys))
        table = torch.tensor(np.stack([self._group(k).vector() for k in union]), dtype=torch.float64)
        dist.all_reduce(table)
        self.groups = {k: _Sums.from_vector(row) for k, row in zip(union, table.numpy(), strict=True)}
        confusion = torch.as_tensor(self.confusion)
        dist.all_reduce(confusion)
        self.confusion = confusion.numpy()

    def material_confusion(self) -> dict:
        """``{"materials": names, "counts": [[true i predicted j]], "accuracy": {name: recall}}`` over
        the items with a material prediction (empty counts for a model without a material head)."""
        rows = self.confusion.sum(1)
        return {"materials": self.material_names, "counts": self.confusion.tolist(),
                "accuracy": {name: (float(self.confusion[i, i] / rows[i]) if rows[i] else None)
                             for i, name in enumerate(self.material_names)}}

    def best_threshold(self) -> float:
        s = self.groups["all"]
        return float(THRESHOLDS[int(np.argmax(s.iou / max(s.n, 1)))])

    def summary(self, threshold: float, also: tuple[float, ...] = (0.3, 0.4)) -> dict[str, dict]:
        out = {}
        for key, s in sorted(self.groups.items()):
            row = {"n": int(s.n), f"iou@{threshold:g}": _at(s, threshold)}
            for t in also:
                row[f"iou@{t:g}"] = _at(s, t)
            row["bce"] = s.bce / max(s.n, 1)
            if s.with_material:
                row["material_accuracy"] = s.correct / s.with_material
            if s.with_category:
                row["category_accuracy"] = s.category_correct / s.with_category
            if s.with_shape:
                row["shape_accuracy"] = s.shape_correct / s.with_shape
            out[key] = row
        return out


def _at(s: _Sums, threshold: float) -> float:
    k = int(np.argmin(np.abs(np.asarray(THRESHOLDS) - threshold)))
    return float(s.iou[k] / max(s.n, 1))


def evaluate_model(model, data, *, batch_size: int = 16, device: str = "cpu", material_names: list[str] | None = None,
                   gallery: int = 0, loader=None):
    """Run ``model`` over ``data`` (a torch Dataset of mov3d items; or over ``loader``, e.g. one with a
    DistributedSampler) into an :class:`Accumulator`, summed over DDP ranks.

    Returns:
        (Accumulator, gallery items [(last frame (S, S), probabilities (N, N, N), target, category)]).
    """
    import torch

    acc = Accumulator(material_names)
    shown = []
    was_training = model.training
    model.eval()
    loader = loader if loader is not None else torch.utils.data.DataLoader(data, batch_size, shuffle=False)
    with torch.no_grad():
        for batch in loader:
            out = model(batch["frames"].to(device), batch["audio"].to(device))
            p = torch.sigmoid(out["occupancy_logits"]).cpu()
            logits = out.get("material_logits")
            category_logits = out.get("category_logits")
            shape_hits = None
            if out.get("shape_logits") is not None:
                index = model.library_index(batch["voxels"].to(device)).cpu()
                named = out["shape_logits"].argmax(1).cpu()
                shape_hits = [None if j < 0 else bool(j == k)
                              for j, k in zip(index.tolist(), named.tolist(), strict=True)]
            acc.update(p, batch["voxels"], None if logits is None else logits.cpu(), batch["material"],
                       list(batch["category"]), [bool(x) for x in batch["occluded"]],
                       None if category_logits is None else category_logits.cpu(), shape_hits)
            for i in range(min(len(p), gallery - len(shown))):
                shown.append((batch["frames"][i, -1, 0].numpy(), p[i].numpy(), batch["voxels"][i].numpy(),
                              batch["category"][i]))
    model.train(was_training)
    acc.all_reduce()
    return acc, shown
