"""Training: the paper's three stages, resumable, reproducible, on one or many processes.

Stages for 3D-MOV (Section V-B): ``autoencoder`` (MSE on the reconstructed frames and spectrograms),
``decoder`` (BCE on the voxels + cross-entropy on the material, the convolutional/recurrent encoders
frozen), ``joint`` (everything, all losses). T-L: voxel autoencoder, then the image/audio encoders
regress its embedding, then joint BCE. 3D-R2N2: BCE throughout. Mean shape: fitted, not trained.

A run folder holds ``config.json`` (resolved), ``env.json`` (git commit, versions), ``log.csv``,
TensorBoard events when ``tensorboard`` is installed, and ``checkpoints/last.pt`` (model constructor
arguments, config, stage, epoch, step, model and optimizer state; loads with ``weights_only=True``).
Every epoch's data order is drawn from ``(seed, stage, epoch)``, so a run resumed from its last
checkpoint ends exactly where an uninterrupted one does.

Multi-process: run under ``torchrun``; gloo on CPU, NCCL on CUDA; rank 0 writes.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError

STAGES = ("autoencoder", "decoder", "joint")


@dataclass
class TrainConfig:
    """Everything a run depends on (written to ``config.json``)."""

    data: str = ""
    preset: str = "tiny"
    model: str = "3d-mov"
    variant: str = "av"
    fusion: str = "add"
    epochs: tuple[int, int, int] = (2, 4, 2)
    batch_size: int = 16
    lr: float = 1e-3
    material_weight: float = 0.2
    recon_weight: float = 0.1
    seed: int = 0
    device: str = "cpu"
    views: int = 1
    window: int = 0  # 0: the preset's
    max_items: int = 0  # 0: all; else that many items spread evenly over the split (quick runs, tests)
    thresholds: tuple[float, ...] = (0.3, 0.4, 0.5)
    modality_dropout: float = 0.0
    unimodal_weight: float = 0.0  # AV: weight of the BCE of each modality decoded alone (auxiliary)
    category_weight: float = 0.0  # 3D-MOV: weight of the auxiliary shape-category cross-entropy (0: no head)
    model_options: dict = field(default_factory=dict)  # more ThreeDMOV arguments (code_norm, code_dropout)
    # more datasets whose training splits join ``data``'s (validation and test stay ``data``'s; max_items
    # limits each); a single-view set mixed into scene training gives ``window`` views per item
    extra_data: tuple[str, ...] = ()

    def validate(self) -> TrainConfig:
        from mov3d.models.presets import get_preset

        get_preset(self.preset)
        if self.model not in ("3d-mov", "tl", "r2n2", "mean"):
            raise ParameterError(f"unknown model {self.model!r}; known: 3d-mov, tl, r2n2, mean")
        if self.variant not in ("av", "a", "v") or self.fusion not in ("add", "concat", "mfb"):
            raise ParameterError("variant must be av|a|v and fusion add|concat|mfb")
        if len(self.epochs) != 3 or min(self.epochs) < 0:
            raise ParameterError("epochs must be three non-negative counts (autoencoder, decoder, joint)")
        if self.batch_size < 1 or not self.lr > 0:
            raise ParameterError("batch_size and lr must be positive")
        if self.category_weight < 0 or (self.category_weight > 0 and self.model != "3d-mov"):
            raise ParameterError("category_weight must be >= 0, and only 3d-mov models have a category head")
        return self


def _env_info() -> dict:
    import numpy
    import torch

    from mov3d import __version__

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"mov3d": __version__, "git_commit": commit, "python": sys.version.split()[0], "torch": torch.__version__,
            "numpy": numpy.__version__, "platform": sys.platform}


def _dataset(config: TrainConfig, split: str, *, views: int | None = None):
    from mov3d.datasets.torch_data import SceneDataset, SingleViewDataset, read_manifest
    from mov3d.models.presets import frames_per_window

    root = Path(config.data)
    kind = read_manifest(root).get("kind")
    try:
        if kind == "scenes":
            data = SceneDataset(root, split, window=frames_per_window(config.preset, config.window),
                                augment=split == "train", seed=config.seed)
        elif kind == "single":
            data = SingleViewDataset(root, split, views=views or config.views, augment=split == "train",
                                     seed=config.seed)
        else:
            raise MovError(f"{root}: unknown dataset kind {kind!r}")
    except MovError as exc:
        if split != "train" and "no finished samples" in str(exc):
            return None
        raise
    return _spread(data, config.max_items)


def _spread(data, max_items: int):
    """At most ``max_items`` items of ``data``, evenly spread over all of it (not the first ones)."""
    if not max_items or len(data) <= max_items:
        return data
    import torch

    picks = np.linspace(0, len(data) - 1, max_items).round().astype(int)
    return torch.utils.data.Subset(data, sorted(set(picks.tolist())))


def _training_set(config: TrainConfig):
    """``data``'s training split joined by those of ``extra_data``, each spread to ``max_items``."""
    if not config.extra_data:
        return _dataset(config, "train")
    import torch

    from mov3d.datasets.torch_data import read_manifest
    from mov3d.models.presets import frames_per_window

    main = _dataset(config, "train")
    scenes = read_manifest(config.data).get("kind") == "scenes"
    views = frames_per_window(config.preset, config.window) if scenes else config.views
    parts = [main]
    for root in config.extra_data:
        extra = _dataset(replace(config, data=str(root)), "train", views=views)
        for key in ("frames", "voxels"):
            if tuple(extra[0][key].shape) != tuple(main[0][key].shape):
                raise MovError(f"{root}: its items' {key} are {tuple(extra[0][key].shape)}, "
                               f"{config.data}'s are {tuple(main[0][key].shape)}; they cannot be trained together")
        parts.append(extra)
    return torch.utils.data.ConcatDataset(parts)


def model_args(config: TrainConfig, res: int) -> dict:
    from mov3d.models.presets import get_preset, uses_audio_gate
    from mov3d.shapes.categories import category_names

    p = get_preset(config.preset)
    if config.model == "3d-mov":
        gate = {"audio_gate": True} if uses_audio_gate(p, config.variant, config.fusion) else {}
        categories = {"n_categories": len(category_names())} if config.category_weight > 0 else {}
        return {"variant": config.variant, "fusion": config.fusion, "res": res, "channels": tuple(p["channels"]),
                "embed_dim": p["embed_dim"], "modality_dropout": config.modality_dropout,
                **gate, **categories, **config.model_options}
    return {"res": res}


def load_checkpoint(path: str | os.PathLike):
    """(model, checkpoint dict) from a checkpoint file; clear errors for a wrong or corrupt file."""
    from mov3d.fileio import load_torch_file
    from mov3d.models.mov3d_net import build_model

    ckpt = load_torch_file(path, "mov3d checkpoint")
    if "model_name" not in ckpt or "state_dict" not in ckpt:
        raise MovError(f"{path} is not a mov3d checkpoint (no model_name/state_dict)")
    model = build_model(ckpt["model_name"], **ckpt["model_args"])
    try:
        model.load_state_dict(ckpt["state_dict"])
    except RuntimeError as exc:
        raise MovError(f"{path} does not fit model {ckpt['model_name']} {ckpt['model_args']}: {exc}") from None
    return model, ckpt


class Trainer:
    """Builds the model, data and optimizer from a :class:`TrainConfig` and runs the stages."""

    def __init__(self, config: TrainConfig, out: str | os.PathLike, *, progress: bool = True):
        import torch

        self.config = config.validate()
        self.out = Path(out)
        self.progress = progress
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if config.device.startswith("cuda") else "gloo"
            torch.distributed.init_process_group(backend)
        if config.device.startswith("cuda") and not torch.cuda.is_available():
            raise MovError("--device cuda was asked for, but no CUDA device is available")
        self.device = torch.device(config.device if not config.device.startswith("cuda") or self.world == 1
                                   else f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}")
        torch.manual_seed(config.seed)
        self.train_data = _training_set(config)
        self.val_data = _dataset(config, "val")
        res = int(self.train_data[0]["voxels"].shape[-1])
        from mov3d.models.mov3d_net import build_model

        self.model_name = config.model
        self.model_args = model_args(config, res)
        self.model = build_model(config.model, **self.model_args).to(self.device)
        self.state = {"stage": 0, "epoch": 0, "step": 0}
        self.log_rows: list[dict] = []

    # -- helpers ----------------------------------------------------------------------------------
    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def _loader(self, data, stage: int, epoch: int, shuffle: bool):
        import torch

        base = data.dataset if isinstance(data, torch.utils.data.Subset) else data
        for part in base.datasets if isinstance(base, torch.utils.data.ConcatDataset) else [base]:
            if hasattr(part, "set_epoch"):
                part.set_epoch(stage, epoch)

        generator = torch.Generator().manual_seed(self.config.seed * 1000 + stage * 100 + epoch)
        if self.world > 1:
            sampler = torch.utils.data.distributed.DistributedSampler(data, self.world, self.rank, shuffle=shuffle,
                                                                      seed=self.config.seed * 1000 + stage * 100)
            sampler.set_epoch(epoch)
            return torch.utils.data.DataLoader(data, self.config.batch_size, sampler=sampler)
        return torch.utils.data.DataLoader(data, self.config.batch_size, shuffle=shuffle, generator=generator)

    def _trainable(self, stage: str):
        m = self.model
        if self.model_name != "3d-mov":
            return list(m.parameters())
        ae = [p for e in (m.visual, m.audio) if e is not None for p in e.parameters()]
        if stage == "autoencoder":
            return ae
        if stage == "decoder":
            ids = {id(p) for p in ae}
            return [p for p in m.parameters() if id(p) not in ids]
        return list(m.parameters())

    def _loss(self, stage: str, batch: dict, model) -> tuple:
        import torch
        from torch.nn import functional as F

        from mov3d.shapes.categories import category_ids

        frames = batch["frames"].to(self.device)
        audio = batch["audio"].to(self.device)
        voxels = batch["voxels"].to(self.device)
        parts: dict[str, torch.Tensor] = {}
        if self.model_name == "tl" and stage != "joint":
            core = model.module if hasattr(model, "module") else model
            z, logits = core.autoencode(voxels)
            if stage == "autoencoder":
                parts["bce"] = F.binary_cross_entropy_with_logits(logits, voxels)
            else:
                parts["embed_mse"] = F.mse_loss(core.embed(frames, audio), z.detach())
            return sum(parts.values()), parts, logits
        aux = (self.model_name == "3d-mov" and stage != "autoencoder" and self.config.unimodal_weight > 0
               and self.config.variant == "av")
        out = model(frames, audio, unimodal=True) if aux else model(frames, audio)
        if aux:
            for key in ("v", "a"):
                parts[f"bce_{key}_alone"] = self.config.unimodal_weight * F.binary_cross_entropy_with_logits(
                    out[f"occupancy_logits_{key}"], voxels)
        if self.model_name == "3d-mov" and stage == "autoencoder":
            for key, target in (("frames_recon", frames), ("audio_recon", audio)):
                if out[key] is not None:
                    parts[f"mse_{key.split('_')[0]}"] = F.mse_loss(out[key], target)
            return sum(parts.values()), parts, out["occupancy_logits"]
        parts["bce"] = F.binary_cross_entropy_with_logits(out["occupancy_logits"], voxels)
        if out.get("material_logits") is not None:
            parts["material_ce"] = self.config.material_weight * F.cross_entropy(
                out["material_logits"], batch["material"].to(self.device))
        if out.get("category_logits") is not None:
            parts["category_ce"] = self.config.category_weight * F.cross_entropy(
                out["category_logits"], torch.as_tensor(category_ids(batch["category"])).to(self.device),
                ignore_index=-1)
        if self.model_name == "3d-mov" and stage == "joint":
            for key, target in (("frames_recon", frames), ("audio_recon", audio)):
                if out[key] is not None:
                    parts[f"mse_{key.split('_')[0]}"] = self.config.recon_weight * F.mse_loss(out[key], target)
        return sum(parts.values()), parts, out["occupancy_logits"]

    # -- checkpoints ------------------------------------------------------------------------------
    def save(self, name: str = "last.pt", optimizer=None) -> None:
        import torch

        if not self.is_main:
            return
        from mov3d.fileio import atomic_file

        ckpt = {"model_name": self.model_name, "model_args": self.model_args,
                "config": json.loads(json.dumps(asdict(self.config))), **self.state,
                "state_dict": self.model.state_dict(),
                "optimizer": optimizer.state_dict() if optimizer is not None else None}
        path = self.out / "checkpoints" / name
        with atomic_file(path) as tmp:
            torch.save(ckpt, tmp)

    def try_resume(self):
        path = self.out / "checkpoints" / "last.pt"
        if not path.is_file():
            return None
        model, ckpt = load_checkpoint(path)
        if ckpt["model_name"] != self.model_name or json.dumps(ckpt["model_args"]) != json.dumps(self.model_args):
            raise MovError(f"{path} belongs to another model ({ckpt['model_name']} {ckpt['model_args']}); "
                           "use a new --out")
        self.model.load_state_dict(ckpt["state_dict"])
        self.state = {k: ckpt[k] for k in ("stage", "epoch", "step")}
        return ckpt.get("optimizer")

    # -- running ----------------------------------------------------------------------------------
    def evaluate(self) -> dict:
        import torch

        from mov3d.evaluate.metrics import voxel_iou
        from mov3d.shapes.categories import category_ids

        data = self.val_data if self.val_data is not None else self.train_data
        self.model.eval()
        ious, n, correct, cat_correct = torch.zeros(len(self.config.thresholds)), 0, 0, 0
        with torch.no_grad():
            for batch in self._loader(data, 9, 0, shuffle=False):
                out = self.model(batch["frames"].to(self.device), batch["audio"].to(self.device))
                iou = voxel_iou(torch.sigmoid(out["occupancy_logits"]).cpu(), batch["voxels"] > 0.5,
                                list(self.config.thresholds))
                ious += iou.sum(0)
                n += iou.shape[0]
                if out.get("material_logits") is not None:
                    correct += int((out["material_logits"].argmax(1).cpu() == batch["material"]).sum())
                if out.get("category_logits") is not None:
                    predicted = out["category_logits"].argmax(1).cpu()
                    cat_correct += int((predicted.numpy() == category_ids(batch["category"])).sum())
        self.model.train()
        if self.world > 1:  # each rank saw its shard: sum over ranks
            totals = torch.cat([ious, torch.tensor([float(n), float(correct), float(cat_correct)])])
            torch.distributed.all_reduce(totals)
            ious, n, correct, cat_correct = totals[:-3], int(totals[-3]), int(totals[-2]), int(totals[-1])
        metrics = {f"iou@{t}": float(v / max(n, 1)) for t, v in zip(self.config.thresholds, ious, strict=True)}
        if getattr(self.model, "material_head", None) is not None:
            metrics["material_accuracy"] = correct / max(n, 1)
        if getattr(self.model, "category_head", None) is not None:
            metrics["category_accuracy"] = cat_correct / max(n, 1)
        return metrics

    def run(self) -> dict:
        import torch
        from tqdm import tqdm

        if self.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.json").write_text(json.dumps(asdict(self.config), indent=2) + "\n")
            (self.out / "env.json").write_text(json.dumps(_env_info(), indent=2) + "\n")
        if self.model_name == "mean":
            stack = torch.stack([self.train_data[i]["voxels"] for i in range(len(self.train_data))])
            self.model.fit(stack)
            self.save()
            return self.evaluate()
        opt_state = self.try_resume()
        writer = self._tensorboard()
        model = self.model
        if self.world > 1:
            model = torch.nn.parallel.DistributedDataParallel(self.model, find_unused_parameters=True)
        stages = STAGES if self.model_name in ("3d-mov", "tl") else ("joint",)
        epochs = dict(zip(STAGES, self.config.epochs, strict=True))
        if stages == ("joint",):
            epochs = {"joint": sum(self.config.epochs)}
        metrics = {}
        for s_index, stage in enumerate(stages):
            if s_index < self.state["stage"]:
                continue
            params = self._trainable(stage)
            for p in self.model.parameters():
                p.requires_grad_(any(p is q for q in params))
            optimizer = torch.optim.Adam(params, lr=self.config.lr)
            if opt_state is not None and self.state["stage"] == s_index:
                optimizer.load_state_dict(opt_state)
            opt_state = None
            start_epoch = self.state["epoch"] if self.state["stage"] == s_index else 0
            for epoch in range(start_epoch, epochs[stage]):
                loader = self._loader(self.train_data, s_index, epoch, shuffle=True)
                bar = tqdm(loader, desc=f"{stage} {epoch + 1}/{epochs[stage]}", disable=not (self.progress and
                                                                                          self.is_main))
                total, count = 0.0, 0
                for batch in bar:
                    loss, parts, _ = self._loss(stage, batch, model)
                    if not torch.isfinite(loss):
                        raise MovError(f"the loss became {loss.item()} at {stage} epoch {epoch + 1}, step "
                                       f"{self.state['step']} ({ {k: v.item() for k, v in parts.items()} }); "
                                       "lower --lr or check the data")
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()
                    self.state["step"] += 1
                    total += loss.item() * len(batch["voxels"])
                    count += len(batch["voxels"])
                    bar.set_postfix(loss=f"{loss.item():.4f}")
                metrics = self.evaluate() if stage != "autoencoder" else {}
                row = {"stage": stage, "epoch": epoch + 1, "step": self.state["step"],
                       "train_loss": round(total / max(count, 1), 6), **{k: round(v, 5) for k, v in metrics.items()}}
                self._log(row, writer)
                self.state.update(stage=s_index, epoch=epoch + 1)
                self.save(optimizer=optimizer)
            self.state.update(stage=s_index + 1, epoch=0)
            self.save()
        if self.world > 1:
            # Gradients are averaged, so the parameters agree; BatchNorm's running statistics are
            # each rank's own: take rank 0's, so that every rank holds the same model.
            for buffer in self.model.buffers():
                torch.distributed.broadcast(buffer, 0)
            self._write_rank_digest()
        if writer is not None:
            writer.close()
        return metrics or self.evaluate()

    def _tensorboard(self):
        if not self.is_main:
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            return None
        return SummaryWriter(str(self.out / "tensorboard"))

    def _log(self, row: dict, writer) -> None:
        if not self.is_main:
            return
        self.log_rows.append(row)
        path = self.out / "log.csv"
        new = not path.exists()
        keys = ["stage", "epoch", "step", "train_loss", *[f"iou@{t}" for t in self.config.thresholds],
                "material_accuracy"] + (["category_accuracy"] if self.config.category_weight > 0 else [])
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        if writer is not None:
            for k, v in row.items():
                if isinstance(v, float):
                    writer.add_scalar(f"{row['stage']}/{k}", v, row["step"])

    def _write_rank_digest(self) -> None:
        import hashlib

        import torch

        h = hashlib.sha256()
        for name, tensor in sorted(self.model.state_dict().items()):
            h.update(name.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / f"weights_rank{self.rank}.sha256").write_text(h.hexdigest() + "\n")
        torch.distributed.barrier()


def export_checkpoint(src: str | os.PathLike, dst: str | os.PathLike, *, half: bool = True, **extra) -> Path:
    """A checkpoint for shipping: the weights (float16 by default: half the bytes; they load into
    the float32 model unchanged in use), constructor arguments and config, no optimizer state, plus
    ``extra`` fields (e.g. the validation-chosen ``threshold`` and figures)."""
    import torch

    from mov3d.fileio import atomic_file

    model, ckpt = load_checkpoint(src)
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}
    out = {k: v for k, v in ckpt.items() if k not in ("optimizer", "state_dict")}
    out.update(state_dict=state, **extra)
    with atomic_file(dst) as tmp:
        torch.save(out, tmp)
    return Path(dst)


def train(config: TrainConfig, out: str | os.PathLike, *, progress: bool = True) -> dict:
    """Run (or resume) a training run; returns the final validation metrics."""
    start = time.perf_counter()
    metrics = Trainer(config, out, progress=progress).run()
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    return metrics


__all__ = ["TrainConfig", "Trainer", "train", "load_checkpoint", "export_checkpoint", "STAGES"]
