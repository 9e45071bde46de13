"""The detector, the trackers over real (generated) videos, and bad video input."""

import json

import numpy as np
import pytest
import torch

from mov3d.datasets.synth import synth
from mov3d.errors import MovError, ParameterError
from mov3d.scenes.sample import SceneConfig
from mov3d.scenes.video import write_video
from mov3d.tracking.boxes import corners, iou_matrix
from mov3d.tracking.detector import AVOTDetector, detection_loss, match_anchors
from mov3d.tracking.detector_training import DetectorConfig, load_detector, train_detector
from mov3d.tracking.trackers import track_video


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("trk") / "ds"
    config = SceneConfig(objects=(1, 2), width=96, height=96, duration_s=1.0, fps=15, res=16, mesh_res=24,
                         categories=["table", "mug", "hollow_box"], split_fractions=(0.5, 0.5, 0.0))
    synth("scenes", root, n=4, seed=3, config=config, progress=False)
    return root


@pytest.fixture(scope="module")
def weights(scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("det")
    # enough training (~15 s) that the detector finds the objects of its training videos: the tracker
    # tests below then check that tracking recovers them
    train_detector(DetectorConfig(data=str(scenes), width=8, epochs=20, batch_size=4, frame_step=1), out,
                   progress=False)
    return out / "detector.pt"


def test_anchor_matching_marks_each_box_best_anchor():
    det = AVOTDetector(width=4)
    anchors = det.anchors.numpy()
    gt = np.array([[10.0, 20.0, 40.0, 60.0], [70.0, 70.0, 120.0, 110.0]])
    labels, targets = match_anchors(gt, anchors)
    iou = iou_matrix(corners(anchors), gt)
    assert labels[iou.argmax(0)].tolist() == [1, 1]
    assert set(np.unique(labels)) <= {-1, 0, 1}
    forced = set(iou.argmax(0).tolist())
    positives = set(np.flatnonzero(labels == 1).tolist())
    assert positives == forced | set(np.flatnonzero(iou.max(1) >= 0.5).tolist())
    assert np.all(labels[(iou.max(1) >= 0.4) & (iou.max(1) < 0.5)] != 0)  # the grey zone is never negative
    neg = labels == 0
    assert np.all(iou.max(1)[neg] < 0.4) and np.all(targets[~(labels == 1)] == 0)


@pytest.mark.parametrize("neck", ["none", "fpn"])
def test_detector_shapes_and_gradients(neck):
    for use_audio in (True, False):
        det = AVOTDetector(use_audio=use_audio, width=4, neck=neck)
        out = det(torch.rand(2, 3, 128, 128), torch.rand(2, 64, 25))
        assert out["scores"].shape == (2, len(det.anchors)) and out["deltas"].shape == (2, len(det.anchors), 4)
        labels = torch.zeros(2, len(det.anchors), dtype=torch.long)
        labels[:, :5] = 1
        parts = detection_loss(out, labels, torch.zeros(2, len(det.anchors), 4))
        (parts["objectness"] + parts["box"]).backward()
        assert all(p.grad is not None for p in det.parameters())
    # audio reaches the detection: changing the patch changes the scores
    det = AVOTDetector(width=4).eval()
    image = torch.rand(1, 3, 128, 128)
    assert not torch.allclose(det(image, torch.zeros(1, 64, 25))["scores"], det(image, torch.ones(1, 64, 25))["scores"])


@pytest.mark.parametrize("neck", ["none", "fpn"])
def test_fused_detector_is_the_same_function(neck):
    """Batch norms folded into their convolutions: the eval-mode outputs agree to float32 rounding,
    no batch norm is left, and the original model is untouched."""
    torch.manual_seed(0)
    det = AVOTDetector(width=4, neck=neck)
    for m in det.modules():  # running statistics and affine terms far from the identity
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.2, 3)
            m.weight.data.uniform_(0.5, 2)
            m.bias.data.uniform_(-1, 1)
    det.eval()
    fused = det.fused()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in det.modules())
    image, audio = torch.rand(3, 3, 128, 128), torch.rand(3, 64, 25)
    with torch.no_grad():
        a, b = det(image, audio), fused(image, audio)
    for key in ("scores", "deltas"):
        scale = a[key].abs().max()
        assert (a[key] - b[key]).abs().max() <= 1e-4 * scale


def test_fpn_carries_deep_features_to_the_finest_map():
    """With the pyramid, an input change seen only by the deepest (stride-32) block's receptive field
    reaches the stride-8 head's scores at a far-away cell; without it, that cell's scores cannot move
    (their receptive field does not reach the change)."""
    torch.manual_seed(0)
    image = torch.rand(1, 3, 128, 128)
    changed = image.clone()
    changed[:, :, 64:, 64:] = 0.0  # the bottom-right quarter
    n8 = 128 // 8
    for neck, moves in (("none", False), ("fpn", True)):
        det = AVOTDetector(width=4, neck=neck).eval()
        with torch.no_grad():
            a, b = det(image)["scores"], det(changed)["scores"]
        per_cell = det.per_cell
        cell = 0  # the top-left cell of the stride-8 map: its own receptive field (39 px) ends ~24 px in
        first = slice(cell * per_cell, (cell + 1) * per_cell)
        assert bool((a[0, first] - b[0, first]).abs().max() > 0) is moves, neck  # exactly 0 without
        assert len(det.anchors) == n8 * n8 * per_cell + (128 // 16) ** 2 * per_cell + (128 // 32) ** 2 * per_cell


def test_training_reduces_the_loss_and_weights_load(weights):
    rows = (weights.parent / "log.csv").read_text().splitlines()[1:]
    losses = [float(r.split(",")[1]) for r in rows]
    assert losses[-1] < losses[0]
    det = load_detector(weights)
    assert det.width == 8 and not det.training


def test_bad_weights(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(MovError, match="not a readable detector weights"):
        load_detector(bad)
    torch.save({"kind": "something else"}, tmp_path / "other.pt")
    with pytest.raises(MovError, match="not mov3d detector"):
        load_detector(tmp_path / "other.pt")


@pytest.mark.parametrize("tracker", ["avot", "fused", "opencv", "gt"])
def test_trackers_run_on_a_generated_video(scenes, weights, tracker):
    video = scenes / "scene_000000" / "video.mp4"  # a training video of the detector
    assert json.loads((scenes / "manifest.json").read_text())["splits"]["scene_000000"] == "train"
    tracks = track_video(video, tracker, weights=weights, score_threshold=0.3)
    meta = json.loads((video.parent / "meta.json").read_text())
    assert tracks.n_frames == meta["n_frames"] and tracks.size == (96, 96)
    assert tracks.tracks, f"{tracker} found no track"
    for t in tracks.tracks:
        assert t.frames == sorted(t.frames) and all(0 <= f < tracks.n_frames for f in t.frames)
        b = np.asarray(t.boxes)
        assert np.all(b[:, 2] >= b[:, 0]) and np.all(b[:, 0] >= -1) and np.all(b[:, 2] <= 97)
    if tracker == "gt":
        assert len(tracks.tracks) == len(meta["objects"])
        for t, obj in zip(tracks.tracks, meta["objects"], strict=True):  # the annotated boxes, unchanged
            assert np.array_equal(np.asarray(t.boxes), np.asarray(obj["boxes"], float)[t.frames])
    # every object of the scene that is ever in view is found: some track covers it (IoU > 0.5)
    seen = [obj for obj in meta["objects"] if any(b[2] > b[0] and b[3] > b[1] for b in obj["boxes"])]
    assert seen
    for obj in seen:
        truth = np.asarray(obj["boxes"], float)
        best = max(float(iou_matrix(np.asarray(t.boxes)[i:i + 1], truth[f:f + 1])[0, 0])
                   for t in tracks.tracks for i, f in enumerate(t.frames))
        assert best > 0.5, f"{tracker}: {obj['name']} was never tracked (best IoU {best:.2f})"


def test_tracks_found_on_every_other_frame_come_back_on_every_frame():
    """_every_frame (the fused tracker's frame_step): kept frame j is video frame j·step; the frames
    between two kept ones are interpolated, a longer gap (a missed kept frame) stays a gap, and a track
    alive on the last kept frame holds its box to the end of the video."""
    from mov3d.tracking.trackers import _every_frame
    from mov3d.tracking.tracks import Track

    alive, ended = Track(1), Track(2)
    for j in (0, 1, 2, 4):  # kept frames 0, 2, 4, 8; kept frame 3 (video frame 6) missed
        alive.add(j, [10.0 * j, 0.0, 10.0 * j + 4, 4.0], 0.9 - 0.1 * j)
    for j in (1, 2):
        ended.add(j, [0.0, 0.0, 2.0 * j, 2.0 * j], 0.8)
    alive, ended = _every_frame([alive, ended], 2, 10)  # kept frames 0..4 of a 10-frame video
    assert alive.frames == [0, 1, 2, 3, 4, 8, 9] and ended.frames == [2, 3, 4]
    assert alive.boxes[1] == [5.0, 0.0, 9.0, 4.0] and alive.boxes[3] == [15.0, 0.0, 19.0, 4.0]
    assert alive.boxes[-1] == alive.boxes[-2] == [40.0, 0.0, 44.0, 4.0]  # held to the end
    assert alive.scores[1] == pytest.approx(0.8)  # the lower of its neighbours'
    assert ended.boxes[1] == [0.0, 0.0, 3.0, 3.0]
    same = Track(3)
    same.add(0, [0, 0, 1, 1])
    assert _every_frame([same], 1, 5)[0].frames == [0]  # step 1: unchanged


def test_frame_step_option(scenes, weights, tmp_path, capsys, monkeypatch):
    """--frame-step reaches the fused tracker (a 15-frame clip at step 2: 8 frames detected), whose
    background model then warms up over the same span of video time (⌈3 / step⌉ kept frames); the option
    is refused where it does not apply, before anything is written."""
    import mov3d.tracking.motion as motion
    from mov3d.cli import main
    from mov3d.tracking.trackers import fused_options

    made = []

    class Recording(motion.MotionProposer):
        def __init__(self, **kwargs):
            made.append(kwargs.get("warmup", motion.MotionProposer.WARMUP))
            super().__init__(**kwargs)

    monkeypatch.setattr(motion, "MotionProposer", Recording)
    video = scenes / "scene_000000" / "video.mp4"
    for step in (1, 2, 3, 4):
        track_video(video, "fused", weights=weights, fused_options=fused_options("fused", step) or {})
    assert made == [3, 2, 1, 1]
    monkeypatch.undo()

    assert fused_options("fused", 1) is None and fused_options("fused", 3) == {"frame_step": 3}
    for tracker, step in (("avot", 2), ("fused", 0), ("fused", 11), ("fused", 1.5), ("fused", True)):
        with pytest.raises(ParameterError):
            fused_options(tracker, step)
    assert main(["track", str(video), "--out", str(tmp_path / "t"), "--weights", str(weights), "--quiet",
                 "--frame-step", "2"]) == 0
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert summary["frames"] == 15 and all(t["first"] % 2 == 0 for t in summary["tracks"])
    assert main(["track", str(video), "--out", str(tmp_path / "a"), "--tracker", "avot", "--frame-step", "2",
                 "--quiet"]) == 2
    assert "fused tracker only" in capsys.readouterr().err and not (tmp_path / "a").exists()
    for bad in ({"still_diff": -1.0}, {"still_run": -1}, {"still_run": 1.5}):
        with pytest.raises(ParameterError, match="still_"):
            track_video(video, "fused", weights=weights, fused_options=bad)


class _Frames:
    """A reader of frames made in memory (what probe_frame_step reads)."""

    def __init__(self, frames):
        self._frames = frames

    def frames(self):
        yield from ((i / 30, f) for i, f in enumerate(self._frames))


def _texture(h=96, w=160, seed=0):
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.resize(rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8), (w, h),
                      interpolation=cv2.INTER_NEAREST)


def test_auto_frame_step_is_two_for_a_still_camera_and_one_for_a_panning_one():
    """A textured still background with a small square sliding over it: the camera is still (step 2);
    the same texture shifted 4 px a frame (a pan): step 1. Only the first PROBE_FRAMES frames are read."""
    from mov3d.tracking.trackers import AUTO_STILL_STEP, PROBE_FRAMES, probe_frame_step

    still = []
    for i in range(40):
        f = _texture().copy()
        f[30:50, 10 + 3 * i:30 + 3 * i] = 255
        still.append(f)
    step, why = probe_frame_step(_Frames(still))
    assert step == AUTO_STILL_STEP == 2 and "still" in why
    big = _texture(96, 400)
    pan = [np.ascontiguousarray(big[:, 4 * i:4 * i + 160]) for i in range(PROBE_FRAMES)]
    pan.append(None)  # never read: a probe that read past its frames would fail here
    step, why = probe_frame_step(_Frames(pan))
    assert step == 1 and "moves" in why


def test_auto_frame_step_reaches_the_fused_tracker(scenes, weights, tmp_path):
    """``--frame-step auto`` on a generated (still-camera) scene: the note says which step was taken, the
    tracks are those of an explicit step 2 and start on kept frames; a misspelt value is refused by the
    command line. (Whether the test's briefly trained detector finds this scene's objects depends on the
    machine's arithmetic; that auto is step 2 here does not.)"""
    from mov3d.cli import main
    from mov3d.tracking.trackers import fused_options, parse_frame_step

    video = scenes / "scene_000000" / "video.mp4"
    tracks = track_video(video, "fused", weights=weights, fused_options=fused_options("fused", "auto"))
    assert any(n.startswith("frame step 2 (auto") for n in tracks.notes)
    two = track_video(video, "fused", weights=weights, fused_options=fused_options("fused", 2))
    assert [(t.frames, t.boxes) for t in tracks.tracks] == [(t.frames, t.boxes) for t in two.tracks]
    assert all(t.frames[0] % 2 == 0 for t in tracks.tracks)
    assert parse_frame_step("auto") == "auto" and parse_frame_step("3") == 3
    with pytest.raises(ParameterError):
        parse_frame_step("two")
    with pytest.raises(SystemExit):
        main(["track", str(video), "--out", str(tmp_path / "x"), "--frame-step", "two"])
    assert not (tmp_path / "x").exists()


def test_track_cli_writes_everything(scenes, weights, tmp_path):
    from mov3d.cli import main

    video = sorted(scenes.glob("scene_*/video.mp4"))[0]
    assert main(["track", str(video), "--out", str(tmp_path / "t"), "--weights", str(weights), "--quiet"]) == 0
    for name in ("tracks.txt", "tracks.json", "tracks.png", "summary.json"):
        assert (tmp_path / "t" / name).is_file()
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert "vs_ground_truth" in summary and "onsets" in summary


def test_bad_videos(tmp_path, scenes, weights):
    not_video = tmp_path / "notes.mp4"
    not_video.write_text("hello")
    with pytest.raises(MovError):
        track_video(not_video, "avot", weights=weights)
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(MovError):
        track_video(empty, "avot", weights=weights)
    good = sorted(scenes.glob("scene_*/video.mp4"))[0].read_bytes()
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(good[: len(good) // 2])
    with pytest.raises(MovError, match="not a readable video"):  # the moov atom is at the end: cut off
        track_video(truncated, "avot", weights=weights)
    with pytest.raises(MovError, match="gt needs a generated sample"):
        track_video(not_video, "gt")


def test_silent_and_large_video(tmp_path, weights):
    frames = np.zeros((4, 2160, 3840, 3), np.uint8)
    frames[:, 800:1400, 1500:2300] = 200
    write_video(tmp_path / "4k.mp4", frames, fps=30)
    tracks = track_video(tmp_path / "4k.mp4", "avot", weights=weights, max_side=512)
    assert tracks.size == (512, 288) and tracks.n_frames == 4
    assert any("no audio" in n for n in tracks.notes)


def test_track_inputs_crop_every_tracked_frame(scenes):
    from mov3d.acoustics.wav import read_wav
    from mov3d.datasets.inputs import InputSpec, crop_input
    from mov3d.datasets.preprocess import decode_frames
    from mov3d.tracking.inputs import track_inputs

    video = sorted(scenes.glob("scene_*/video.mp4"))[0]
    tracks = track_video(video, "gt")
    y, sr = read_wav(video.parent / "audio.wav")
    objects = track_inputs(video, tracks, mix=(y, sr))
    frames = decode_frames(video)
    for obj, t in zip(objects, tracks.tracks, strict=True):
        assert obj.audio_source == "mix" and obj.crops.shape == (len(t), 84, 84)
        assert obj.patches.shape == (len(t), 64, 25) and np.allclose(obj.times, np.asarray(tracks.times)[t.frames])
        f = t.frames[len(t) // 2]  # the same crop as the training preprocessing makes
        assert np.array_equal(obj.crops[len(t) // 2], crop_input(frames[f], t.box_at(f), InputSpec()))
    silent = track_inputs(video, tracks)
    assert all(o.audio_source == "none" and not o.patches.any() for o in silent)


@pytest.mark.parametrize("loudness_ref", ["clip", "frames"])
def test_tracks_hearing_the_mix_share_one_patch_computation(scenes, loudness_ref):
    """The tracks on the mix get their patches from one computation over the union of their frames;
    each track's rows are what frame_audio makes for its frames alone: a patch depends only on its
    frame's time and the signal's loudness reference (up to a step of the float16 grid, where the
    FFT's batching rounds a bin to the other side of a boundary)."""
    from mov3d.acoustics.wav import read_wav
    from mov3d.datasets.inputs import InputSpec, frame_audio
    from mov3d.tracking.inputs import track_inputs
    from mov3d.tracking.tracks import Track, TrackSet

    video = sorted(scenes.glob("scene_*/video.mp4"))[0]
    whole = track_video(video, "gt").tracks[0]
    y, sr = read_wav(video.parent / "audio.wav")
    early, late, odd = Track(1), Track(2), Track(3)  # overlapping frame sets, a sparse one, out of order
    for f in whole.frames:
        if f < 10:
            early.add(f, whole.box_at(f), 1.0)
        if f >= 5:
            late.add(f, whole.box_at(f), 1.0)
        if f % 3 == 1:
            odd.add(f, whole.box_at(f), 1.0)
    times = track_video(video, "gt").times
    tracks = TrackSet([late, odd, early], times, (96, 96), "test", [])
    spec = InputSpec(loudness_ref=loudness_ref)
    objects = track_inputs(video, tracks, spec=spec, mix=(y, sr))
    assert [o.track_id for o in objects] == [2, 3, 1]
    for obj, t in zip(objects, tracks.tracks, strict=True):
        alone = frame_audio((y, sr), np.asarray(times)[t.frames], spec, video_times_s=np.asarray(times))
        assert obj.patches.shape == alone.shape == (len(t), 64, 25) and alone.max() > 0.5
        assert np.allclose(obj.patches, alone, rtol=0, atol=2 ** -10) and np.mean(obj.patches == alone) > 0.999


def test_detector_training_resumes_to_the_same_weights(scenes, tmp_path, monkeypatch):
    import mov3d.tracking.detector_training as dt

    config = DetectorConfig(data=str(scenes), width=4, epochs=3, batch_size=8, frame_step=3)
    train_detector(config, tmp_path / "straight", progress=False)
    epoch_fn = dt._detector_epoch

    def killed_in_the_third_epoch(*args):
        if args[-2] == 2:
            raise KeyboardInterrupt("killed")
        return epoch_fn(*args)

    monkeypatch.setattr(dt, "_detector_epoch", killed_in_the_third_epoch)
    with pytest.raises(KeyboardInterrupt):
        train_detector(config, tmp_path / "resumed", progress=False)
    assert not (tmp_path / "resumed" / "detector.pt").exists()
    monkeypatch.setattr(dt, "_detector_epoch", epoch_fn)
    train_detector(config, tmp_path / "resumed", progress=False)
    a = torch.load(tmp_path / "straight" / "detector.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "resumed" / "detector.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a), "the resumed detector differs from the uninterrupted one"
    assert (tmp_path / "resumed" / "log.csv").read_text() == (tmp_path / "straight" / "log.csv").read_text()
    assert "git_commit" in json.loads((tmp_path / "resumed" / "env.json").read_text())
    with pytest.raises(MovError, match="another config"):
        train_detector(DetectorConfig(data=str(scenes), width=4, epochs=4, batch_size=8, frame_step=3),
                       tmp_path / "resumed", progress=False)


@pytest.mark.parametrize("seed", range(6))
def test_zoom_and_colour_moves_boxes_with_their_pixels(seed):
    from mov3d.tracking.data import zoom_and_colour

    rng = np.random.default_rng(seed)
    size = 96
    img = rng.integers(0, 60, (size, size, 3)).astype(np.uint8)  # dark texture
    boxes = np.array([[20.0, 30.0, 44.0, 50.0], [60.0, 10.0, 80.0, 40.0]], np.float32)
    for b in boxes.astype(int):
        img[b[1]:b[3], b[0]:b[2]] = 255  # bright objects, their boxes exactly
    out, moved = zoom_and_colour(img, boxes, np.random.default_rng([seed, 1]), p_zoom=1.0)
    assert out.shape == img.shape and out.dtype == np.uint8 and moved.shape[1] == 4
    bright = out.max(2) > 150  # after colour jitter the objects stay far brighter than the texture
    labels = np.zeros_like(bright, int)
    for k, b in enumerate(moved):
        x0, y0, x1, y1 = b
        assert 0 <= x0 < x1 <= size and 0 <= y0 < y1 <= size
        # interior pixels of each box are bright, pixels two beyond it (away from other boxes) are not
        inner = bright[int(np.ceil(y0)) + 1:int(y1) - 1, int(np.ceil(x0)) + 1:int(x1) - 1]
        assert inner.size and inner.mean() > 0.95
        labels[max(int(y0) - 1, 0):int(np.ceil(y1)) + 1, max(int(x0) - 1, 0):int(np.ceil(x1)) + 1] = k + 1
    # every bright pixel lies in (or on the border of) a kept box, or belongs to a dropped, cut-off object
    stray = bright & (labels == 0)
    if len(moved) == len(boxes):
        assert stray.sum() == 0


def test_zoom_out_and_in_change_object_size():
    from mov3d.tracking.data import zoom_and_colour

    img = np.zeros((64, 64, 3), np.uint8)
    box = np.array([[16.0, 16.0, 48.0, 48.0]], np.float32)
    _, small = zoom_and_colour(img, box, np.random.default_rng(0), zoom=(0.5, 0.5), p_zoom=1.0)
    assert np.allclose(small[0, 2] - small[0, 0], 16.0, atol=1e-4)
    _, big = zoom_and_colour(img, box, np.random.default_rng(0), zoom=(2.0, 2.0), p_zoom=1.0)
    w = big[:, 2] - big[:, 0]  # the 64 px box is cut by the 64 px frame: kept only if half of it shows
    assert len(big) == 0 or (w <= 64 + 1e-4).all()
    _, none = zoom_and_colour(img, box, np.random.default_rng(0), p_zoom=0.0)
    assert np.array_equal(none, box)


def test_small_augment_shrinks_more_frames_further_than_strong():
    from mov3d.tracking.data import ZOOMS, zoom_and_colour

    img = np.zeros((96, 96, 3), np.uint8)
    box = np.array([[40.0, 40.0, 56.0, 56.0]], np.float32)  # 16 px in the middle: no zoom in to 1.5x cuts it
    shares = {}
    for name, (zoom, p_zoom) in ZOOMS.items():
        rng = np.random.default_rng(5)
        widths = [zoom_and_colour(img, box, rng, zoom=zoom, p_zoom=p_zoom)[1] for _ in range(400)]
        ratio = np.array([(b[0, 2] - b[0, 0]) / 16 for b in widths])
        assert ratio.min() >= zoom[0] - 1e-4 and ratio.max() <= zoom[1] + 1e-4
        shares[name] = float((ratio < 0.999).mean())
        # the share shrunk: p_zoom times the log-uniform zoom's mass below 1 (400 draws: ± 0.08 covers 3 sd)
        expected = p_zoom * -np.log(zoom[0]) / np.log(zoom[1] / zoom[0])
        assert abs(shares[name] - expected) < 0.08, (name, shares[name], expected)
    assert shares["small"] > shares["strong"] + 0.2


def test_detector_fine_tunes_from_weights(scenes, weights, tmp_path):
    import mov3d.tracking.detector_training as dt
    from mov3d.tracking.detector import AVOTDetector

    model = AVOTDetector(width=8)
    dt._initialise(model, weights)
    start = load_detector(weights).state_dict()
    assert all(torch.equal(model.state_dict()[k], start[k]) for k in start)
    with pytest.raises(MovError, match="same --width"):
        dt._initialise(AVOTDetector(width=4), weights)
    # one epoch at a small rate from trained weights keeps their F1 on the training frames; from scratch it is 0
    from mov3d.tracking.data import DetectionDataset

    frames = DetectionDataset(scenes, "train")
    f1 = {}
    for name, init in (("tuned", str(weights)), ("scratch", "")):
        train_detector(DetectorConfig(data=str(scenes), width=8, epochs=1, batch_size=4, lr=1e-4, init=init,
                                      augment="strong"), tmp_path / name, progress=False)
        f1[name] = dt.detection_f1(load_detector(tmp_path / name / "detector.pt"), frames)["f1"]
    trained = dt.detection_f1(load_detector(weights), frames)["f1"]
    assert trained > 0.5 and f1["tuned"] > 0.8 * trained and f1["scratch"] < 0.2 * trained, (trained, f1)
    with pytest.raises(ParameterError, match="augment"):
        DetectorConfig(data=str(scenes), augment="heavy").validate()
    with pytest.raises(ParameterError, match="init"):
        DetectorConfig(data=str(scenes), init=str(tmp_path / "missing.pt")).validate()
