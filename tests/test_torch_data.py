from pathlib import Path

import numpy as np
import pytest
import torch

from mov3d.datasets.inputs import InputSpec, crop_square
from mov3d.datasets.preprocess import preprocess_key, scene_arrays
from mov3d.datasets.synth import synth
from mov3d.datasets.torch_data import SceneDataset, SingleViewDataset
from mov3d.errors import MovError
from mov3d.scenes.sample import SceneConfig
from mov3d.scenes.single import SingleConfig


def test_crop_keeps_aspect_and_pads():
    img = np.zeros((40, 60), np.float32)
    img[10:20, 10:50] = 1.0  # a 40 x 10 bright bar
    crop = crop_square(img, [10, 10, 50, 20], size=40)
    assert crop.shape == (40, 40)
    rows = np.flatnonzero(crop.mean(axis=1) > 0.5)
    assert 9 <= len(rows) <= 11 and abs(rows.mean() - 19.5) < 1  # a quarter of the height, centred
    assert crop[:, 5:35].mean(axis=0).min() > 0.2  # the full width
    assert not crop_square(img, [5, 5, 5, 9], size=84).any()  # empty box
    # a tall box at the right edge: its square (x 7..27) runs 7 px past the frame, which stays black
    edge = crop_square(np.ones((20, 20), np.float32), [15, 0, 20, 20], size=20)
    assert edge[:, 14:].max() == 0 and edge[:, :12].min() > 0.99


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes") / "ds"
    config = SceneConfig(objects=(1, 2), width=64, height=64, duration_s=1.0, fps=15, res=16, mesh_res=24,
                         categories=["table", "mug", "hollow_box"], split_fractions=(1.0, 0.0, 0.0))
    synth("scenes", root, n=2, seed=1, config=config, progress=False)
    return root


def test_scene_dataset_items(scene_root):
    data = SceneDataset(scene_root, "train", window=4)
    assert len(data) > 0
    item = data[0]
    assert item["frames"].shape == (4, 1, 84, 84) and item["audio"].shape == (4, 1, 84, 84)
    assert item["voxels"].shape == (16, 16, 16) and item["material"].dtype == torch.int64
    assert 0 <= item["frames"].min() and item["frames"].max() <= 1 and item["frames"].max() > 0
    assert not item["audio"][:, :, 64:, :].any() and not item["audio"][:, :, :, 25:].any()  # zero padding
    strides = {s for *_, s in data.items}
    assert strides == {1, 2, 3}


def test_preprocess_cache_is_reused(scene_root):
    sample = sorted(p for p in scene_root.iterdir() if p.name.startswith("scene_"))[0]
    first = scene_arrays(sample)
    cache = scene_root / ".preprocess" / preprocess_key({"kind": "scene", "inputs": InputSpec().to_dict()})
    assert (cache / f"{sample.name}.npz").is_file()
    (sample / "video.mp4").rename(sample / "video.bak")  # a cached sample needs no decoding
    try:
        again = scene_arrays(sample)
    finally:
        (sample / "video.bak").rename(sample / "video.mp4")
    assert all(np.array_equal(first[k], again[k]) for k in first)
    # other settings are another cache, with other arrays: never a stale one
    other = scene_arrays(sample, spec=InputSpec(n_mels=32))
    assert other["patches"].shape[2] == 32 and first["patches"].shape[2] == 64
    assert len(list((scene_root / ".preprocess").iterdir())) == 2
    assert np.array_equal(other["crops"], first["crops"])
    # the target frame is applied when an item is read: a run asked for the extents frame reads the same cache
    (sample / "video.mp4").rename(sample / "video.bak")
    try:
        extents = scene_arrays(sample, spec=InputSpec(target_frame="extents"))
    finally:
        (sample / "video.bak").rename(sample / "video.mp4")
    assert all(np.array_equal(first[k], extents[k]) for k in first)
    assert len(list((scene_root / ".preprocess").iterdir())) == 2


def test_single_view_dataset(tmp_path):
    config = SingleConfig(views=3, hits=2, image_size=48, res=16, mesh_res=24, categories=["mug"],
                          split_fractions=(1.0, 0.0, 0.0))
    synth("single", tmp_path / "sv", n=1, seed=2, config=config, progress=False)
    item = SingleViewDataset(tmp_path / "sv", "train", views=2)[0]
    assert item["frames"].shape == (2, 1, 84, 84) and item["audio"].shape == (2, 1, 84, 84)
    assert item["voxels"].shape == (16, 16, 16) and item["audio"].max() > 0


def test_not_a_dataset(tmp_path):
    with pytest.raises(MovError, match="not a mov3d dataset"):
        SceneDataset(tmp_path)


@pytest.mark.parametrize("content, match", [
    (b"\xff\xfe not utf-8", "not UTF-8"),
    (b"[" * 100000 + b"]" * 100000, "damaged"),  # nesting deeper than the parser allows
    (b'["scene_000000"]', "JSON object"),
    (b'{"kind": "scenes", "n": null, "splits": {}}', "'n' must be"),
    (b'{"kind": "scenes", "splits": {"../other/scene_000000": "train"}}', "not a plain name"),
    (b'{"kind": "scenes", "splits": {"scene_000000": "holdout"}}', "not train/val/test"),
    (b'{"kind": 3}', "'kind' must be"),
])
def test_a_bad_manifest_is_one_clear_error(tmp_path, content, match):
    from mov3d.datasets.torch_data import read_manifest

    (tmp_path / "manifest.json").write_bytes(content)
    with pytest.raises(MovError, match=match):
        read_manifest(tmp_path)


def test_a_bad_meta_is_one_clear_error(scene_root, tmp_path):
    import json
    import shutil

    from mov3d.datasets.torch_data import read_meta

    sample = sorted(p for p in scene_root.iterdir() if p.name.startswith("scene_"))[0]
    copy = tmp_path / sample.name
    shutil.copytree(sample, copy)
    meta = json.loads((copy / "meta.json").read_text())
    for change, match in (({"objects": [{**meta["objects"][0], "name": "../../../x/obj0"}]}, "plain name"),
                          ({"n_frames": 10**12}, "n_frames"), ({"objects": "obj0"}, "list of objects")):
        (copy / "meta.json").write_text(json.dumps({**meta, **change}))
        with pytest.raises(MovError, match=match):
            read_meta(copy)
    (copy / "meta.json").unlink()
    (copy / "meta.json").mkdir()  # a folder where the file should be
    with pytest.raises(MovError, match="not found"):
        read_meta(copy)


def test_epoch_spread_meets_other_items_each_epoch():
    from mov3d.datasets.build import EpochSpread

    data = list(range(1000))
    sub = EpochSpread(data, 100, seed=3)
    met, first = set(), None
    for epoch in range(10):
        sub.set_epoch(2, epoch)
        picks = [sub[i] for i in range(len(sub))]
        assert len(sub) == 100 and sorted(set(p // 10 for p in picks)) == list(range(100))  # one per run of 10
        first = first or picks
        met |= set(picks)
    assert len(met) >= 850  # ten epochs of a tenth meet nearly all (the same subset again would meet 100)
    sub.set_epoch(2, 0)
    assert [sub[i] for i in range(100)] == first  # reproducible: a resumed run draws the same items
    sub.set_epoch(3, 0)
    assert [sub[i] for i in range(100)] != first  # another stage, another start
    with pytest.raises(MovError, match="max_items"):
        EpochSpread(data, 0)


def test_training_cut_changes_by_epoch_validation_cut_does_not(scene_root):
    from mov3d.datasets.build import EpochSpread, build_dataset
    from mov3d.train.trainer import set_epoch

    train = build_dataset(scene_root, "train", window=4, max_items=5)
    fixed = build_dataset(scene_root, "train", window=4, max_items=5, augment=False)
    assert isinstance(train, EpochSpread) and not isinstance(fixed, EpochSpread) and len(fixed) == 5
    picks = set()
    for epoch in range(4):
        set_epoch(train, 1, epoch)
        assert train.dataset.epoch_key == (1, epoch)  # the samples' augmentation is keyed too
        picks.add(tuple(train.indices))
    assert len(picks) > 1


def test_memory_cache_is_bounded_by_bytes(scene_root):
    data = SceneDataset(scene_root, "train", window=4)
    names = sorted({name for name, *_ in data.items})
    one = sum(a.nbytes for a in scene_arrays(scene_root / names[0]).values())
    data.cache_bytes = one  # room for about one sample
    for i in range(len(data)):
        data[i]
        assert data._cached_bytes <= max(one, max(sum(a.nbytes for a in v.values()) for v in data._cache.values()))
        assert data._cached_bytes == sum(sum(a.nbytes for a in v.values()) for v in data._cache.values())
    assert len(data._cache) == 1 < len(names)


def test_preprocess_dataset_fills_the_cache(scene_root, tmp_path):
    import shutil

    from mov3d.datasets.preprocess import main, preprocess_dataset

    root = tmp_path / "copy"
    shutil.copytree(scene_root, root, ignore=shutil.ignore_patterns(".preprocess"))
    assert preprocess_dataset(root, workers=2, progress=False) == 2
    for sample in root.glob("scene_*"):
        (sample / "video.mp4").unlink()  # every sample is now read from the cache alone
    assert len(SceneDataset(root, "train", window=4)[0]["frames"]) == 4
    assert main([str(root), "--quiet"]) == 0
    with pytest.raises(MovError, match="workers"):
        preprocess_dataset(root, workers=0)
    with pytest.raises(SystemExit):
        main([str(tmp_path / "missing"), "--quiet"])


def test_strong_augment_zooms_about_the_centre_and_keeps_order():
    """A centred bright square zoomed by 1.2 (no shift) covers 1.2² of its area, stays centred, and
    the look change is monotonic (bright stays above dark) for any draw; values stay in [0, 1]."""
    from mov3d.datasets.torch_data import strong_augment

    crops = np.full((3, 84, 84), 0.2, np.float32)
    crops[:, 32:52, 32:52] = 0.8  # 20 x 20, centred on (41.5, 41.5)
    for seed in range(8):
        out = strong_augment(crops, np.random.default_rng(seed), zoom=(1.2, 1.2), max_shift=0.0)
        assert out.shape == crops.shape and out.dtype == np.float32 and 0 <= out.min() and out.max() <= 1
        inside, outside = out[:, 40:44, 40:44].mean(), out[:, :10, :10].mean()
        assert inside > outside + 0.1, seed
        bright = out[0] > (inside + outside) / 2
        assert abs(bright.sum() / 400 - 1.44) < 0.12, bright.sum()
        ys, xs = np.nonzero(bright)
        assert abs(ys.mean() - 41.5) < 0.6 and abs(xs.mean() - 41.5) < 0.6
    # the same draw for every frame of a window: equal frames stay equal but for the pixel noise
    out = strong_augment(crops, np.random.default_rng(0))
    assert np.abs(out[0] - out[1]).mean() < 0.05


def test_augment_modes(scene_root):
    from mov3d.datasets.torch_data import augment_mode
    from mov3d.errors import ParameterError

    assert augment_mode(True) == "shift" and augment_mode(False) == "none" and augment_mode("strong") == "strong"
    with pytest.raises(ParameterError):
        augment_mode("heavy")
    plain = SceneDataset(scene_root, "train", window=4)[0]["frames"]
    strong = SceneDataset(scene_root, "train", window=4, augment="strong", seed=3)
    a, b = strong[0]["frames"], strong[0]["frames"]
    assert torch.equal(a, b) and not torch.equal(a, plain)  # seeded per item and epoch, and changed
    strong.set_epoch(0, 1)
    assert not torch.equal(strong[0]["frames"], a)


def test_mix_audio_items_hear_the_scene_mix(scene_root):
    from mov3d.acoustics.wav import read_wav
    from mov3d.datasets.inputs import object_inputs
    from mov3d.datasets.preprocess import decode_frames, scene_mix_arrays
    from mov3d.datasets.torch_data import read_meta
    from mov3d.errors import ParameterError
    from mov3d.scenes.video import VideoReader

    own = SceneDataset(scene_root, "train", window=4, augment="strong", seed=3)
    mixed = SceneDataset(scene_root, "train", window=4, augment="strong", seed=3, mix_audio=1.0)
    half = SceneDataset(scene_root, "train", window=4, augment="strong", seed=3, mix_audio=0.5)
    name, k, start, stride = own.items[0]
    # the reference: the video's soundtrack through the same functions reconstruct uses for a user's video
    sample = scene_root / name
    meta = read_meta(sample)
    frames = decode_frames(sample / "video.mp4")
    times = np.arange(len(frames)) / meta["fps"]
    boxes = meta["objects"][k]["boxes"][:len(frames)]
    _, want = object_inputs(frames, boxes, times, (VideoReader(sample / "video.mp4").audio(44100), 44100), InputSpec(),
                            video_times_s=times)
    np.testing.assert_allclose(scene_mix_arrays(sample)["patches"].astype(np.float32), want, atol=1e-3)
    # not the WAV mix: the coded track is what a user's video is heard through
    _, wav = object_inputs(frames, boxes, times, read_wav(sample / "audio.wav"), InputSpec(), video_times_s=times)
    assert np.abs(wav - want).max() > 1e-2
    idx = np.arange(start, start + 4 * stride, stride)
    a, b = own[0], mixed[0]
    assert torch.equal(a["frames"], b["frames"])  # the crops' augmentation draws do not change
    np.testing.assert_allclose(b["audio"][:, 0, :64, :25].numpy(), want[idx], atol=1e-3)
    assert not torch.allclose(a["audio"], b["audio"])  # the object's own sound is not the mix
    picks = [torch.equal(half[i]["audio"], mixed[i]["audio"]) for i in range(len(half))]
    assert picks == [torch.equal(half[i]["audio"], mixed[i]["audio"]) for i in range(len(half))]  # deterministic
    assert 0 < sum(picks) < len(picks)
    with pytest.raises(ParameterError, match="mix_audio"):
        SceneDataset(scene_root, "train", window=4, mix_audio=1.5)


def test_visual_material_probe_reads_each_seen_objects_crops(scene_root, monkeypatch):
    # benchmarks/visual_material's objects: the cached crops of every object seen in enough frames, those frames
    # none black, with the material its meta names
    import json

    from mov3d.datasets.preprocess import scene_arrays
    from mov3d.errors import MovError

    monkeypatch.syspath_prepend(str(Path(__file__).parents[1]))
    from benchmarks.visual_material import object_crops

    crops, materials = object_crops(scene_root, "train", 3)
    want = []
    for name in sorted(json.loads((scene_root / "manifest.json").read_text())["splits"]):
        meta = json.loads((scene_root / name / "meta.json").read_text())
        arrays = scene_arrays(scene_root / name)
        want += [o["material_id"] for o, c in zip(meta["objects"], arrays["crops"], strict=True)
                 if (c.reshape(len(c), -1).max(axis=1) > 0).sum() >= 3]
    assert crops.shape[1:] == (3, 84, 84) and crops.dtype == np.uint8 and list(materials) == want
    assert (crops.reshape(len(crops), 3, -1).max(axis=2) > 0).all()
    with pytest.raises(MovError, match="seen in"):
        object_crops(scene_root, "train", 10_000)
