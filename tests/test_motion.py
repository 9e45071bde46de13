"""The motion cue: background subtraction finds what moves on a textured still background, nothing on
the background alone, and says when the camera itself moves."""

import numpy as np
import pytest

from mov3d.scenes.video import write_video
from mov3d.tracking.boxes import iou_matrix
from mov3d.tracking.motion import MotionProposer, camera_moves
from mov3d.tracking.trackers import track_video


def _background(h=96, w=128):
    import skimage.data

    brick = skimage.data.brick()[:h, :w].astype(np.uint8)  # a textured still background
    return np.stack([brick, brick // 2 + 60, 255 - brick], axis=-1)


def _square_video(n=40, step=2, rng=None):
    """A textured square crossing the picture (a uniform one shows motion only at its edges)."""
    frames, boxes = [], []
    pattern = np.random.default_rng(7).integers(0, 256, (20, 20, 3)).astype(np.uint8)
    for i in range(n):
        frame = _background().copy()
        x0, y0 = 10 + step * i, 30
        frame[y0:y0 + 20, x0:x0 + 20] = pattern
        if rng is not None:  # sensor noise, as a camera has
            frame = np.clip(frame + rng.normal(0, 2, frame.shape), 0, 255).astype(np.uint8)
        frames.append(frame)
        boxes.append([x0, y0, x0 + 20, y0 + 20])
    return np.stack(frames), np.asarray(boxes, float)


@pytest.mark.parametrize("zoom", [1, 3])
def test_a_moving_square_is_proposed_and_the_background_is_not(rng, zoom):
    """At 96×128 the subtraction runs at full size; at 288×384 (zoom 3) on a frame scaled down 2×
    (``work_side`` 128): the boxes must come back in the frame's own pixels either way."""
    frames, truth = _square_video(rng=rng)
    frames = frames.repeat(zoom, axis=1).repeat(zoom, axis=2)
    truth = truth * zoom
    propose = MotionProposer()
    hits = 0
    for frame, box in zip(frames, truth, strict=True):
        boxes = propose(frame)
        if len(boxes) and iou_matrix(boxes, box[None]).max() > 0.5:
            hits += 1
        assert np.all(boxes[:, 2:] <= [frame.shape[1], frame.shape[0]])
    assert hits >= len(frames) - 6  # all but the warm-up frames
    still = MotionProposer()
    background = _background().repeat(zoom, axis=0).repeat(zoom, axis=1)
    proposals = [still(np.clip(background + rng.normal(0, 2, background.shape), 0, 255).astype(np.uint8))
                 for _ in range(40)]
    assert sum(len(p) for p in proposals) == 0
    assert not camera_moves(still.foreground_fraction)


def test_work_side_must_be_a_size():
    from mov3d.errors import ParameterError

    with pytest.raises(ParameterError, match="work_side"):
        MotionProposer(work_side=-1)


@pytest.mark.parametrize("kind", ["square", "still", "pan"])
def test_motion_tracker_on_videos(tmp_path, rng, kind):
    if kind == "square":
        frames, truth = _square_video(rng=rng)
    elif kind == "still":
        frames = np.stack([_background()] * 40)
    else:  # the camera pans over a wider picture
        import skimage.data

        wide = skimage.data.astronaut()
        frames = np.stack([wide[100:196, 4 * i:4 * i + 128] for i in range(40)])
    write_video(tmp_path / "v.mp4", np.ascontiguousarray(frames), fps=20)
    tracks = track_video(tmp_path / "v.mp4", "motion")
    assert tracks.tracker == "motion" and tracks.n_frames == 40
    if kind == "square":
        assert len(tracks.tracks) == 1
        t = tracks.tracks[0]
        ious = [iou_matrix(np.asarray([b]), truth[f][None])[0, 0] for f, b in zip(t.frames, t.boxes, strict=True)]
        centres = np.asarray(t.boxes).reshape(-1, 2, 2).mean(1) - truth[t.frames].reshape(-1, 2, 2).mean(1)
        # H.264 blurs the moving block's edges, so the blob is a few pixels larger than the square
        assert len(t) >= 30 and np.median(ious) > 0.55 and np.median(np.linalg.norm(centres, axis=1)) < 3
    elif kind == "still":
        assert tracks.tracks == []  # nothing moves, nothing is tracked
    else:
        assert any("moving camera" in n for n in tracks.notes)


class _StubDetector:
    """Detects the moving square where it truly is, plus a confident still box (a distractor, a floor
    pattern) in every frame: what a detector trained on other floors does."""

    input_size = 64
    use_audio = False

    def __init__(self, truth):
        self.truth, self.frame = truth, 0

    def detect(self, inputs, patches, size, *, score_threshold=0.5):
        out = []
        for _ in range(len(inputs)):
            box = self.truth[min(self.frame, len(self.truth) - 1)]
            out.append((np.array([box, [90.0, 60.0, 120.0, 90.0]]), np.array([0.9, 0.95])))
            self.frame += 1
        return out


def test_fused_tracker_needs_motion_to_start_and_keeps_objects_at_rest(tmp_path, rng):
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.trackers import _fused

    frames, truth = _square_video(n=40, rng=rng)
    frames[25:] = frames[24]  # the square comes to rest at frame 24 and stays
    truth[25:] = truth[24]
    write_video(tmp_path / "v.mp4", np.ascontiguousarray(frames), fps=20)
    notes = []
    tracks = _fused(VideoReader(tmp_path / "v.mp4"), _StubDetector(truth), None, 0.5, False, notes, {})
    assert len(tracks.tracks) == 1, [t.boxes[0] for t in tracks.tracks]  # the still box never starts a track
    t = tracks.tracks[0]
    assert t.frames[-1] == 39 and len(t) >= 30  # still tracked after it stopped moving
    assert iou_matrix(np.asarray(t.boxes[-1:]), truth[-1:])[0, 0] > 0.9
