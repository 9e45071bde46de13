"""Training: each model's stages (the paper's three for 3D-MOV), resumable, reproducible, on one or many
processes.

The model owns its stages, which parameters each trains and its loss
(:mod:`mov3d.models.mov3d_net`: ``stages``, ``trainable_parameters``, ``training_loss``); the
:class:`Trainer` receives a built model and datasets (:meth:`Trainer.from_config` builds them from a
:class:`TrainConfig`) and runs the stages. Validation goes through the same
:func:`mov3d.metrics.evaluate_model` as ``mov3d eval``, so ``log.csv`` and the eval report agree.

A run folder holds ``config.json`` (resolved), ``env.json`` (git commit, versions), ``log.csv``,
TensorBoard events when ``tensorboard`` is installed, and ``checkpoints/last.pt``
(:mod:`mov3d.models.checkpoint`: constructor arguments, input spec, label lists, config, stage,
epoch, step, model and optimizer state; loads with ``weights_only=True``). Every epoch's data order
is drawn from ``(seed, stage, epoch)``, so a run resumed from its last checkpoint ends exactly where
an uninterrupted one does.

Multi-process: run under ``torchrun``; gloo on CPU, NCCL on CUDA; rank 0 writes.
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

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
    max_samples: int = 0  # 0: all; else only the training split's first that many scenes/shapes (data curves)
    val_items: int = 0  # validation items per evaluation, spread over the split (0: max_items)
    thresholds: tuple[float, ...] = (0.3, 0.4, 0.5)
    modality_dropout: float = 0.0
    unimodal_weight: float = 0.0  # AV: weight of the BCE of each modality decoded alone (auxiliary)
    category_weight: float = 0.0  # 3D-MOV: weight of the auxiliary shape-category cross-entropy (0: no head)
    shape_weight: float = 0.0  # 3D-MOV: weight of the shape-library head's cross-entropy (0: no library)
    model_options: dict = field(default_factory=dict)  # more ThreeDMOV arguments (code_norm, code_dropout)
    # more datasets whose training splits join ``data``'s (validation and test stay ``data``'s; max_items
    # limits each); a single-view set mixed into scene training gives ``window`` views per item
    extra_data: tuple[str, ...] = ()
    inputs: dict = field(default_factory=dict)  # InputSpec fields that differ from its defaults
    augment: str = "shift"  # training crops: none | shift | strong (datasets.torch_data.AUGMENTS)
    mix_audio: float = 0.0  # scene data: probability that a training window hears the scene's mix, not its own sound
    init: str = ""  # a checkpoint whose weights start the model (fine-tuning; see init_from_checkpoint)

    def validate(self) -> TrainConfig:
        from mov3d.datasets.inputs import InputSpec
        from mov3d.metrics import THRESHOLDS
        from mov3d.models.mov3d_net import model_class
        from mov3d.models.presets import get_preset

        get_preset(self.preset)
        model_class(self.model)
        InputSpec.from_dict(self.inputs)
        from mov3d.datasets.torch_data import augment_mode

        augment_mode(self.augment)
        if any(t not in THRESHOLDS for t in self.thresholds):
            raise ParameterError(f"thresholds must lie on the evaluation grid {THRESHOLDS[0]}..{THRESHOLDS[-1]} "
                                 f"in steps of 0.05, got {self.thresholds}")
        if self.variant not in ("av", "a", "v") or self.fusion not in ("add", "concat", "mfb"):
            raise ParameterError("variant must be av|a|v and fusion add|concat|mfb")
        if len(self.epochs) != 3 or min(self.epochs) < 0:
            raise ParameterError("epochs must be three non-negative counts (autoencoder, decoder, joint)")
        if min(self.max_items, self.max_samples, self.val_items) < 0:
            raise ParameterError("max_items, max_samples and val_items must be >= 0 (0: all)")
        if not 0.0 <= self.mix_audio <= 1.0:
            raise ParameterError(f"mix_audio must be a probability in [0, 1], got {self.mix_audio}")
        if self.batch_size < 1 or not self.lr > 0:
            raise ParameterError("batch_size and lr must be positive")
        for name, head in (("category_weight", "a category head"), ("shape_weight", "a shape library")):
            weight = getattr(self, name)
            if weight < 0 or (weight > 0 and not model_class(self.model).has_category_head):
                raise ParameterError(f"{name} must be >= 0, and only 3d-mov models have {head}")
        return self

    @property
    def input_spec(self):
        from mov3d.datasets.inputs import InputSpec

        return InputSpec.from_dict(self.inputs)

    @property
    def loss_weights(self):
        from mov3d.models.mov3d_net import LossWeights

        return LossWeights(material=self.material_weight, recon=self.recon_weight, unimodal=self.unimodal_weight,
                           category=self.category_weight, shape=self.shape_weight)


def _dataset(config: TrainConfig, split: str, *, views: int | None = None):
    from mov3d.datasets.build import build_dataset
    from mov3d.models.presets import frames_per_window

    train = split == "train"
    return build_dataset(config.data, split, window=frames_per_window(config.preset, config.window),
                         views=views or config.views, seed=config.seed, augment=config.augment if train else False,
                         max_items=config.max_items if train or not config.val_items else config.val_items,
                         spec=config.input_spec, max_samples=config.max_samples if train else 0,
                         **({"mix_audio": config.mix_audio} if train and config.mix_audio else {}))


def _training_set(config: TrainConfig):
    """``data``'s training split joined by those of ``extra_data``, each spread to ``max_items``."""
    main = _dataset(config, "train")
    if not config.extra_data:
        return main
    import torch

    from mov3d.datasets.torch_data import read_manifest
    from mov3d.models.presets import frames_per_window

    scenes = read_manifest(config.data).get("kind") == "scenes"
    views = frames_per_window(config.preset, config.window) if scenes else config.views
    parts = [main]
    for root in config.extra_data:
        single = read_manifest(root).get("kind") == "single"
        extra = _dataset(replace(config, data=str(root), mix_audio=0.0 if single else config.mix_audio), "train",
                         views=views)
        for key in ("frames", "voxels"):
            if tuple(extra[0][key].shape) != tuple(main[0][key].shape):
                raise MovError(f"{root}: its items' {key} are {tuple(extra[0][key].shape)}, "
                               f"{config.data}'s are {tuple(main[0][key].shape)}; they cannot be trained together")
        parts.append(extra)
    return torch.utils.data.ConcatDataset(parts)


def set_epoch(data, *key: int) -> None:
    """Key the draws of the coming epoch in ``data`` and every dataset it wraps (a subset, a
    concatenation, an :class:`~mov3d.datasets.build.EpochSpread`, the samples' augmentation)."""
    import torch

    if hasattr(data, "set_epoch"):
        data.set_epoch(*key)
    if isinstance(data, torch.utils.data.ConcatDataset):
        for part in data.datasets:
            set_epoch(part, *key)
    elif hasattr(data, "dataset"):  # torch's Subset, EpochSpread
        set_epoch(data.dataset, *key)


def model_args(config: TrainConfig, res: int, n_shapes: int = 0) -> dict:
    """The constructor arguments of ``config``'s model for ``res``³ voxels (``n_shapes``: the size of
    its shape library, :func:`training_library`; 0: none)."""
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.models.mov3d_net import model_class
    from mov3d.models.presets import get_preset
    from mov3d.shapes.categories import category_names

    return model_class(config.model).args_for(
        res=res, preset=get_preset(config.preset), variant=config.variant, fusion=config.fusion,
        image_size=config.input_spec.crop_size, modality_dropout=config.modality_dropout,
        n_categories=len(category_names()) if config.category_weight > 0 else 0, n_materials=len(MATERIAL_NAMES),
        n_shapes=n_shapes, options=config.model_options)


def init_from_checkpoint(model, path: str | os.PathLike, model_name: str, spec) -> dict:
    """Start ``model`` from the weights of checkpoint ``path`` (fine-tuning): every parameter and buffer
    whose name and shape agree is copied; the others keep their fresh values (a shape library of
    another size and its head, a category head of another size). The shape library itself is never
    copied: it holds this run's training shapes; where its size differs, the entries that both libraries
    hold keep the checkpoint's rows of the library head. Returns ``{"copied": [...], "fresh": [...],
    "library_rows_kept": n}`` (names, a count). A checkpoint of another model or trained on other
    inputs is an error, as is one that shares nothing with the model."""
    import torch

    from mov3d.datasets.inputs import InputSpec
    from mov3d.models.checkpoint import load_checkpoint

    _, ckpt = load_checkpoint(path)
    if ckpt["model_name"] != model_name:
        raise MovError(f"--init {path}: a {ckpt['model_name']} checkpoint cannot start a {model_name} model")
    if InputSpec.from_dict(ckpt["input_spec"]).inputs_dict() != spec.inputs_dict():  # its target frame may differ
        raise MovError(f"--init {path} was trained on other inputs ({ckpt['input_spec']}); give the same --inputs")
    source = ckpt["state_dict"]
    own = model.state_dict()
    copied = {k: source[k] for k, v in own.items()
              if k != "library" and k in source and tuple(source[k].shape) == tuple(v.shape)}
    if not copied:
        raise MovError(f"--init {path}: no weight of it fits this model ({ckpt['model_args']})")
    state = {**own, **{k: v.to(own[k].dtype) for k, v in copied.items()}}
    # a library of another size: the entries both libraries hold keep the checkpoint's rows of the head
    kept = 0
    if "library" in own and "library" in source and "shape_head.weight" in source and "shape_head.weight" not in copied:
        old = {bytes(g.flatten().to(torch.uint8).numpy()): j for j, g in enumerate(source["library"])}
        for i, g in enumerate(own["library"]):
            j = old.get(bytes(g.flatten().to(torch.uint8).numpy()))
            if j is not None:
                state["shape_head.weight"][i] = source["shape_head.weight"][j].to(own["shape_head.weight"].dtype)
                state["shape_head.bias"][i] = source["shape_head.bias"][j].to(own["shape_head.bias"].dtype)
                kept += 1
    model.load_state_dict(state)
    return {"copied": sorted(copied), "fresh": sorted(set(own) - set(copied)), "library_rows_kept": kept}


def training_library(config: TrainConfig):
    """The distinct shapes of the training splits of ``data`` and ``extra_data`` (the shape
    library's entries), or None when ``config.shape_weight`` is 0."""
    if config.shape_weight <= 0:
        return None
    from mov3d.datasets.torch_data import shape_library

    return shape_library([config.data, *config.extra_data], "train", max_samples=config.max_samples,
                         frame=config.input_spec.target_frame)


@dataclass(frozen=True)
class Distributed:
    """This process's place in a torchrun job (world 1, rank 0 alone) and its device."""

    world: int
    rank: int
    device: str

    @classmethod
    def from_env(cls, device: str) -> Distributed:
        """From torchrun's ``WORLD_SIZE``/``RANK``/``LOCAL_RANK``; starts the process group (gloo on
        CPU, NCCL on CUDA)."""
        import torch

        world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
        if world > 1 and not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise MovError("--device cuda was asked for, but no CUDA device is available")
        if device.startswith("cuda") and world > 1:
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
        return cls(world, rank, device)


class Trainer:
    """Runs a model's stages on built datasets; :meth:`from_config` builds everything from a config.

    Args:
        config: the run's settings (epochs, batch size, learning rate, loss weights, seed).
        out: the run folder.
        model: the model to train, built with ``model_args``; ``model_name`` names its class.
        train_data, val_data: torch Datasets of mov3d items (``val_data`` None: validate on training).
        dist: this process's place in a multi-process job.
    """

    def __init__(self, config: TrainConfig, out: str | os.PathLike, *, model, model_name: str, model_args: dict,
                 train_data, val_data=None, dist: Distributed | None = None, progress: bool = True):
        self.config = config
        self.out = Path(out)
        self.progress = progress
        self.dist = dist or Distributed(1, 0, config.device)
        self.device = self.dist.device
        self.train_data, self.val_data = train_data, val_data
        self.model_name, self.model_args = model_name, model_args
        self.model = model.to(self.device)
        self.spec = config.input_spec
        self.state = {"stage": 0, "epoch": 0, "step": 0}
        self.log_rows: list[dict] = []

    @classmethod
    def from_config(cls, config: TrainConfig, out: str | os.PathLike, *, progress: bool = True) -> Trainer:
        import torch

        from mov3d.models.mov3d_net import build_model

        config = config.validate()
        dist = Distributed.from_env(config.device)
        torch.manual_seed(config.seed)
        train_data = _training_set(config)
        res = int(train_data[0]["voxels"].shape[-1])
        library = training_library(config)
        args = model_args(config, res, 0 if library is None else len(library))
        model = build_model(config.model, **args)
        if library is not None:
            model.set_library(library)
        if config.init:
            init_from_checkpoint(model, config.init, config.model, config.input_spec)
        return cls(config, out, model=model, model_name=config.model, model_args=args,
                   train_data=train_data, val_data=_dataset(config, "val"), dist=dist, progress=progress)

    # -- helpers ----------------------------------------------------------------------------------
    @property
    def is_main(self) -> bool:
        return self.dist.rank == 0

    def _loader(self, data, stage: int, epoch: int, shuffle: bool):
        import torch

        set_epoch(data, stage, epoch)

        generator = torch.Generator().manual_seed(self.config.seed * 1000 + stage * 100 + epoch)
        if self.dist.world > 1:
            sampler = torch.utils.data.distributed.DistributedSampler(
                data, self.dist.world, self.dist.rank, shuffle=shuffle, seed=self.config.seed * 1000 + stage * 100)
            sampler.set_epoch(epoch)
            return torch.utils.data.DataLoader(data, self.config.batch_size, sampler=sampler)
        return torch.utils.data.DataLoader(data, self.config.batch_size, shuffle=shuffle, generator=generator)

    def _on_device(self, batch: dict) -> dict:
        """The loss's view of a batch: tensors on the device, category names as ids (-1: unknown)."""
        import torch

        from mov3d.shapes.categories import category_ids

        out = {k: batch[k].to(self.device) for k in ("frames", "audio", "voxels", "material")}
        out["category"] = torch.as_tensor(category_ids(list(batch["category"]))).to(self.device)
        return out

    def loss(self, stage: str, batch: dict, forward=None):
        """(total, parts) of the model's own loss for ``stage`` on a DataLoader batch."""
        return self.model.training_loss(stage, self._on_device(batch), self.config.loss_weights, forward)

    # -- checkpoints ------------------------------------------------------------------------------
    def save(self, name: str = "last.pt", optimizer=None) -> None:
        if not self.is_main:
            return
        from mov3d.models.checkpoint import save_checkpoint

        save_checkpoint(self.out / "checkpoints" / name, self.model, model_name=self.model_name,
                        model_args=self.model_args, input_spec=self.spec,
                        config=json.loads(json.dumps(asdict(self.config))), **self.state,
                        optimizer=optimizer.state_dict() if optimizer is not None else None)

    def try_resume(self):
        from mov3d.models.checkpoint import load_checkpoint

        path = self.out / "checkpoints" / "last.pt"
        if not path.is_file():
            return None
        _, ckpt = load_checkpoint(path)
        if ckpt["model_name"] != self.model_name or json.dumps(ckpt["model_args"]) != json.dumps(self.model_args):
            raise MovError(f"{path} belongs to another model ({ckpt['model_name']} {ckpt['model_args']}); "
                           "use a new --out")
        if ckpt["input_spec"] != self.spec.to_dict():
            raise MovError(f"{path} was trained on other inputs ({ckpt['input_spec']}); use a new --out")
        self.model.load_state_dict(ckpt["state_dict"])
        self.state = {k: ckpt[k] for k in ("stage", "epoch", "step")}
        self._trim_log()
        return ckpt.get("optimizer")

    def _trim_log(self) -> None:
        """Drop the ``log.csv`` rows of epochs after the checkpoint (a run killed between logging an
        epoch and saving it logs that epoch again when it resumes)."""
        path = self.out / "log.csv"
        if not self.is_main or not path.is_file():
            return
        stages = self.model.stages
        done = self.state["stage"], self.state["epoch"]
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            return
        keep = [rows[0]] + [r for r in rows[1:] if len(r) > 1 and r[0] in stages and r[1].isdigit()
                            and (stages.index(r[0]), int(r[1])) <= done]
        if len(keep) != len(rows):
            from mov3d.fileio import atomic_file

            with atomic_file(path) as tmp, open(tmp, "w", newline="") as fh:
                csv.writer(fh).writerows(keep)

    # -- running ----------------------------------------------------------------------------------
    def evaluate(self) -> dict:
        """Validation figures (the training split when there is no validation split) at the
        config's thresholds, through the same :func:`~mov3d.metrics.evaluate_model` as ``mov3d eval``."""
        from mov3d.metrics import evaluate_model

        data = self.val_data if self.val_data is not None else self.train_data
        acc, _ = evaluate_model(self.model, data, device=self.device, loader=self._loader(data, 9, 0, shuffle=False))
        row = acc.summary(self.config.thresholds[0], also=tuple(self.config.thresholds))["all"]
        keys = [f"iou@{t:g}" for t in self.config.thresholds] + ["bce", "material_accuracy", "category_accuracy",
                                                                 "shape_accuracy"]
        return {k: row[k] for k in keys if k in row}

    def _fit(self) -> dict:
        """A model without stages is fitted to the training voxels (the mean shape)."""
        import torch

        self.model.fit(torch.stack([self.train_data[i]["voxels"] for i in range(len(self.train_data))]))
        self.save()
        return self.evaluate()

    def run(self) -> dict:
        import torch

        if self.is_main:
            from mov3d.config import run_environment

            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.json").write_text(json.dumps(asdict(self.config), indent=2) + "\n")
            (self.out / "env.json").write_text(json.dumps(run_environment(), indent=2) + "\n")
        stages = self.model.stages
        if not stages:
            return self._fit()
        opt_state = self.try_resume()
        writer = self._tensorboard()
        model = self.model
        if self.dist.world > 1:
            model = torch.nn.parallel.DistributedDataParallel(self.model, find_unused_parameters=True)
        # the config's three counts are (autoencoder, decoder, joint); a one-stage model trains their sum
        epochs = dict(zip(STAGES, self.config.epochs, strict=True)) if len(stages) == 3 else {
            stages[0]: sum(self.config.epochs)}
        metrics = {}
        for s_index, stage in enumerate(stages):
            if s_index < self.state["stage"]:
                continue
            optimizer = self._optimizer(stage, opt_state if self.state["stage"] == s_index else None)
            opt_state = None
            start_epoch = self.state["epoch"] if self.state["stage"] == s_index else 0
            for epoch in range(start_epoch, epochs[stage]):
                train_loss = self._epoch(stage, s_index, epoch, epochs[stage], model, optimizer)
                metrics = self.evaluate() if stage != "autoencoder" else {}
                row = {"stage": stage, "epoch": epoch + 1, "step": self.state["step"], "train_loss": train_loss,
                       **{k: round(v, 5) for k, v in metrics.items()}}
                self._log(row, writer)
                self.state.update(stage=s_index, epoch=epoch + 1)
                self.save(optimizer=optimizer)
            self.state.update(stage=s_index + 1, epoch=0)
            self.save()
        if self.dist.world > 1:
            # Gradients are averaged, so the parameters agree; BatchNorm's running statistics are
            # each rank's own: take rank 0's, so that every rank holds the same model.
            for buffer in self.model.buffers():
                torch.distributed.broadcast(buffer, 0)
            self._write_rank_digest()
        if writer is not None:
            writer.close()
        return metrics or self.evaluate()

    def _optimizer(self, stage: str, state: dict | None):
        """Adam over the stage's trainable parameters (the others frozen), resumed from ``state``."""
        import torch

        params = self.model.trainable_parameters(stage)
        ids = {id(q) for q in params}
        for p in self.model.parameters():
            p.requires_grad_(id(p) in ids)
        optimizer = torch.optim.Adam(params, lr=self.config.lr)
        if state is not None:
            optimizer.load_state_dict(state)
        return optimizer

    def _epoch(self, stage: str, s_index: int, epoch: int, n_epochs: int, model, optimizer) -> float:
        """One training epoch; returns its mean training loss (per item)."""
        import torch
        from tqdm import tqdm

        loader = self._loader(self.train_data, s_index, epoch, shuffle=True)
        # the model's own random draws (dropout, modality dropout) restart from (seed, stage, epoch), so
        # a run resumed at any epoch boundary draws what an uninterrupted one draws
        torch.manual_seed(self.config.seed * 1000 + s_index * 100 + epoch + 1)
        bar = tqdm(loader, desc=f"{stage} {epoch + 1}/{n_epochs}", disable=not (self.progress and self.is_main))
        total, count = 0.0, 0
        for batch in bar:
            loss, parts = self.loss(stage, batch, model)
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
        return round(total / max(count, 1), 6)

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
        keys = ["stage", "epoch", "step", "train_loss", *[f"iou@{t:g}" for t in self.config.thresholds], "bce",
                "material_accuracy"] + (["category_accuracy"] if self.config.category_weight > 0 else []) + (
                    ["shape_accuracy"] if self.config.shape_weight > 0 else [])
        if not new:  # a resumed run keeps the columns its log began with
            with open(path, newline="") as fh:
                keys = next(csv.reader(fh), None) or keys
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
        (self.out / f"weights_rank{self.dist.rank}.sha256").write_text(h.hexdigest() + "\n")
        torch.distributed.barrier()


def train(config: TrainConfig, out: str | os.PathLike, *, progress: bool = True) -> dict:
    """Run (or resume) a training run; returns the final validation metrics."""
    start = time.perf_counter()
    metrics = Trainer.from_config(config, out, progress=progress).run()
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    return metrics


__all__ = ["TrainConfig", "Trainer", "Distributed", "train", "model_args", "STAGES"]
