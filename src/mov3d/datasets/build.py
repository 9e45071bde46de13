"""The one place that turns a dataset folder into a torch Dataset (training, validation and ``mov3d
eval`` alike): the manifest says which kind, the arguments say the rest."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec
from mov3d.errors import MovError, ParameterError


def build_dataset(root: str | os.PathLike, split: str, *, window: int, views: int = 1,
                  augment: bool | str | None = None,
                  seed: int = 0, max_items: int = 0, spec: InputSpec | None = None, required: bool | None = None,
                  max_samples: int = 0, mix_audio: float = 0.0):
    """A :class:`~mov3d.datasets.torch_data.SceneDataset` (``window`` frames per item) or
    :class:`~mov3d.datasets.torch_data.SingleViewDataset` (``views`` views per item) over ``root``'s
    ``split``, cut to ``max_items`` spread evenly over it (0: all). When augmenting (the training
    split), the cut is an :class:`EpochSpread`: each epoch draws other items, so that the epochs of a
    run together see the whole split instead of the same ``max_items`` again and again.

    Args:
        augment: random crop jitter and view choice (``True``, ``"shift"``; ``"strong"`` also zooms and
            changes the look; see :data:`~mov3d.datasets.torch_data.AUGMENTS`); default: ``"shift"`` for the
            training split only.
        required: a split without finished samples is an error; default: only for ``"train"``
            (otherwise None is returned).
        max_samples: only the split's first this many samples (scenes or shapes; 0: all), before
            ``max_items`` (a learning curve over data size: smaller sets are nested in larger ones).
        mix_audio: scene data: the probability that an item hears the scene's mix instead of its
            object's own sound (:func:`~mov3d.datasets.preprocess.scene_mix_arrays`).
    """
    from mov3d.datasets.torch_data import SceneDataset, SingleViewDataset, read_manifest

    root = Path(root)
    kind = read_manifest(root).get("kind")
    augment = split == "train" if augment is None else augment
    required = split == "train" if required is None else required
    try:
        if kind == "scenes":
            data = SceneDataset(root, split, window=window, augment=augment, seed=seed, spec=spec,
                                max_samples=max_samples, mix_audio=mix_audio)
        elif kind == "single":
            if mix_audio:
                raise ParameterError(f"{root}: mix_audio applies to scene data, this is a single-view set")
            data = SingleViewDataset(root, split, views=views, augment=augment, seed=seed, spec=spec,
                                     max_samples=max_samples)
        else:
            raise MovError(f"{root}: unknown dataset kind {kind!r}")
    except MovError as exc:
        if not required and "no finished samples" in str(exc):
            return None
        raise
    if data.augment != "none" and max_items and len(data) > max_items:
        return EpochSpread(data, max_items, seed)
    return spread(data, max_items)


class EpochSpread:
    """``max_items`` items of ``data`` spread evenly over it, other ones each epoch.

    The items are cut into ``max_items`` equal runs of consecutive indices (consecutive items are
    windows of the same scene or views of the same shape) and one item is taken from each run, at
    the same offset into every run. The offsets of successive epochs (the key's last number) step by
    the golden ratio from a start drawn from ``seed`` and the key's other numbers (the stage): a
    low-discrepancy sequence, so that ``len(data) / max_items`` epochs meet nearly every item once
    (random offsets would meet only ~63% of them). The subset is as spread out as :func:`spread`'s,
    reproducible, and a resumed run draws what an uninterrupted one draws.
    """

    def __init__(self, data, max_items: int, seed: int = 0):
        if not isinstance(max_items, int) or max_items < 1:
            raise ParameterError(f"max_items must be a positive integer, got {max_items!r}")
        self.dataset, self.max_items, self.seed = data, min(max_items, len(data)), seed
        self.indices: list[int] = []
        self.set_epoch(0)

    def set_epoch(self, *key: int) -> None:
        *stage, epoch = key
        offset = (np.random.default_rng([self.seed, 7919, *stage]).random() + epoch * 0.6180339887498949) % 1.0
        picks = np.floor((np.arange(self.max_items) + offset) * (len(self.dataset) / self.max_items)).astype(int)
        self.indices = np.minimum(picks, len(self.dataset) - 1).tolist()

    def __len__(self) -> int:
        return self.max_items

    def __getitem__(self, index: int):
        return self.dataset[self.indices[index]]


def spread(data, max_items: int):
    """At most ``max_items`` items of ``data``, evenly spread over all of it (not the first ones; 0: all)."""
    if isinstance(max_items, bool) or not isinstance(max_items, int | np.integer) or max_items < 0:
        raise ParameterError(f"max_items must be a whole number >= 0 (0: all), got {max_items!r}")
    if not max_items or len(data) <= max_items:
        return data
    import torch

    picks = np.linspace(0, len(data) - 1, max_items).round().astype(int)
    return torch.utils.data.Subset(data, sorted(set(picks.tolist())))
