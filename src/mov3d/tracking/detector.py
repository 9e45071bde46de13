"""AVOT-style detector (Wilson & Lin's audio-visual object tracker, in the spirit of SSD): a small
convolutional base over the frame, the frame's log-mel patch encoded and added to the visual
features *before* the base network, class-agnostic objectness and box regression on anchors at
three scales, non-maximum suppression. ``neck="fpn"`` (an option beyond the paper's SSD): the three
maps the heads read are merged top-down as in a feature pyramid network (Lin et al. 2017: each
coarser map upsampled and added to the next finer one's 1x1 projection, then a 3x3 convolution), so
the stride-8 map that finds the small objects also carries the deepest features.

Input: ``image`` (B, 3, S, S) RGB in [0, 1] (the frame resized to S = 128, aspect not kept: boxes
are scaled back per axis) and ``audio`` (B, 64, 25) log-mel patches of the mix at the frame's time.
Output: ``scores`` (B, A) objectness logits and ``deltas`` (B, A, 4) SSD box offsets.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mov3d.errors import ParameterError
from mov3d.tracking.boxes import corners, encode, iou_matrix, make_anchors
from mov3d.tracking.detections import (  # noqa: F401  (prepare_frame: imported from here before)
    ASPECTS,
    INPUT_SIZE,
    SIZES,
    STRIDES,
    boxes_from_outputs,
    prepare_frame,
)

NECKS = ("none", "fpn")


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.BatchNorm2d(c_out), nn.ReLU(),
                         nn.Conv2d(c_out, c_out, 3, padding=1), nn.BatchNorm2d(c_out), nn.ReLU())


class AVOTDetector(nn.Module):
    """Args:
        use_audio: fuse the audio patch (False: the visual-only ablation, same architecture less
            the audio branch).
        width: channels of the first block (doubled, then x1.5, ... in later blocks).
        neck: ``"none"`` (SSD: each head reads its own block's output) or ``"fpn"`` (top-down merge).
    """

    runtime = "torch"  # (the ONNX copy: mov3d.tracking.detections.OnnxDetector)

    def __init__(self, use_audio: bool = True, width: int = 16, input_size: int = INPUT_SIZE, neck: str = "none"):
        super().__init__()
        if not isinstance(use_audio, bool):
            raise ParameterError(f"use_audio must be true or false, got {use_audio!r}")
        if isinstance(width, bool) or not isinstance(width, int) or not 1 <= width <= 256:
            raise ParameterError(f"width must be an integer in [1, 256], got {width!r}")
        if isinstance(input_size, bool) or not isinstance(input_size, int) or not 64 <= input_size <= 2048 \
                or input_size % 32:
            raise ParameterError(f"input_size must be a multiple of 32 in [64, 2048], got {input_size!r}")
        if neck not in NECKS:
            raise ParameterError(f"neck must be one of {', '.join(NECKS)}, got {neck!r}")
        self.use_audio, self.width, self.input_size, self.neck = use_audio, width, input_size, neck
        w = width
        self.stem = nn.Sequential(nn.Conv2d(3, w, 3, stride=2, padding=1), nn.BatchNorm2d(w), nn.ReLU())  # S/2
        self.audio_net = nn.Sequential(nn.Flatten(), nn.Linear(64 * 25, 64), nn.ReLU(), nn.Linear(64, w)) \
            if use_audio else None
        chans = (w, 2 * w, 4 * w, 6 * w, 8 * w)
        self.blocks = nn.ModuleList(_block(chans[i], chans[i + 1]) for i in range(4))  # S/4, S/8, S/16, S/32
        self.per_cell = len(ASPECTS) * len(SIZES[0])
        if neck == "fpn":
            c = chans[2]  # the finest map's width
            self.lateral = nn.ModuleList(nn.Conv2d(k, c, 1) for k in chans[2:])
            self.smooth = nn.ModuleList(nn.Sequential(nn.Conv2d(c, c, 3, padding=1), nn.BatchNorm2d(c), nn.ReLU())
                                        for _ in chans[2:])
            head_chans = (c,) * 3
        else:
            head_chans = chans[2:]
        self.heads = nn.ModuleList(nn.Conv2d(k, self.per_cell * 5, 3, padding=1) for k in head_chans)
        self.register_buffer("anchors", torch.from_numpy(make_anchors(input_size, STRIDES, SIZES, ASPECTS)),
                             persistent=False)

    def forward(self, image: torch.Tensor, audio: torch.Tensor | None = None) -> dict:
        x = self.stem(image)
        if self.audio_net is not None:
            if audio is None:
                audio = image.new_zeros(image.shape[0], 64, 25)
            x = x + self.audio_net(audio)[:, :, None, None]  # audio fused before the base network
        maps = []
        for i, block in enumerate(self.blocks):
            x = block(x)
            if i >= 1:
                maps.append(x)  # strides 8, 16, 32
        if self.neck == "fpn":
            merged = [None] * len(maps)
            top = None
            for k in range(len(maps) - 1, -1, -1):
                lat = self.lateral[k](maps[k])
                top = lat if top is None else lat + F.interpolate(top, size=lat.shape[-2:], mode="nearest")
                merged[k] = self.smooth[k](top)
            maps = merged
        outs = []
        for head, m in zip(self.heads, maps, strict=True):
            h = head(m)  # (B, per_cell*5, n, n)
            b, _, n, _ = h.shape
            outs.append(h.view(b, self.per_cell, 5, n, n).permute(0, 3, 4, 1, 2).reshape(b, -1, 5))
        out = torch.cat(outs, 1)
        return {"scores": out[..., 0], "deltas": out[..., 1:]}

    def fused(self) -> AVOTDetector:
        """A copy for inference with every batch norm folded into the convolution before it (the
        same function in eval mode, one pass over each feature map fewer: ~20% faster on a CPU).
        It has no batch norms left to train: keep training the original."""
        import copy

        from torch.nn.utils.fusion import fuse_conv_bn_eval

        model = copy.deepcopy(self).eval()

        def fold(module: nn.Module) -> None:
            for name, child in module.named_children():
                if isinstance(child, nn.Sequential):
                    layers, i = [], 0
                    while i < len(child):
                        if (isinstance(child[i], nn.Conv2d) and i + 1 < len(child)
                                and isinstance(child[i + 1], nn.BatchNorm2d)):
                            layers.append(fuse_conv_bn_eval(child[i], child[i + 1]))
                            i += 2
                        else:
                            fold(child[i])
                            layers.append(child[i])
                            i += 1
                    setattr(module, name, nn.Sequential(*layers))
                else:
                    fold(child)

        with torch.no_grad():
            fold(model)
        return model

    def constructor_args(self) -> dict:
        return {"use_audio": self.use_audio, "width": self.width, "input_size": self.input_size, "neck": self.neck}

    @torch.no_grad()
    def detect(self, images: np.ndarray, audio: np.ndarray | None, sizes: list[tuple[int, int]] | tuple[int, int],
               *, score_threshold: float = 0.5, iou_threshold: float = 0.45) -> list[tuple[np.ndarray, np.ndarray]]:
        """Detections per frame: ``(boxes (k, 4) in the original frame's pixels, scores (k,))``.

        images: (B, S, S, 3) uint8 frames already resized to S (:func:`prepare_frame`); audio:
        (B, 64, 25) or None; sizes: the original (width, height) of each frame (or one for all).
        """
        self.eval()
        x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
        a = torch.from_numpy(np.asarray(audio, np.float32)) if audio is not None and self.use_audio else None
        out = self(x, a)
        return boxes_from_outputs(torch.sigmoid(out["scores"]).numpy(), out["deltas"].numpy(), self.anchors.numpy(),
                                  self.input_size, sizes, score_threshold=score_threshold,
                                  iou_threshold=iou_threshold)

    def export_onnx(self, path, *, source=None) -> None:
        """Write the ONNX copy of this detector (:func:`mov3d.runtime.export_onnx`) that
        :class:`~mov3d.tracking.detections.OnnxDetector` runs: inputs ``image`` (B, 3, S, S) and, with
        audio, ``audio`` (B, 64, 25); outputs ``scores`` (B, A) objectness probabilities and ``deltas``
        (B, A, 4). Batch norms stay in the graph (ONNX Runtime folds them itself, and the float16
        weights stay exact)."""
        from mov3d.runtime import export_onnx

        model = _ForExport(self.float().eval())
        image = torch.rand(2, 3, self.input_size, self.input_size)
        inputs = (image, torch.rand(2, 64, 25)) if self.use_audio else (image,)
        names = ["image", "audio"] if self.use_audio else ["image"]
        export_onnx(model, inputs, path, input_names=names, output_names=["scores", "deltas"],
                    metadata={"kind": "mov3d-detector", "args": self.constructor_args()}, source=source)


class _ForExport(nn.Module):
    def __init__(self, detector: AVOTDetector):
        super().__init__()
        self.detector = detector

    def forward(self, image, audio=None):
        out = self.detector(image, audio)
        return torch.sigmoid(out["scores"]), out["deltas"]


def match_anchors(gt_boxes: np.ndarray, anchors: np.ndarray, *, pos_iou: float = 0.5,
                  neg_iou: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """SSD matching: labels (A,) 1 positive / 0 negative / -1 ignored, and regression targets (A, 4).
    A gt box is positive for every anchor with IoU >= ``pos_iou`` and for its best anchor."""
    n = len(anchors)
    labels = np.zeros(n, np.int64)
    targets = np.zeros((n, 4), np.float32)
    if len(gt_boxes) == 0:
        return labels, targets
    iou = iou_matrix(corners(anchors), gt_boxes)  # (A, G)
    best_gt = iou.argmax(1)
    best = iou.max(1)
    labels[(best >= neg_iou) & (best < pos_iou)] = -1
    labels[best >= pos_iou] = 1
    forced = iou.argmax(0)  # each gt's best anchor
    labels[forced] = 1
    best_gt[forced] = np.arange(len(gt_boxes))
    pos = labels == 1
    targets[pos] = encode(gt_boxes[best_gt[pos]], anchors[pos])
    return labels, targets


def detection_loss(out: dict, labels: torch.Tensor, targets: torch.Tensor, neg_ratio: int = 3) -> dict:
    """SSD loss: objectness BCE over positives and the hardest ``neg_ratio``× negatives (at least
    16 per image), smooth-L1 box regression over positives; both divided by the positives."""
    scores, deltas = out["scores"], out["deltas"]
    pos = labels == 1
    neg = labels == 0
    bce = F.binary_cross_entropy_with_logits(scores, pos.float(), reduction="none")
    hard = bce.detach().masked_fill(~neg, -1.0)
    n_pos = pos.sum(1, keepdim=True)
    n_neg = torch.clamp(neg_ratio * n_pos, min=16)
    rank = hard.argsort(1, descending=True).argsort(1)
    chosen = neg & (rank < n_neg)
    denom = torch.clamp(n_pos.sum().float(), min=1.0)
    cls = (bce * (pos | chosen).float()).sum() / denom
    reg = F.smooth_l1_loss(deltas[pos], targets[pos], reduction="sum") / denom if pos.any() else deltas.sum() * 0
    return {"objectness": cls, "box": reg}
