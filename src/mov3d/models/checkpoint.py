"""Checkpoint IO: one format for every model, written atomically, loaded with ``weights_only=True``.

A checkpoint is a dict:

- ``model_name``, ``model_args``: what :func:`mov3d.models.build_model` needs to rebuild the model;
- ``state_dict``: its weights;
- ``input_spec``: the :class:`~mov3d.datasets.inputs.InputSpec` its inputs were made with (so that
  evaluation and ``mov3d reconstruct`` make the same inputs);
- ``labels``: ``{"materials": [...], "categories": [...]}``, the names of the material and category
  heads' outputs, in order (so that adding or reordering a material in the table never relabels an
  existing model);
- ``config`` (the training run's resolved config), ``stage``, ``epoch``, ``step``, and whatever else
  the writer adds (``optimizer``, ``threshold``, ``figures``).

A checkpoint saved before ``input_spec`` and ``labels`` existed still loads: it gets the inputs it
was trained with (:data:`~mov3d.datasets.inputs.LEGACY_INPUT_SPEC`) and the label lists of that time
(the first ``n`` materials of the table, the package's category list), and a line in ``notes`` says so.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import LEGACY_INPUT_SPEC, InputSpec
from mov3d.errors import MovError


def head_labels(model) -> dict[str, list[str]]:
    """The label lists of a freshly built model's heads: today's material table and category list,
    cut to the heads' sizes (empty for a model without that head)."""
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.shapes.categories import category_names

    out = {}
    for key, head, names in (("materials", "material_head", MATERIAL_NAMES), ("categories", "category_head",
                                                                             category_names())):
        layer = getattr(model, head, None)
        size = layer.out_features if layer is not None else 0
        if size > len(names):
            raise MovError(f"the model's {head} has {size} outputs, but there are only {len(names)} {key}")
        out[key] = list(names)[:size]
    return out


def save_checkpoint(path: str | os.PathLike, model, *, model_name: str, model_args: dict, input_spec: InputSpec,
                    labels: dict[str, list[str]] | None = None, **fields) -> Path:
    """Write ``model``'s checkpoint to ``path`` atomically (``fields``: config, stage, optimizer, ...)."""
    import torch

    from mov3d.fileio import atomic_file

    ckpt = {"model_name": model_name, "model_args": model_args, "input_spec": input_spec.to_dict(),
            "labels": labels if labels is not None else head_labels(model), **fields,
            "state_dict": model.state_dict()}
    with atomic_file(path) as tmp:
        torch.save(ckpt, tmp)
    return Path(path)


def load_checkpoint(path: str | os.PathLike):
    """(model, checkpoint dict) from a checkpoint file; clear errors for a wrong or corrupt file.

    The dict always has ``input_spec`` (a dict), ``labels`` and ``notes`` (a list of strings, empty
    for a checkpoint of the current format)."""
    from mov3d.fileio import build_checked, load_torch_file, load_weights
    from mov3d.models.mov3d_net import MODELS, build_model

    ckpt = load_torch_file(path, "mov3d checkpoint")
    if "model_name" not in ckpt or "state_dict" not in ckpt or "model_args" not in ckpt:
        raise MovError(f"{path} is not a mov3d checkpoint (no model_name/model_args/state_dict)")
    if not isinstance(ckpt["model_name"], str) or ckpt["model_name"] not in MODELS:
        raise MovError(f"{path}: unknown model {ckpt['model_name']!r} (known: {', '.join(MODELS)})")
    model = build_checked(lambda **a: build_model(ckpt["model_name"], **a), ckpt["model_args"], path, "model")
    if "packed_bits" in ckpt:
        ckpt["state_dict"] = unpack_bits(ckpt["state_dict"], ckpt.pop("packed_bits"), path)
    load_weights(model, ckpt["state_dict"], path, f"model {ckpt['model_name']}")
    notes = []
    if "input_spec" not in ckpt:
        ckpt["input_spec"] = LEGACY_INPUT_SPEC.to_dict()
        notes.append(f"{Path(path).name} was saved before checkpoints recorded their input spec: assuming the "
                     "inputs of that time (8-bit crops, loudness referenced to the patches at every frame)")
    try:  # validates; every field present (those a checkpoint predates take their defaults)
        ckpt["input_spec"] = InputSpec.from_dict(ckpt["input_spec"]).to_dict()
    except MovError as exc:
        raise MovError(f"{path}: its input spec is invalid ({exc})") from None
    if "labels" not in ckpt:
        ckpt["labels"] = head_labels(model)
        notes.append(f"{Path(path).name} was saved before checkpoints carried their label lists: assuming the "
                     "material table and category list of that time (first entries, in today's order)")
    expected = head_labels(model)
    if not isinstance(ckpt["labels"], dict):
        raise MovError(f"{path}: 'labels' must map materials/categories to lists of names")
    for key in ("materials", "categories"):
        names = ckpt["labels"].get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise MovError(f"{path}: labels[{key!r}] must be a list of names")
        if len(names) != len(expected[key]):
            raise MovError(f"{path}: {len(names)} {key} labels for a head of {len(expected[key])} outputs")
    ckpt["notes"] = notes
    return model, ckpt


def input_spec_of(ckpt: dict) -> InputSpec:
    """The :class:`InputSpec` of a loaded checkpoint."""
    return InputSpec.from_dict(ckpt["input_spec"])


PACKED_BUFFERS = ("library",)  # uint8 {0, 1} buffers an exported checkpoint stores as bits (the shape library)


def pack_bits(state: dict) -> tuple[dict, dict]:
    """``state`` with each buffer of :data:`PACKED_BUFFERS` that holds only 0 and 1 stored as bits
    (``numpy.packbits`` of its flattened values: an eighth of the bytes), and ``{name: shape}`` of those
    packed, for :func:`unpack_bits`. A 315-shape 32³ library is 10.3 MB as bytes, 1.3 MB as bits."""
    import torch

    out, shapes = dict(state), {}
    for name, tensor in state.items():
        if name.split(".")[-1] in PACKED_BUFFERS and tensor.dtype == torch.uint8 and bool((tensor <= 1).all()):
            out[name] = torch.from_numpy(np.packbits(tensor.numpy().reshape(-1)))
            shapes[name] = list(tensor.shape)
    return out, shapes


def unpack_bits(state: dict, shapes, path) -> dict:
    """The inverse of :func:`pack_bits`; a clear :class:`MovError` when the record does not fit."""
    import torch

    if not isinstance(shapes, dict):
        raise MovError(f"{path}: 'packed_bits' must map weight names to shapes")
    out = dict(state)
    for name, shape in shapes.items():
        tensor = state.get(name)
        if (not isinstance(shape, list | tuple) or not all(isinstance(n, int) and n >= 0 for n in shape)
                or not isinstance(tensor, torch.Tensor) or tensor.dtype != torch.uint8 or tensor.dim() != 1):
            raise MovError(f"{path}: packed weight {name!r} is not a 1-D uint8 tensor with a shape")
        count = int(np.prod(shape))
        if tensor.numel() != (count + 7) // 8:
            raise MovError(f"{path}: packed weight {name!r} holds {tensor.numel()} bytes, not the "
                           f"{(count + 7) // 8} that {count} bits need")
        bits = np.unpackbits(tensor.numpy(), count=count)
        out[name] = torch.from_numpy(bits.reshape(shape))
    return out


def export_checkpoint(src: str | os.PathLike, dst: str | os.PathLike, *, half: bool = True, **extra) -> Path:
    """A checkpoint for shipping: the weights (float16 by default: half the bytes; they load into
    the float32 model unchanged in use), the shape library as bits (:func:`pack_bits`), constructor
    arguments, config, input spec and labels, no optimizer state, plus ``extra`` fields (e.g. the
    validation-chosen ``threshold`` and figures)."""
    import torch

    from mov3d.fileio import atomic_file

    model, ckpt = load_checkpoint(src)
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}
    state, packed = pack_bits(state)
    out = {k: v for k, v in ckpt.items() if k not in ("optimizer", "state_dict", "notes", "packed_bits")}
    out.update(state_dict=state, **extra)
    if packed:
        out["packed_bits"] = packed
    with atomic_file(dst) as tmp:
        torch.save(out, tmp)
    return Path(dst)
