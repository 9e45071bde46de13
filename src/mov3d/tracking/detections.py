"""The detector's torch-free halves: the anchor layout, preparing frames, turning the network's
outputs into boxes, and :class:`OnnxDetector`, the shipped detector's ONNX copy run by ONNX Runtime
(:mod:`mov3d.runtime`). :class:`~mov3d.tracking.detector.AVOTDetector` (torch) and
:class:`OnnxDetector` share :func:`boxes_from_outputs`, so both return the same detections for the
same network outputs."""

from __future__ import annotations

import numpy as np

from mov3d.errors import MovError
from mov3d.tracking.boxes import decode, make_anchors, nms

INPUT_SIZE = 128
STRIDES = (8, 16, 32)
SIZES = ((0.08, 0.14), (0.22, 0.32), (0.45, 0.65))
ASPECTS = (1.0, 0.5, 2.0)


def prepare_frame(rgb: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(H, W, 3) uint8 -> (size, size, 3) uint8 (bilinear resize, aspect not kept)."""
    from PIL import Image

    return np.asarray(Image.fromarray(np.asarray(rgb, np.uint8)).resize((size, size), Image.BILINEAR))


def boxes_from_outputs(scores: np.ndarray, deltas: np.ndarray, anchors: np.ndarray, input_size: int,
                       sizes: list[tuple[int, int]] | tuple[int, int], *, score_threshold: float = 0.5,
                       iou_threshold: float = 0.45) -> list[tuple[np.ndarray, np.ndarray]]:
    """Detections per frame, ``(boxes (k, 4) in the original frame's pixels, scores (k,))``, from
    objectness probabilities ``scores`` (B, A) and box offsets ``deltas`` (B, A, 4) on ``anchors``
    (A, 4) of an ``input_size``² input: scores at or above the threshold, decoded, non-maximum
    suppressed, scaled back to each frame's (width, height) ``sizes`` (one for all, or one each)."""
    if isinstance(sizes, tuple):
        sizes = [sizes] * len(scores)
    results = []
    for i in range(len(scores)):
        keep = np.flatnonzero(scores[i] >= score_threshold)
        boxes = decode(deltas[i][keep], anchors[keep])
        kept = nms(boxes, scores[i][keep], iou_threshold)
        w, h = sizes[i]
        sx, sy = w / input_size, h / input_size
        b = boxes[kept] * np.array([sx, sy, sx, sy])
        b = np.clip(b, 0, [w, h, w, h])
        results.append((b, scores[i][keep][kept]))
    return results


class OnnxDetector:
    """The detector of an ONNX copy (:func:`mov3d.runtime.export_onnx` of an
    :class:`~mov3d.tracking.detector.AVOTDetector`): the same ``input_size``, ``use_audio`` and
    :meth:`detect` as the torch model, without torch."""

    runtime = "onnx"

    def __init__(self, model):
        meta = model.metadata
        if meta.get("kind") != "mov3d-detector":
            raise MovError(f"{model.path} is not an ONNX copy of mov3d detector weights")
        self.model = model
        self.args = dict(meta["args"])
        self.use_audio = bool(self.args["use_audio"])
        self.input_size = int(self.args["input_size"])
        self.anchors = make_anchors(self.input_size, STRIDES, SIZES, ASPECTS)

    def detect(self, images: np.ndarray, audio: np.ndarray | None, sizes: list[tuple[int, int]] | tuple[int, int],
               *, score_threshold: float = 0.5, iou_threshold: float = 0.45) -> list[tuple[np.ndarray, np.ndarray]]:
        """As :meth:`AVOTDetector.detect <mov3d.tracking.detector.AVOTDetector.detect>`."""
        x = np.ascontiguousarray(np.asarray(images).transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255)
        inputs = {"image": x}
        if self.use_audio:
            inputs["audio"] = (np.asarray(audio, np.float32) if audio is not None
                               else np.zeros((len(x), 64, 25), np.float32))
        out = self.model.run(**inputs)
        return boxes_from_outputs(out["scores"], out["deltas"], self.anchors, self.input_size, sizes,
                                  score_threshold=score_threshold, iou_threshold=iou_threshold)

