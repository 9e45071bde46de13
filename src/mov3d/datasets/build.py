"""The one place that turns a dataset folder into a torch Dataset (training, validation and ``mov3d
eval`` alike): the manifest says which kind, the arguments say the rest."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec
from mov3d.errors import MovError


def build_dataset(root: str | os.PathLike, split: str, *, window: int, views: int = 1, augment: bool | None = None,
                  seed: int = 0, max_items: int = 0, spec: InputSpec | None = None, required: bool | None = None,
                  max_samples: int = 0):
    """A :class:`~mov3d.datasets.torch_data.SceneDataset` (``window`` frames per item) or
    :class:`~mov3d.datasets.torch_data.SingleViewDataset` (``views`` views per item) over ``root``'s
    ``split``, cut to ``max_items`` spread evenly over it (0: all).

    Args:
        augment: random crop jitter and view choice; default: on for the training split only.
        required: a split without finished samples is an error; default: only for ``"train"``
            (otherwise None is returned).
        max_samples: only the split's first this many samples (scenes or shapes; 0: all), before
            ``max_items`` (a learning curve over data size: smaller sets are nested in larger ones).
    """
    from mov3d.datasets.torch_data import SceneDataset, SingleViewDataset, read_manifest

    root = Path(root)
    kind = read_manifest(root).get("kind")
    augment = split == "train" if augment is None else augment
    required = split == "train" if required is None else required
    try:
        if kind == "scenes":
            data = SceneDataset(root, split, window=window, augment=augment, seed=seed, spec=spec,
                                max_samples=max_samples)
        elif kind == "single":
            data = SingleViewDataset(root, split, views=views, augment=augment, seed=seed, spec=spec,
                                     max_samples=max_samples)
        else:
            raise MovError(f"{root}: unknown dataset kind {kind!r}")
    except MovError as exc:
        if not required and "no finished samples" in str(exc):
            return None
        raise
    return spread(data, max_items)


def spread(data, max_items: int):
    """At most ``max_items`` items of ``data``, evenly spread over all of it (not the first ones)."""
    if not max_items or len(data) <= max_items:
        return data
    import torch

    picks = np.linspace(0, len(data) - 1, max_items).round().astype(int)
    return torch.utils.data.Subset(data, sorted(set(picks.tolist())))
