"""ONNX copies of the networks (mov3d.runtime): the same outputs as torch, float16 storage exact,
stale copies never run, the shipped copies current, and the inference path free of torch."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from mov3d.datasets.inputs import InputSpec
from mov3d.errors import MovError, ParameterError
from mov3d.models.checkpoint import save_checkpoint
from mov3d.models.mov3d_net import build_model
from mov3d.reconstruct import OnnxPredictor, TorchPredictor, default_model, export_model_onnx, load_predictor
from mov3d.runtime import onnx_copy, runtime_choice
from mov3d.tracking.detections import OnnxDetector
from mov3d.tracking.detector import AVOTDetector

pytest.importorskip("onnx")


def _checkpoint(path, variant="av", seed=0, half=True):
    torch.manual_seed(seed)
    library = variant == "av-library"  # with a shape library (the blend of its shapes and the decoder's)
    args = {"variant": "av" if library else variant, "res": 16, "image_size": 84, "channels": (4, 8, 8),
            "embed_dim": 16, "n_categories": 3 if variant != "a" else 0, **({"n_shapes": 6} if library else {})}
    model = build_model("3d-mov", **args).eval()
    if library:
        model.set_library(torch.rand(6, 16, 16, 16, generator=torch.Generator().manual_seed(seed)) < 0.3)
    with torch.no_grad():  # batch norms with statistics of their own, so that eval mode is not the identity
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm3d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 2.0)
        if half:  # what a shipped checkpoint holds: weights that float16 stores exactly
            for p in model.state_dict().values():
                if p.is_floating_point():
                    p.copy_(p.half().float())
    save_checkpoint(path, model, model_name="3d-mov", model_args=args, input_spec=InputSpec(),
                    config={"preset": "tiny", "window": 4}, threshold=0.3)
    return path


@pytest.fixture(autouse=True)
def _auto_runtime(monkeypatch):
    monkeypatch.delenv("MOV3D_RUNTIME", raising=False)


@pytest.mark.parametrize("variant", ["av", "v", "a", "av-library"])
def test_model_copy_matches_torch(tmp_path, monkeypatch, variant):
    import onnx

    weights = _checkpoint(tmp_path / "m.pt", variant)
    export_model_onnx(weights)
    predictor, fields = load_predictor(weights)
    assert isinstance(predictor, OnnxPredictor) and fields["runtime"] == "onnx"
    assert fields["threshold"] == 0.3 and fields["config"]["window"] == 4
    monkeypatch.setenv("MOV3D_RUNTIME", "torch")
    reference, torch_fields = load_predictor(weights)
    assert isinstance(reference, TorchPredictor)
    assert torch_fields["labels"] == fields["labels"] and torch_fields["input_spec"] == fields["input_spec"]
    rng = np.random.default_rng(1)
    for batch in (1, 5):  # the batch axis is dynamic
        frames = rng.random((batch, 4, 1, 84, 84), dtype=np.float32)
        audio = rng.random((batch, 4, 1, 84, 84), dtype=np.float32)
        got, want = predictor(frames, audio), reference(frames, audio)
        for key in ("occupancy", "material", "category"):
            if want[key] is None:
                assert got[key] is None
            else:  # float32 kernels of two libraries: rounding apart
                np.testing.assert_allclose(got[key], want[key], atol=2e-5, rtol=1e-4)
    # every weight is stored as float16 (the checkpoint's weights are float16-exact)
    kinds = {init.data_type for init in onnx.load(str(tmp_path / "m.onnx")).graph.initializer
             if init.dims and np.prod(init.dims) >= 16}
    assert onnx.TensorProto.FLOAT not in kinds and onnx.TensorProto.FLOAT16 in kinds


def test_exported_library_is_stored_as_bits(tmp_path):
    """An exported checkpoint holds the shape library as bits (numpy.packbits), loads back to the same
    model, and its ONNX copy holds the bits too, unpacked in the graph (outputs: the test above)."""
    import onnx

    from mov3d.models.checkpoint import export_checkpoint, load_checkpoint

    weights = _checkpoint(tmp_path / "m.pt", "av-library")
    export_checkpoint(weights, tmp_path / "x.pt", threshold=0.3)
    raw = torch.load(tmp_path / "x.pt", weights_only=False)
    assert raw["packed_bits"] == {"library": [6, 16, 16, 16]}
    assert raw["state_dict"]["library"].shape == (6 * 16**3 // 8,)  # one bit a voxel
    before, _ = load_checkpoint(weights)
    after, ckpt = load_checkpoint(tmp_path / "x.pt")
    assert "packed_bits" not in ckpt and ckpt["threshold"] == 0.3
    assert after.library.dtype == torch.uint8 and torch.equal(after.library, before.library)
    for (name, a), (_, b) in zip(before.state_dict().items(), after.state_dict().items(), strict=True):
        assert torch.equal(a.float(), b.float()), name  # float16-exact weights: the same numbers
    export_checkpoint(tmp_path / "x.pt", tmp_path / "y.pt")  # exporting an export: packed once, not twice
    assert torch.equal(load_checkpoint(tmp_path / "y.pt")[0].library, before.library)
    export_model_onnx(tmp_path / "x.pt")
    sizes = {init.name: int(np.prod(init.dims)) for init in onnx.load(str(tmp_path / "x.onnx")).graph.initializer
             if init.data_type == onnx.TensorProto.UINT8}
    assert sizes == {"library_bits": 6 * 16**3 // 8}


def test_bad_packed_record_is_a_clear_error(tmp_path):
    from mov3d.models.checkpoint import export_checkpoint, load_checkpoint

    export_checkpoint(_checkpoint(tmp_path / "m.pt", "av-library"), tmp_path / "x.pt")
    raw = torch.load(tmp_path / "x.pt", weights_only=False)
    for packed, state, match in [
            ({"library": [6, 16, 16, 17]}, None, "holds 3072 bytes, not the 3264"),
            ({"library": "6x16"}, None, "not a 1-D uint8 tensor with a shape"),
            ({"absent": [4]}, None, "not a 1-D uint8 tensor"),
            ([6, 16, 16, 16], None, "must map weight names"),
            (None, raw["state_dict"]["library"].float(), "not a 1-D uint8 tensor")]:
        bad = dict(raw, packed_bits=packed if packed is not None else raw["packed_bits"])
        if state is not None:
            bad["state_dict"] = dict(raw["state_dict"], library=state)
        torch.save(bad, tmp_path / "bad.pt")
        with pytest.raises(MovError, match=match):
            load_checkpoint(tmp_path / "bad.pt")
    unpacked = dict(raw, state_dict=dict(raw["state_dict"]))
    del unpacked["packed_bits"]  # bits without their record: the weights do not fit the model
    torch.save(unpacked, tmp_path / "bad.pt")
    with pytest.raises(MovError, match="do not fit"):
        load_checkpoint(tmp_path / "bad.pt")


def test_float32_weights_stay_float32(tmp_path):
    import onnx

    weights = _checkpoint(tmp_path / "m.pt", half=False)
    export_model_onnx(weights)
    kinds = {init.data_type for init in onnx.load(str(tmp_path / "m.onnx")).graph.initializer
             if init.dims and np.prod(init.dims) >= 16}
    assert onnx.TensorProto.FLOAT in kinds  # weights float16 cannot hold exactly are not rounded


def test_stale_or_missing_copy_falls_back_or_fails(tmp_path, monkeypatch):
    weights = _checkpoint(tmp_path / "m.pt")
    assert onnx_copy(weights) is None  # no copy: torch
    export_model_onnx(weights)
    assert onnx_copy(weights) is not None
    _checkpoint(weights, seed=1)  # retrained, not exported again
    assert onnx_copy(weights) is None
    assert isinstance(load_predictor(weights)[0], TorchPredictor)
    monkeypatch.setenv("MOV3D_RUNTIME", "onnx")
    with pytest.raises(MovError, match="exported from another version"):
        onnx_copy(weights)
    monkeypatch.setenv("MOV3D_RUNTIME", "tensorflow")
    with pytest.raises(ParameterError, match="MOV3D_RUNTIME"):
        runtime_choice()


def test_predictor_is_loaded_once_per_file_version(tmp_path, monkeypatch):
    weights = _checkpoint(tmp_path / "m.pt")
    export_model_onnx(weights)
    first, fields = load_predictor(weights)
    fields["notes"].append("a caller's note")
    again, fields_again = load_predictor(weights)
    assert again is first and fields_again["notes"] == []  # the cached fields are not the caller's to change
    monkeypatch.setenv("MOV3D_RUNTIME", "torch")
    assert isinstance(load_predictor(weights)[0], TorchPredictor)
    monkeypatch.delenv("MOV3D_RUNTIME")
    os.utime(tmp_path / "m.onnx", ns=(1, 1))  # a new ONNX copy: built again
    assert load_predictor(weights)[0] is not first
    _checkpoint(weights, seed=1)  # retrained: its stale copy no longer runs
    assert isinstance(load_predictor(weights)[0], TorchPredictor)


def test_not_an_onnx_file(tmp_path, monkeypatch):
    weights = _checkpoint(tmp_path / "m.pt")
    (tmp_path / "m.onnx").write_bytes(b"not a model")
    with pytest.raises(MovError, match="not a readable ONNX model"):
        onnx_copy(weights)


@pytest.mark.parametrize("use_audio", [True, False])
def test_detector_copy_matches_torch(tmp_path, use_audio):
    torch.manual_seed(2)
    det = AVOTDetector(use_audio=use_audio, width=4, input_size=96).eval()
    with torch.no_grad():
        for m in det.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    from mov3d.runtime import OnnxModel

    det.export_onnx(tmp_path / "d.onnx")
    copy = OnnxDetector(OnnxModel(tmp_path / "d.onnx"))
    assert copy.input_size == 96 and copy.use_audio is use_audio
    np.testing.assert_allclose(copy.anchors, det.anchors.numpy(), atol=1e-6)
    rng = np.random.default_rng(3)
    images = rng.integers(0, 256, (3, 96, 96, 3), dtype=np.uint8)
    audio = rng.random((3, 64, 25), dtype=np.float32)
    kwargs = {"score_threshold": 0.3}
    for patches in (audio, None):
        want = det.fused().detect(images, patches, (320, 240), **kwargs)
        got = copy.detect(images, patches, (320, 240), **kwargs)
        assert sum(len(b) for b, _ in want) > 0  # the comparison is not of empty lists
        for (bw, sw), (bg, sg) in zip(want, got, strict=True):
            assert len(bw) == len(bg)
            np.testing.assert_allclose(bg, bw, atol=1e-3)
            np.testing.assert_allclose(sg, sw, atol=1e-5)


def test_shipped_copies_are_current():
    """scripts/export_weights.py --onnx-only after every change of a shipped .pt."""
    from mov3d.tracking.trackers import default_weights

    for weights in (default_model(), default_weights(True), default_weights(False)):
        assert onnx_copy(weights) is not None, f"{weights.name}: run python scripts/export_weights.py --onnx-only"


def test_inference_never_imports_torch():
    code = ("import sys, json; from mov3d.reconstruct import load_predictor; "
            "from mov3d.tracking.trackers import _inference_detector, default_weights; "
            "p, f = load_predictor(); d = _inference_detector(default_weights()); "
            "print(json.dumps([f['runtime'], d.runtime, 'torch' in sys.modules]))")
    env = {k: v for k, v in os.environ.items() if k != "MOV3D_RUNTIME"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == ["onnx", "onnx", False]


def test_cli_export(tmp_path, capsys):
    from mov3d.cli import main

    weights = _checkpoint(tmp_path / "last.pt")
    assert main(["model", "export-onnx", str(weights)]) == 0
    assert isinstance(load_predictor(weights)[0], OnnxPredictor)
    det = AVOTDetector(width=4, input_size=64)
    torch.save({"kind": "mov3d-detector", "args": det.constructor_args(), "state_dict": det.state_dict()},
               tmp_path / "detector.pt")
    assert main(["model", "export-onnx", str(tmp_path / "detector.pt")]) == 0
    assert onnx_copy(tmp_path / "detector.pt") is not None
    torch.save({"something": 1}, tmp_path / "other.pt")
    assert main(["model", "export-onnx", str(tmp_path / "other.pt")]) == 2
    assert "neither a 3D-MOV checkpoint nor detector weights" in capsys.readouterr().err
    assert not (tmp_path / "other.onnx").exists()
