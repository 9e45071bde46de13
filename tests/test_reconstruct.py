"""mov3d reconstruct end to end on a generated scene, the report in a real browser, bad input."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from mov3d.datasets.synth import synth
from mov3d.errors import MovError, ParameterError
from mov3d.reconstruct import predict_object, reconstruct
from mov3d.scenes.sample import SceneConfig
from mov3d.shapes.categories import category_names
from mov3d.tracking.detector_training import DetectorConfig, train_detector
from mov3d.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    config = SceneConfig(objects=(1, 2), width=96, height=96, duration_s=1.0, fps=15, res=16, mesh_res=24,
                         categories=["table", "mug", "hollow_box"], split_fractions=(1.0, 0.0, 0.0))
    synth("scenes", root / "ds", n=2, seed=4, config=config, progress=False)
    train(TrainConfig(data=str(root / "ds"), epochs=(1, 1, 1), batch_size=8, max_items=16, category_weight=1.0),
          root / "run", progress=False)
    train_detector(DetectorConfig(data=str(root / "ds"), width=4, epochs=1, batch_size=8), root / "det",
                   progress=False)
    return root


def _run(setup, out, **kw):
    video = sorted((setup / "ds").glob("scene_*/video.mp4"))[0]
    return video, reconstruct(video, out, model=setup / "run" / "checkpoints" / "last.pt", tracker="gt",
                              progress=False, **kw)


def test_reconstruct_writes_every_object(setup, tmp_path):
    from mov3d.datasets.preprocess import scene_arrays
    from mov3d.models.checkpoint import input_spec_of
    from mov3d.models.presets import frames_per_window
    from mov3d.reconstruct import load_model
    from mov3d.shapes.grid import VoxelGrid
    from mov3d.tracking.tracks import from_meta

    video, result = _run(setup, tmp_path / "out")
    meta = json.loads((video.parent / "meta.json").read_text())
    assert len(result["objects"]) == len(meta["objects"])
    model, ckpt = load_model(setup / "run" / "checkpoints" / "last.pt")
    # an independent path to the same prediction: the training cache's inputs of each object's
    # visible frames, windowed by predict_object
    cached = scene_arrays(video.parent, spec=input_spec_of(ckpt))
    frames = {t.label: t.frames for t in from_meta(meta).tracks}
    names = [o["name"] for o in meta["objects"]]
    for obj in result["objects"]:
        with np.load(tmp_path / "out" / f"{obj['name']}.npz") as d:
            p = d["probability"]
        assert p.shape == (16, 16, 16) and 0 <= p.min() and p.max() <= 1
        assert obj["audio"] == "source"  # a generated sample: each object's own sound
        truth_name = obj["ground_truth_object"]
        k, f = names.index(truth_name), frames[truth_name]
        window = frames_per_window(ckpt["config"]["preset"])
        expected = predict_object(model, window, cached["crops"][k][f] / np.float32(255),
                                  cached["patches"][k][f].astype(np.float32))
        assert np.allclose(p, expected.occupancy, atol=1e-6)
        top = sorted(range(len(expected.material)), key=lambda i: -expected.material[i])[:5]
        assert obj["material_probabilities"] == pytest.approx(
            {ckpt["labels"]["materials"][i]: float(expected.material[i]) for i in top}, abs=1e-4)
        assert obj["category"] == max(obj["category_probabilities"], key=obj["category_probabilities"].get)
        assert obj["category"] in category_names()
        # the material: the damping fit of the object's sound where it decides, else the network's
        assert obj["material_network"] == max(obj["material_probabilities"], key=obj["material_probabilities"].get)
        sound = obj["material_from_sound"]
        by_ring = bool(sound["material"])
        assert obj["material"] == (sound["material"] if by_ring else obj["material_network"])
        assert obj["material_by"] == ("ring" if by_ring else "network")
        if sound["material"]:
            assert sound["modes"] >= 3 and min(sound["misfit"], key=sound["misfit"].get) == sound["material"]
        truth = VoxelGrid.load(video.parent / "voxels" / f"{truth_name}.npz").occupancy
        predicted = p >= result["threshold"]
        union = np.count_nonzero(predicted | truth)
        iou = np.count_nonzero(predicted & truth) / union if union else 1.0
        assert obj["ground_truth"]["iou"] == pytest.approx(iou, abs=1e-4)
        assert obj["occupied_voxels"] == int(predicted.sum())
    for name in ("report.html", "result.json", "viewer.js", "tracks.png", "tracks.txt"):
        assert (tmp_path / "out" / name).is_file()
    # the page says which frame the shapes are drawn in (this model's: the default, canonical)
    assert result["target_frame"] == "canonical"
    assert "shapes in the canonical frame" in (tmp_path / "out" / "report.html").read_text()
    assert set(result["timings_s"]) >= {"tracking_s", "model_s", "writing_s"}


def test_window_averaging_is_the_mean_of_windows(setup):
    from mov3d.reconstruct import load_model

    model, _ = load_model(setup / "run" / "checkpoints" / "last.pt")
    rng = np.random.default_rng(0)
    crops, patches = rng.random((6, 84, 84), np.float32), rng.random((6, 64, 25), np.float32)
    full = predict_object(model, 4, crops, patches)  # windows start at 0, 2 (and 2 = 6 - 4)
    a = predict_object(model, 4, crops[0:4], patches[0:4])
    b = predict_object(model, 4, crops[2:6], patches[2:6])
    for field in ("occupancy", "material", "category"):
        assert np.allclose(getattr(full, field), (getattr(a, field) + getattr(b, field)) / 2, atol=1e-6)
    short = predict_object(model, 4, crops[:2], patches[:2])  # padded by repeating the last frame
    assert short.occupancy.shape == full.occupancy.shape


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium is not installed")
def test_report_renders_in_headless_chromium(setup, tmp_path):
    _run(setup, tmp_path / "out")
    page = (tmp_path / "out" / "report.html").resolve()
    proc = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                           "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    dom = proc.stdout
    if proc.returncode != 0 and not dom.strip():  # the browser itself could not start here
        pytest.skip(f"chromium did not start: {proc.stderr.strip()[-300:]}")
    assert "mov3d reconstruction" in dom
    rendered = [int(v) for v in __import__("re").findall(r'data-rendered="(\d+)"', dom)]
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    meshes = [o for o in result["objects"] if o.get("mesh")]
    assert len(rendered) == len(meshes) and all(r == o["triangles"] for r, o in zip(rendered, meshes, strict=True))


def test_bad_model_and_unwritable_output(setup, tmp_path):
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"nope")
    video = sorted((setup / "ds").glob("scene_*/video.mp4"))[0]
    with pytest.raises(MovError, match="not a readable"):
        reconstruct(video, tmp_path / "o", model=bad, tracker="gt", progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(MovError):
        _run(setup, tmp_path / "file" / "out")
    with pytest.raises(ParameterError, match="fused tracker only"):  # refused before any work
        reconstruct(video, tmp_path / "o", tracker="gt", frame_step=2, progress=False)
    assert not (tmp_path / "o").exists()


def test_reconstruct_a_video_it_did_not_make(setup, tmp_path):
    from mov3d.scenes.video import write_video

    frames = np.full((12, 120, 160, 3), 40, np.uint8)
    for i in range(12):  # an orange block sliding over a grey background, no soundtrack
        frames[i, 40:90, 20 + 6 * i:80 + 6 * i] = (200, 120, 60)
    write_video(tmp_path / "mine.mp4", frames, fps=24)
    result = reconstruct(tmp_path / "mine.mp4", tmp_path / "out", model=setup / "run" / "checkpoints" / "last.pt",
                         progress=False)  # the shipped detector
    assert result["objects"] and not result["audio"] and result["frame_step"] == 1
    assert any("no audio" in n for n in result["notes"])
    assert all(o["audio"] == "none" and "ground_truth" not in o for o in result["objects"])
    assert (tmp_path / "out" / "report.html").is_file()


def test_material_of_a_video_alone_is_the_damping_fit_of_the_mix(setup, tmp_path):
    """A generated video copied away from its per-object sources (its meta.json beside it, for the
    ground-truth tracks): every object hears the mix; at refined onsets the damping fit names the material
    where it decides (measured better than the network there on most sets, benchmarks/reconstruct_quality),
    else the network, whose answer stays in ``material_network``."""
    video = sorted((setup / "ds").glob("scene_*/video.mp4"))[0]
    shutil.copy(video, tmp_path / "video.mp4")
    shutil.copy(video.parent / "meta.json", tmp_path / "meta.json")
    result = reconstruct(tmp_path / "video.mp4", tmp_path / "out", model=setup / "run" / "checkpoints" / "last.pt",
                         tracker="gt", progress=False)
    assert result["audio"] and result["objects"]
    decided = 0
    for obj in result["objects"]:
        assert obj["audio"] == "mix" and "material_from_sound" in obj
        sound = obj["material_from_sound"]["material"]
        assert obj["material"] == (sound or obj["material_network"])
        assert obj["material_by"] == ("ring" if sound else "network")
        decided += bool(sound)
    assert decided  # the fixture's scenes ring: some object's material is read from the mix


def test_a_sample_of_another_generator_is_reconstructed(setup, tmp_path):
    """A meta.json beside the video whose objects name no category or material (another engine's footage,
    as scripts/make_foreign_videos.sh writes): the objects are matched to its boxes and reconstructed;
    the truth says only what the meta holds."""
    video = sorted((setup / "ds").glob("scene_*/video.mp4"))[0]
    meta = json.loads((video.parent / "meta.json").read_text())
    for o in meta["objects"]:
        del o["category"], o["material"]
    shutil.copy(video, tmp_path / "video.mp4")
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    result = reconstruct(tmp_path / "video.mp4", tmp_path / "out", model=setup / "run" / "checkpoints" / "last.pt",
                         tracker="gt", progress=False)
    assert len(result["objects"]) == len(meta["objects"])
    for obj in result["objects"]:
        assert obj["ground_truth_object"] in {o["name"] for o in meta["objects"]}
        assert obj["ground_truth"] == {}
    page = (tmp_path / "out" / "report.html").read_text()
    assert page.count("ground truth: an object of the sample") == len(result["objects"])


def test_cli_reports_a_bad_video_in_one_line(tmp_path, capsys):
    from mov3d.cli import main

    (tmp_path / "clip.mp4").write_text("not a video")
    assert main(["reconstruct", str(tmp_path / "clip.mp4"), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mov3d: error:") and "clip.mp4" in err[0]
    assert not (tmp_path / "out").exists()


def test_quality_benchmark_keeps_the_grids_it_scores(setup, tmp_path):
    """``benchmarks reconstruct_quality --save-grids``: one row of probabilities and truth per matched
    object, its IoU curve recomputed from them agreeing with each object's own IoU in result.json at
    reconstruct's threshold, and the best constant refitted on the saved truth."""
    import sys
    from pathlib import Path

    from mov3d.evaluate.baselines import best_constant
    from mov3d.metrics.voxel import voxel_iou

    repo = Path(__file__).resolve().parents[1]
    grids = tmp_path / "grids.npz"
    out = subprocess.run([sys.executable, "-m", "benchmarks", "reconstruct_quality", "--data", str(setup / "ds"),
                          "--splits", "train", "--tracker", "gt", "--model",
                          str(setup / "run" / "checkpoints" / "last.pt"), "--save-grids", str(grids)],
                         cwd=repo, capture_output=True, text=True, check=True)
    figures = json.loads(out.stdout)
    with np.load(grids) as d:
        p, truth = d["probability"].astype(np.float32), d["truth"]
    assert len(p) == len(truth) == figures["matched_objects"] > 0 and truth.dtype == bool
    assert p.shape[1:] == (16, 16, 16) and 0 <= p.min() and p.max() <= 1
    assert not list(tmp_path.glob("*.partial*"))
    curve = figures["iou_by_threshold"]
    # reconstruct cuts at the checkpoint's threshold (0.4 for an unexported run)
    assert curve["0.40"] == pytest.approx(figures["mean_iou"], abs=2e-3)
    assert float(voxel_iou(p, truth, [0.4]).mean()) == pytest.approx(figures["mean_iou"], abs=2e-2)  # float16
    assert figures["best_constant_shape"]["iou"] == pytest.approx(best_constant(truth)["iou"], abs=1e-3)
