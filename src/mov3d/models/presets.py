"""Named model settings. ``3d-mov`` keeps the paper's fixed choices (84² grayscale input, strides 4
and 2, a ConvLSTM, five 3D deconvolutions, 10-frame windows); ``tiny`` shrinks the widths so that a
model trains in minutes on a laptop CPU (tests and demos). Both turn on the zero-initialised audio
gate of AV add/concat models (not in the paper: without it AV trails V on our data, see
:class:`~mov3d.models.mov3d_net.ThreeDMOV`)."""

from __future__ import annotations

from mov3d.errors import UnknownNameError

# The one list of model names (CLI choices, config validation); models/mov3d_net.py maps each to its
# class. Kept here, free of torch, so that the CLI can list them without importing it.
MODEL_NAMES = ("3d-mov", "tl", "r2n2", "mean")

PRESETS: dict[str, dict] = {
    "3d-mov": {"channels": (32, 64, 64), "embed_dim": 256, "res": 32, "window": 10, "audio_gate": True},
    "tiny": {"channels": (8, 16, 16), "embed_dim": 64, "res": 32, "window": 4, "audio_gate": True},
    # between the two (twice tiny's widths, half the paper's): the capacity curve of docs/results.md
    "mid": {"channels": (16, 32, 32), "embed_dim": 128, "res": 32, "window": 10, "audio_gate": True},
    # the network of the best measured recipe (RECIPES["best"]): the shipped model's
    "best": {"channels": (8, 16, 16), "embed_dim": 64, "res": 32, "window": 10, "audio_gate": True},
}

# Training recipes: `mov3d train --preset NAME` takes these TrainConfig settings wherever their flags are not
# given. "best" is the recipe of the shipped model's base (session 11; the shipped model is it fine-tuned one
# epoch with generic objects, scripts/train_scale.sh seen-generic-ft-s0), chosen by the IoU of `mov3d
# reconstruct` itself (tracked boxes, the mix; benchmarks/reconstruct_quality on three sets:
# src/mov3d/weights/MODEL_CARD.md): half the windows hear the scene's mix, strong augmentation, a shape library
# of the training shapes (weight 0.5), 8 epochs of 8,000 windows.
RECIPES: dict[str, dict] = {
    "best": {"epochs": (0, 0, 8), "augment": "strong", "mix_audio": 0.5, "shape_weight": 0.5, "max_items": 8000,
             "val_items": 2000},
}


def recipe(name: str) -> dict:
    """The training settings of preset ``name`` (empty for a preset without a recipe)."""
    get_preset(name)
    return dict(RECIPES.get(name, {}))


def get_preset(name: str) -> dict:
    try:
        return dict(PRESETS[name])
    except KeyError:
        raise UnknownNameError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None


def frames_per_window(preset: str, window: int = 0) -> int:
    """``window`` when it is set (a run's ``--window``), else the preset's."""
    return int(window) or get_preset(preset)["window"]


def uses_audio_gate(settings: dict, variant: str, fusion: str) -> bool:
    """Whether a model of these preset ``settings`` gets the zero-initialised audio gate: AV with add
    or concat fusion, where the preset turns it on."""
    return bool(settings.get("audio_gate")) and variant == "av" and fusion != "mfb"


def summary(preset: str) -> list[dict]:
    """Parameter count and FLOPs (one sequence of ``window`` frames) of every model at ``preset``."""
    import torch

    from mov3d.models.mov3d_net import R2N2, MeanShape, ThreeDMOV, TLNetwork, count_parameters, estimate_flops

    p = get_preset(preset)
    t = p["window"]
    frames = torch.zeros(1, t, 1, 84, 84)
    audio = torch.zeros(1, t, 1, 84, 84)
    rows = []
    models = [(f"3d-mov-{v}" + (f" ({f})" if v == "av" else ""),
               ThreeDMOV(v, f, p["res"], channels=p["channels"], embed_dim=p["embed_dim"],
                         audio_gate=uses_audio_gate(p, v, f)))
              for v, f in (("av", "add"), ("av", "concat"), ("av", "mfb"), ("a", "add"), ("v", "add"))]
    models += [("tl+audio", TLNetwork(p["res"])), ("r2n2", R2N2(p["res"])), ("mean-shape", MeanShape(p["res"]))]
    for name, model in models:
        model.eval()
        rows.append({"model": name, "parameters": count_parameters(model),
                     "gflops_per_sequence": round(estimate_flops(model, frames, audio) / 1e9, 3), "frames": t})
    return rows
