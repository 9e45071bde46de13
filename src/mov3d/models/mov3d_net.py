"""The 3D-MOV network (Wilson & Lin, Section IV, Fig. 5) and its baselines.

3D-MOV: an audio and a visual :class:`~mov3d.models.layers.FrameAutoencoder`; the last ConvLSTM
hidden state of each is flattened into a dense encoding; the encodings are fused (add, concat or
MFB) and decoded to voxels; the material is classified from the audio encoding alone (one class per
object, the paper's setting). Variants: ``"av"``, ``"a"`` (audio only), ``"v"`` (visual only).

Inputs: ``frames`` (B, T, 1, 84, 84) grayscale crops in [0, 1] and ``audio`` (B, T, 1, 84, 84):
64×25 log-mel patches zero-padded to the image size (:func:`mov3d.acoustics.spectrogram.pad_to_image`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from mov3d.errors import ParameterError
from mov3d.models.layers import ConvLSTMCell, FrameAutoencoder, Fusion, VoxelDecoder
from mov3d.models.presets import MODEL_NAMES

# Every model owns its training: ``stages`` (names, in order), ``trainable_parameters(stage)`` and
# ``training_loss(stage, batch, weights, forward)`` -> (total, parts). ``batch`` holds ``frames``,
# ``audio``, ``voxels``, ``material`` tensors on the model's device and ``category`` ids (-1:
# unknown); ``forward`` is the module to call (a DistributedDataParallel wrapper, or the model).
# ``args_for`` maps a training run's choices to constructor arguments. The trainer holds no
# per-model branches.


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms beside the voxel BCE."""

    material: float = 0.2  # material cross-entropy
    recon: float = 0.1  # frame/spectrogram reconstruction MSE in the joint stage
    unimodal: float = 0.0  # AV: BCE of each modality decoded alone
    category: float = 0.0  # cross-entropy of the optional category head
    shape: float = 0.0  # cross-entropy of the optional shape-library head (which training shape it is)


def _bce(logits: torch.Tensor, voxels: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(logits, voxels)


class ThreeDMOV(nn.Module):
    """3D-MOV.

    Args:
        variant: ``"av"``, ``"a"`` or ``"v"``.
        fusion: ``"add"``, ``"concat"`` or ``"mfb"`` (AV only).
        res: voxels per side of the output (32, or the paper's 30).
        n_materials: material classes.
        image_size: input frame size.
        channels: the autoencoders' (C1, C2, C_lstm).
        embed_dim: width of each modality's dense encoding.
        modality_dropout: AV training only: the probability that a sample's audio code, or (as
            often) its visual code, is zeroed before fusion, so that neither modality is relied
            on alone.
        code_norm: layer-normalise each modality's code before fusion (equal footing for add).
        code_dropout: dropout on the fused code before the 3D decoder (training only).
        audio_gate: AV add/concat: scale the audio code by a learned per-feature gate that starts
            at zero, so that training starts from the visual model and mixes audio in only as far
            as it lowers the loss (ReZero-style, Bachlechner et al. 2020).
        n_categories: when > 0, a linear head on the fused code classifies the shape category
            (``category_logits``), trained as an auxiliary loss: the code is pushed to carry what
            kind of object it sees, which the decoder then turns into that kind's shape (not in the
            paper; on our scene data the network does not find this alone, see docs/results.md).
        n_shapes: when > 0, a shape library: ``library`` (a buffer of that many training shapes, filled
            by the trainer, :func:`mov3d.datasets.torch_data.shape_library`) and a linear head on the
            fused code that says which of them it sees (``shape_logits``, trained by cross-entropy on
            the items whose target is a library shape). The output is then a blend, in probability,
            of the library's shapes weighted by that head's softmax and the decoder's voxels, by a
            learned gate: ``p = g Σ_k softmax_k V_k + (1 - g) σ(decoder)`` (the decoder's own logits
            are ``decoder_logits``). Not in the paper: on a seen-shape set (Sound20K's protocol) the
            task is recognising which of a few dozen shapes it is, which a voxel BCE alone teaches
            poorly; for shapes outside the library it is a soft retrieval of the nearest ones.

    ``forward(frames, audio)`` returns a dict: ``occupancy_logits`` (B, N, N, N), ``material_logits``
    (B, n_materials) (None for ``"v"``), ``category_logits`` (B, n_categories) or None, with a shape
    library also ``shape_logits`` (B, n_shapes) and ``decoder_logits`` (B, N, N, N),
    ``frames_recon``/``audio_recon`` (B, T, 1, H, W) or None.
    """

    def __init__(self, variant: str = "av", fusion: str = "add", res: int = 32, n_materials: int = 12,
                 image_size: int = 84, channels: tuple[int, int, int] = (32, 64, 64), embed_dim: int = 256,
                 modality_dropout: float = 0.0, code_norm: bool = False, code_dropout: float = 0.0,
                 audio_gate: bool = False, n_categories: int = 0, n_shapes: int = 0):
        super().__init__()
        for name, value in (("modality_dropout", modality_dropout), ("code_dropout", code_dropout)):
            if not 0.0 <= value < 1.0:
                raise ParameterError(f"{name} must be in [0, 1), got {value}")
        self.modality_dropout = modality_dropout
        if variant not in ("av", "a", "v"):
            raise ParameterError(f"variant must be av, a or v, got {variant!r}")
        self.variant = variant
        self.visual = FrameAutoencoder(image_size, channels) if variant in ("av", "v") else None
        self.audio = FrameAutoencoder(image_size, channels) if variant in ("av", "a") else None
        ref = self.visual or self.audio
        flat = channels[2] * ref.feature_size**2
        self.visual_fc = nn.Linear(flat, embed_dim) if self.visual else None
        self.audio_fc = nn.Linear(flat, embed_dim) if self.audio else None
        self.fusion = Fusion(fusion, embed_dim) if variant == "av" else None
        self.decoder = VoxelDecoder(self.fusion.out_dim if self.fusion else embed_dim, res)
        self.material_head = nn.Linear(embed_dim, n_materials) if self.audio else None
        self.visual_norm = nn.LayerNorm(embed_dim) if code_norm and self.visual else None
        self.audio_norm = nn.LayerNorm(embed_dim) if code_norm and self.audio else None
        self.code_dropout = nn.Dropout(code_dropout)
        if audio_gate and (variant != "av" or fusion == "mfb"):
            raise ParameterError("audio_gate needs the AV variant with add or concat fusion")
        self.audio_gate = nn.Parameter(torch.zeros(embed_dim)) if audio_gate else None
        if n_categories < 0:
            raise ParameterError(f"n_categories must be >= 0, got {n_categories}")
        code_dim = self.fusion.out_dim if self.fusion else embed_dim
        self.category_head = nn.Linear(code_dim, n_categories) if n_categories else None
        if n_shapes < 0:
            raise ParameterError(f"n_shapes must be >= 0, got {n_shapes}")
        self.shape_head = nn.Linear(code_dim, n_shapes) if n_shapes else None
        if n_shapes:
            self.register_buffer("library", torch.zeros(n_shapes, res, res, res, dtype=torch.uint8))
            self.library_gate = nn.Parameter(torch.zeros(()))

    @torch.no_grad()
    def set_library(self, shapes) -> ThreeDMOV:
        """Fill the shape library: ``shapes`` (n_shapes, N, N, N) occupancies (bool or {0, 1})."""
        shapes = torch.as_tensor(shapes)
        if self.shape_head is None or tuple(shapes.shape) != tuple(self.library.shape):
            want = None if self.shape_head is None else tuple(self.library.shape)
            raise ParameterError(f"the shape library must be {want} occupancies, got {tuple(shapes.shape)}")
        self.library.copy_(shapes.to(torch.uint8))
        return self

    def library_index(self, voxels: torch.Tensor) -> torch.Tensor:
        """(B,) the library entry equal to each target (B, N, N, N), or -1 when none is."""
        v = (voxels > 0.5).flatten(1).float()
        lib = self.library.flatten(1).float()
        overlap = v @ lib.T  # exact in float32: counts <= N³ < 2^24
        same = (overlap == v.sum(1, keepdim=True)) & (overlap == lib.sum(1)[None])
        return torch.where(same.any(1), same.float().argmax(1), torch.full_like(same[:, 0], -1, dtype=torch.long))

    def encode(self, frames: torch.Tensor | None, audio: torch.Tensor | None) -> dict:
        out = {"frames_recon": None, "audio_recon": None, "visual_code": None, "audio_code": None}
        if self.visual is not None:
            hidden, out["frames_recon"] = self.visual(frames)
            out["visual_code"] = torch.relu(self.visual_fc(hidden[:, -1].flatten(1)))  # last time step
            if self.visual_norm is not None:
                out["visual_code"] = self.visual_norm(out["visual_code"])
        if self.audio is not None:
            hidden, out["audio_recon"] = self.audio(audio)
            out["audio_code"] = torch.relu(self.audio_fc(hidden[:, -1].flatten(1)))
            if self.audio_norm is not None:
                out["audio_code"] = self.audio_norm(out["audio_code"])
        return out

    def forward(self, frames: torch.Tensor | None = None, audio: torch.Tensor | None = None, *,
                unimodal: bool = False, library: torch.Tensor | None = None) -> dict:
        """``unimodal`` (AV only): also decode each modality alone (the other's code zeroed) into
        ``occupancy_logits_v`` and ``occupancy_logits_a``, for the unimodal auxiliary losses.
        ``library``: the shape library's occupancies flattened, (n_shapes, N³) float, to retrieve from
        instead of the ``library`` buffer (the ONNX copy unpacks its stored bits into it)."""
        out = self.encode(frames, audio)
        if self.variant == "av":
            visual, audio_code = out["visual_code"], out["audio_code"]
            if self.audio_gate is not None:
                audio_code = audio_code * self.audio_gate
            if self.training and self.modality_dropout > 0:
                u = torch.rand(visual.shape[0], 1, device=visual.device)
                p = self.modality_dropout / 2
                audio_code = audio_code * (u >= p)
                visual = visual * ((u < p) | (u >= 2 * p))
            code = self.fusion(visual, audio_code)
            if unimodal:
                out["occupancy_logits_v"] = self.decoder(self.code_dropout(self.fusion(visual, torch.zeros_like(
                    audio_code))))
                out["occupancy_logits_a"] = self.decoder(self.code_dropout(self.fusion(torch.zeros_like(visual),
                                                                                      audio_code)))
        else:
            code = out["visual_code"] if self.variant == "v" else out["audio_code"]
        out["occupancy_logits"] = self.decoder(self.code_dropout(code))
        if self.shape_head is not None:
            out["shape_logits"] = self.shape_head(code)
            weights = torch.softmax(out["shape_logits"], 1)
            shapes = self.library.flatten(1) if library is None else library
            retrieved = (weights @ shapes.to(weights.dtype)).view_as(out["occupancy_logits"])
            gate = torch.sigmoid(self.library_gate)
            p = gate * retrieved + (1 - gate) * torch.sigmoid(out["occupancy_logits"])
            out["decoder_logits"] = out["occupancy_logits"]
            out["occupancy_logits"] = torch.logit(p.clamp(1e-6, 1 - 1e-6))
        out["category_logits"] = self.category_head(code) if self.category_head is not None else None
        out["material_logits"] = self.material_head(out["audio_code"]) if self.material_head else None
        return out


    stages = ("autoencoder", "decoder", "joint")
    has_category_head = True

    @classmethod
    def args_for(cls, *, res: int, preset: dict, variant: str, fusion: str, image_size: int = 84,
                 modality_dropout: float = 0.0, n_categories: int = 0, n_materials: int = 12,
                 n_shapes: int = 0, options: dict | None = None) -> dict:
        """Constructor arguments of a run: the preset's widths, the variant, fusion and heads."""
        from mov3d.models.presets import uses_audio_gate

        gate = {"audio_gate": True} if uses_audio_gate(preset, variant, fusion) else {}
        categories = {"n_categories": n_categories} if n_categories else {}
        categories.update({"n_shapes": n_shapes} if n_shapes else {})
        return {"variant": variant, "fusion": fusion, "res": res, "image_size": image_size,
                "channels": tuple(preset["channels"]), "embed_dim": preset["embed_dim"],
                "modality_dropout": modality_dropout, "n_materials": n_materials, **gate, **categories,
                **(options or {})}

    def trainable_parameters(self, stage: str) -> list[nn.Parameter]:
        """The paper's stages: the autoencoders alone, then everything else with them frozen, then all."""
        ae = [p for e in (self.visual, self.audio) if e is not None for p in e.parameters()]
        if stage == "autoencoder":
            return ae
        if stage == "decoder":
            ids = {id(p) for p in ae}
            return [p for p in self.parameters() if id(p) not in ids]
        return list(self.parameters())

    def training_loss(self, stage: str, batch: dict, weights: LossWeights, forward=None):
        """MSE reconstruction (autoencoder stage); BCE + weighted material, category, unimodal and
        (joint stage) reconstruction terms otherwise. With a shape library the BCE is the blend's,
        plus the weighted shape cross-entropy and half the decoder's own BCE (so that the paper's
        decoder keeps learning whatever the gate does)."""
        forward = forward or self
        frames, audio, voxels = batch["frames"], batch["audio"], batch["voxels"]
        parts: dict[str, torch.Tensor] = {}
        aux = stage != "autoencoder" and weights.unimodal > 0 and self.variant == "av"
        out = forward(frames, audio, unimodal=True) if aux else forward(frames, audio)
        if aux:
            for key in ("v", "a"):
                parts[f"bce_{key}_alone"] = weights.unimodal * _bce(out[f"occupancy_logits_{key}"], voxels)
        recon = [(key, target) for key, target in (("frames_recon", frames), ("audio_recon", audio))
                 if out[key] is not None]
        if stage == "autoencoder":
            for key, target in recon:
                parts[f"mse_{key.split('_')[0]}"] = F.mse_loss(out[key], target)
            return sum(parts.values()), parts
        parts["bce"] = _bce(out["occupancy_logits"], voxels)
        if out["material_logits"] is not None:
            parts["material_ce"] = weights.material * F.cross_entropy(out["material_logits"], batch["material"])
        if out["category_logits"] is not None:
            parts["category_ce"] = weights.category * F.cross_entropy(out["category_logits"], batch["category"],
                                                                      ignore_index=-1)
        if out.get("shape_logits") is not None:
            index = self.library_index(voxels)
            if bool((index >= 0).any()):
                parts["shape_ce"] = weights.shape * F.cross_entropy(out["shape_logits"], index, ignore_index=-1)
            parts["bce_decoder"] = 0.5 * _bce(out["decoder_logits"], voxels)
        if stage == "joint":
            for key, target in recon:
                parts[f"mse_{key.split('_')[0]}"] = weights.recon * F.mse_loss(out[key], target)
        return sum(parts.values()), parts


class _OneStage:
    """Models trained end to end on the voxel BCE (3D-R2N2)."""

    stages = ("joint",)
    has_category_head = False

    @classmethod
    def args_for(cls, *, res: int, **_choices) -> dict:
        return {"res": res}

    def trainable_parameters(self, stage: str) -> list[nn.Parameter]:
        return list(self.parameters())

    def training_loss(self, stage: str, batch: dict, weights: LossWeights, forward=None):
        out = (forward or self)(batch["frames"], batch["audio"])
        parts = {"bce": _bce(out["occupancy_logits"], batch["voxels"])}
        return parts["bce"], parts


class MeanShape(_OneStage, nn.Module):
    """The floor every method must clear: the mean training occupancy, whatever the input."""

    stages = ()  # fitted (:meth:`fit`), not trained

    def __init__(self, res: int = 32):
        super().__init__()
        self.register_buffer("mean", torch.full((res, res, res), 0.5))

    @torch.no_grad()
    def fit(self, occupancies: torch.Tensor) -> MeanShape:
        """occupancies: (S, N, N, N) training targets."""
        self.mean.copy_(occupancies.float().mean(dim=0).clamp(1e-4, 1 - 1e-4))
        return self

    def forward(self, frames: torch.Tensor | None = None, audio: torch.Tensor | None = None) -> dict:
        ref = frames if frames is not None else audio
        logits = torch.logit(self.mean).expand(ref.shape[0], *self.mean.shape)
        return {"occupancy_logits": logits, "material_logits": None}


class _Encoder2D(nn.Module):
    """A small 2D conv encoder for one 84² frame: (B, 1, H, W) -> (B, out_dim)."""

    def __init__(self, out_dim: int, image_size: int = 84):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(1, 32, 7, stride=2, padding=3), nn.ReLU(), nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(64, 128, 3, stride=2, padding=1), nn.ReLU(), nn.Conv2d(128, 128, 3, stride=2, padding=1),
            nn.ReLU(), nn.AdaptiveAvgPool2d(3), nn.Flatten(), nn.Linear(128 * 9, out_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class TLNetwork(_OneStage, nn.Module):
    """T-L network (Girdhar et al. 2016) fused with audio: a 3D autoencoder with a 64-d embedding
    (``autoencode(voxels)``); image and audio encoders regress that embedding (their features are
    added), and the shared 3D decoder turns it into voxels. Uses the last frame of the sequence."""

    def __init__(self, res: int = 32, embed_dim: int = 64, use_audio: bool = True):
        super().__init__()
        self.res, self.use_audio = res, use_audio
        self.voxel_encoder = nn.Sequential(
            nn.Conv3d(1, 32, 4, stride=2, padding=1), nn.ReLU(), nn.Conv3d(32, 64, 4, stride=2, padding=1), nn.ReLU(),
            nn.Conv3d(64, 128, 4, stride=2, padding=1), nn.ReLU(), nn.AdaptiveAvgPool3d(2), nn.Flatten(),
            nn.Linear(128 * 8, embed_dim))
        self.image_encoder = _Encoder2D(embed_dim)
        self.audio_encoder = _Encoder2D(embed_dim) if use_audio else None
        self.decoder = VoxelDecoder(embed_dim, res)

    def autoencode(self, voxels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """voxels (B, N, N, N) -> (embedding (B, 64), logits (B, N, N, N))."""
        z = self.voxel_encoder(voxels.float().unsqueeze(1))
        return z, self.decoder(z)

    def embed(self, frames: torch.Tensor, audio: torch.Tensor | None) -> torch.Tensor:
        z = self.image_encoder(frames[:, -1])
        if self.audio_encoder is not None and audio is not None:
            z = z + self.audio_encoder(audio[:, -1])
        return z

    def forward(self, frames: torch.Tensor | None = None, audio: torch.Tensor | None = None) -> dict:
        z = self.embed(frames, audio)
        return {"occupancy_logits": self.decoder(z), "material_logits": None, "embedding": z}

    stages = ("autoencoder", "decoder", "joint")

    def training_loss(self, stage: str, batch: dict, weights: LossWeights, forward=None):
        """T-L's stages: the voxel autoencoder (BCE), then the image/audio encoders regress its
        embedding (MSE), then everything on the BCE of decoded images."""
        if stage == "joint":
            return super().training_loss(stage, batch, weights, forward)
        z, logits = self.autoencode(batch["voxels"])
        if stage == "autoencoder":
            parts = {"bce": _bce(logits, batch["voxels"])}
        else:
            parts = {"embed_mse": F.mse_loss(self.embed(batch["frames"], batch["audio"]), z.detach())}
        return sum(parts.values()), parts


class ConvGRU3d(nn.Module):
    """3D convolutional GRU on a small grid (3D-R2N2's recurrent core): the input is a (B, D) vector
    mapped to every cell by a linear layer; the hidden state is (B, C, G, G, G)."""

    def __init__(self, in_features: int, channels: int = 128, grid: int = 4):
        super().__init__()
        self.channels, self.grid = channels, grid
        self.inp = nn.Linear(in_features, 3 * channels * grid**3)
        self.hid = nn.Conv3d(channels, 3 * channels, 3, padding=1)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        xi = self.inp(x).view(b, 3 * self.channels, self.grid, self.grid, self.grid)
        xu, xr, xn = xi.chunk(3, dim=1)
        hu, hr, hn = self.hid(h).chunk(3, dim=1)
        u = torch.sigmoid(xu + hu)
        r = torch.sigmoid(xr + hr)
        n = torch.tanh(xn + r * hn)
        return (1 - u) * h + u * n


class R2N2(_OneStage, nn.Module):
    """3D-R2N2 (Choy et al. 2016) at 84² input: 2D conv encoder per view, a 3D conv GRU on a 4³
    grid over the views, and a 3D decoder (4³ -> 8 -> 16 -> 32, then to N)."""

    def __init__(self, res: int = 32, channels: int = 128, feature_dim: int = 1024):
        super().__init__()
        if res not in (30, 32):
            raise ParameterError(f"R2N2 makes 30³ or 32³ grids, got {res}")
        self.encoder = _Encoder2D(feature_dim)
        self.gru = ConvGRU3d(feature_dim, channels, 4)
        self.decoder = nn.Sequential(
            nn.ConvTranspose3d(channels, 64, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose3d(64, 32, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose3d(32, 16, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose3d(16, 1, 3, stride=1, padding=1 if res == 32 else 2))
        self.channels = channels

    def forward(self, frames: torch.Tensor | None = None, audio: torch.Tensor | None = None) -> dict:
        b, t = frames.shape[:2]
        h = frames.new_zeros(b, self.channels, 4, 4, 4)
        for step in range(t):
            h = self.gru(self.encoder(frames[:, step]), h)
        return {"occupancy_logits": self.decoder(h).squeeze(1), "material_logits": None}


MODELS: dict[str, type[nn.Module]] = dict(zip(MODEL_NAMES, (ThreeDMOV, TLNetwork, R2N2, MeanShape), strict=True))


def model_class(name: str) -> type[nn.Module]:
    if name not in MODELS:
        raise ParameterError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[name]


def build_model(name: str, **kwargs) -> nn.Module:
    """``"3d-mov"`` (kwargs: variant, fusion, res, ...), ``"tl"``, ``"r2n2"`` or ``"mean"``."""
    return model_class(name)(**kwargs)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def estimate_flops(model: nn.Module, *inputs: torch.Tensor) -> int:
    """Multiply-accumulates ×2 of the conv and linear layers in one forward pass (hooks count the
    output elements times the kernel volume times the input channels per group)."""
    total = 0

    def hook(module, args, output):
        nonlocal total
        out = output[0] if isinstance(output, tuple) else output
        if isinstance(module, nn.Linear):
            total += 2 * out.numel() * module.in_features
        elif isinstance(module, nn.Conv2d | nn.Conv3d | nn.ConvTranspose2d | nn.ConvTranspose3d):
            kernel = int(torch.tensor(module.kernel_size).prod())
            cin = module.in_channels // module.groups
            if isinstance(module, nn.ConvTranspose2d | nn.ConvTranspose3d):
                total += 2 * args[0].numel() * kernel * module.out_channels // module.groups
            else:
                total += 2 * out.numel() * kernel * cin

    handles = [m.register_forward_hook(hook) for m in model.modules()
               if isinstance(m, nn.Linear | nn.Conv2d | nn.Conv3d | nn.ConvTranspose2d | nn.ConvTranspose3d)]
    try:
        with torch.no_grad():
            model(*inputs)
    finally:
        for h in handles:
            h.remove()
    return total


__all__ = ["ThreeDMOV", "MeanShape", "TLNetwork", "R2N2", "ConvGRU3d", "ConvLSTMCell", "build_model",
           "count_parameters", "estimate_flops"]
