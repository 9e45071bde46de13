"""Inference without torch: the shipped networks' ONNX copies, run by ONNX Runtime.

Beside each shipped weights file ``X.pt`` lies ``X.onnx`` (made by ``scripts/export_weights.py`` with
:func:`export_onnx`): the same network in eval mode, its weights stored as float16 wherever that is
exact (every weight of a float16 ``.pt``; ONNX Runtime casts them to float32 once, when it loads
them), and a metadata entry ``mov3d`` (JSON) with what a caller needs instead of the checkpoint's
fields (constructor arguments, input spec, labels, threshold) and the sha256 of the ``.pt`` it was
exported from.

Why: a cold ``mov3d reconstruct`` spent 1.2-1.3 s of ~3.4 s importing torch; importing ONNX Runtime
takes ~0.1-0.2 s and its CPU kernels run these networks about as fast (``benchmarks/reconstruct.py``).

Which runtime runs ``X.pt`` (:func:`onnx_copy`): ``MOV3D_RUNTIME=torch`` always torch;
``MOV3D_RUNTIME=onnx`` the ONNX copy, and an error when there is none usable; unset or ``auto``: the
ONNX copy when onnxruntime imports, ``X.onnx`` exists and records the current ``X.pt``'s sha256 (a
retrained ``.pt`` without a fresh export runs in torch, never with stale weights), else torch.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError

RUNTIMES = ("auto", "onnx", "torch")
METADATA_KEY = "mov3d"


def runtime_choice() -> str:
    """``MOV3D_RUNTIME`` (``auto`` when unset), checked."""
    choice = os.environ.get("MOV3D_RUNTIME", "auto").strip().lower() or "auto"
    if choice not in RUNTIMES:
        raise ParameterError(f"MOV3D_RUNTIME must be one of {', '.join(RUNTIMES)}, got {choice!r}")
    return choice


def sha256_file(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        return None
    return onnxruntime


def onnx_copy(weights: str | os.PathLike, *, threads: int = 0) -> OnnxModel | None:
    """The ONNX copy of ``weights`` (``X.pt`` -> ``X.onnx``) loaded in a session, when the rules of
    the module docstring say it runs; None when torch should run ``weights``."""
    choice = runtime_choice()
    if choice == "torch":
        return None
    weights = Path(weights)
    candidate = weights.with_suffix(".onnx")
    why, model = None, None
    if _onnxruntime() is None:
        why = "onnxruntime is not installed (pip install onnxruntime)"
    elif not candidate.is_file():
        why = f"there is no {candidate.name} beside it (mov3d model export-onnx {weights.name} makes one)"
    elif not weights.is_file():
        why = f"{weights} does not exist"
    else:
        model = OnnxModel(candidate, threads=threads)
        if model.metadata.get("source_sha256") != sha256_file(weights):
            why, model = f"{candidate.name} was exported from another version of {weights.name} (export it again)", None
    if model is not None:
        return model
    if choice == "onnx":
        raise MovError(f"MOV3D_RUNTIME=onnx, but {weights} has no usable ONNX copy: {why}")
    return None


class OnnxModel:
    """One ONNX file in an ONNX Runtime session: ``run(**inputs)`` -> {output name: array}.

    ``threads``: intra-op threads (0: ONNX Runtime's default, one per core). Threads never spin
    while waiting for work, so that an idle session leaves the cores to the rest of the pipeline."""

    def __init__(self, path: str | os.PathLike, *, threads: int = 0):
        ort = _onnxruntime()
        if ort is None:
            raise MovError("onnxruntime is not installed (pip install onnxruntime)")
        self.path = Path(path)
        if not self.path.is_file():
            raise MovError(f"{self.path} does not exist")
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise MovError(f"{self.path} is not a readable ONNX model ({exc})") from None
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise MovError(f"{self.path} has no mov3d metadata: it was not exported by mov3d")
        try:
            self.metadata = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise MovError(f"{self.path}: its mov3d metadata is not JSON ({exc})") from None
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]

    def run(self, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        missing = set(self.input_names) - set(inputs)
        if missing:
            raise ParameterError(f"{self.path.name} needs inputs {sorted(missing)}")
        feed = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in inputs.items() if k in self.input_names}
        return dict(zip(self.output_names, self.session.run(self.output_names, feed), strict=True))


def export_onnx(module, inputs: tuple, path: str | os.PathLike, *, input_names: list[str],
                output_names: list[str], batch_axes: bool = True, metadata: dict,
                source: str | os.PathLike | None = None, opset: int = 17) -> Path:
    """Export the torch ``module`` (eval mode, called with ``inputs``) to ``path`` atomically.

    Every float32 weight that float16 holds exactly is stored as float16 with a cast to float32 at
    the graph's start (half the bytes; the same numbers). ``batch_axes``: the first axis of every
    input and output is dynamic. ``metadata`` (JSON-able) is stored under ``mov3d`` together with
    ``source_sha256``, the sha256 of ``source`` (the weights file this is a copy of). Needs torch and
    the ``onnx`` package (development only: loading needs neither)."""
    import tempfile
    import warnings

    import onnx
    import torch
    from onnx import TensorProto, helper, numpy_helper

    from mov3d.fileio import atomic_file

    meta = dict(metadata)
    if source is not None:
        meta["source_sha256"] = sha256_file(source)
    axes = {n: {0: "batch"} for n in [*input_names, *output_names]} if batch_axes else None
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        # torch's TorchScript-based exporter (dynamo=False) is deprecated but still the one that exports
        # these networks as plain ONNX operators with a dynamic batch axis; its warnings say only that
        warnings.simplefilter("ignore", DeprecationWarning)
        raw = Path(tmp) / "raw.onnx"
        with torch.no_grad():
            torch.onnx.export(module.eval(), inputs, str(raw), dynamo=False, input_names=input_names,
                              output_names=output_names, dynamic_axes=axes, opset_version=opset,
                              do_constant_folding=False)  # keeps batch norms apart: float16 weights stay exact
        model = onnx.load(str(raw))
    graph = model.graph
    casts, kept = [], []
    for init in graph.initializer:
        w = numpy_helper.to_array(init)
        if init.data_type == TensorProto.FLOAT and w.size >= 16 and np.array_equal(
                w.astype(np.float16).astype(np.float32), w):
            half = numpy_helper.from_array(w.astype(np.float16), init.name + "__f16")
            kept.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=TensorProto.FLOAT,
                                          name=init.name + "__cast"))
        else:
            kept.append(init)
    del graph.initializer[:]
    graph.initializer.extend(kept)
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(casts + nodes)
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta, default=str)
    onnx.checker.check_model(model)
    with atomic_file(path) as out:
        onnx.save(model, str(out))
    return Path(path)


def export_copy(weights: str | os.PathLike) -> Path:
    """Write the ONNX copy beside ``weights`` (``X.pt`` -> ``X.onnx``): a 3D-MOV checkpoint
    (:func:`mov3d.reconstruct.export_model_onnx`) or detector weights
    (:meth:`~mov3d.tracking.detector.AVOTDetector.export_onnx`), told apart by the file's content."""
    from mov3d.fileio import load_torch_file

    weights = Path(weights)
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise MovError("exporting needs the onnx package: pip install onnx onnxscript") from None
    ckpt = load_torch_file(weights, "mov3d weights")
    if ckpt.get("kind") == "mov3d-detector":
        from mov3d.tracking.detector_training import load_detector

        load_detector(weights).export_onnx(weights.with_suffix(".onnx"), source=weights)
    elif "model_name" in ckpt:
        from mov3d.reconstruct import export_model_onnx

        export_model_onnx(weights)
    else:
        raise MovError(f"{weights} is neither a 3D-MOV checkpoint nor detector weights")
    return weights.with_suffix(".onnx")
