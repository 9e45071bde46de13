"""The trackers behind one interface: ``track_video(video, tracker=...) -> TrackSet``.

- ``gt``: the boxes of a generated sample's ``meta.json`` (what the paper trained with).
- ``avot``: the AVOT-style detector (:mod:`mov3d.tracking.detector`) on every frame, with the mix's
  log-mel patch at the frame's time, associated into tracks by :class:`~mov3d.tracking.associate.Associator`.
  ``avot-noaudio``: the same with a detector trained without audio.
- ``opencv``: OpenCV's CSRT correlation-filter tracker, one per object, started from the first
  frame with detections (the paper's comparison point); a lost object is not re-acquired.
- ``motion``: background subtraction alone (:mod:`mov3d.tracking.motion`), no learned part: the
  baseline a learned tracker must beat on footage it was not trained on (still cameras only).
- ``fused`` (the default): avot's tracks, but a track is born only from a detection avot would start
  that background subtraction sees moving, so a still distractor, a floor pattern or a still video
  make no track (:func:`_fused`).

Frames are streamed (a long or 4K video costs a few frames of memory; frames are downscaled to at
most ``max_side`` pixels and boxes refer to the downscaled frames).
"""

from __future__ import annotations

import contextlib
import functools
import os
from importlib import resources
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError, UnknownNameError
from mov3d.tracking.tracks import TrackSet, from_meta

TRACKERS = ("avot", "avot-noaudio", "opencv", "gt", "motion", "fused")
AVOT_BIRTH = 0.6  # the Associator's default birth score, which avot uses
# the best measured (benchmarks/tracking.py; MODEL_CARD.md), with the shipped detector: MOTA 0.736 vs avot's 0.682
# on random-look scenes, 0.722 vs 0.592 on scenes unlike the training ones (held-out floors, moving cameras)
DEFAULT_TRACKER = "fused"
# A frame whose picture is the last detected frame's within STILL_DIFF grey levels over every STILL_BLOCK²
# square takes its detections (_detected): half the frames of still-camera scenes (objects at rest)
STILL_DIFF = 2.0
STILL_BLOCK = 16
STILL_RUN = 3  # ... at most this many frames in a row: then the detector runs again
CHUNK = 32  # frames per detector batch: 16 -> 32 ran the fused tracker at 4.6-4.9x -> 5.0x real time (two cores)


def default_weights(use_audio: bool = True) -> Path:
    """The detector weights shipped with the package."""
    name = "detector.pt" if use_audio else "detector-noaudio.pt"
    return Path(str(resources.files("mov3d") / "weights" / name))


def find_meta(video: Path) -> dict | None:
    """The ``meta.json`` beside a generated sample's video, if there is one that reads (checked by
    :func:`~mov3d.datasets.torch_data.read_meta`)."""
    from mov3d.datasets.torch_data import read_meta

    if not (Path(video).parent / "meta.json").is_file():
        return None
    try:
        return read_meta(Path(video).parent)
    except MovError:
        return None


def track_video(video: str | os.PathLike, tracker: str = DEFAULT_TRACKER, *, weights: str | os.PathLike | None = None,
                use_audio: bool = True, max_side: int = 1024, score_threshold: float = 0.5,
                progress: bool = False, associator_options: dict | None = None,
                audio: np.ndarray | None = None, fused_options: dict | None = None) -> TrackSet:
    """Find and follow the objects of ``video``. See the module docstring for the trackers.

    ``fused_options``: keyword arguments of the fused tracker's rules other than the defaults (e.g.
    ``onset_blobs=True``; see :func:`_fused`).

    ``audio``: the soundtrack as mono float at 44.1 kHz when the caller has already decoded it
    (None: read it from the video).

    While it runs, BLAS and OpenCV use one thread each (set back after): the detector already keeps
    the cores busy in its own thread beside the rest, and their extra threads only contended with it
    (on two cores: 3.5x against 4.8x real time)."""
    with _one_thread_beside_torch():
        return _track_video(video, tracker, weights=weights, use_audio=use_audio, max_side=max_side,
                            score_threshold=score_threshold, progress=progress,
                            associator_options=associator_options, audio=audio, fused_options=fused_options)


# frame_step="auto": the first PROBE_FRAMES frames decide (0.5 s at 30 fps); a still camera gets AUTO_STILL_STEP
PROBE_FRAMES = 15
AUTO_STILL_STEP = 2


def _check_frame_step(frame_step) -> None:
    if frame_step == "auto":
        return
    if isinstance(frame_step, bool) or not isinstance(frame_step, int) or not 1 <= frame_step <= 10:
        raise ParameterError(f"frame_step must be an integer in 1-10 or 'auto', got {frame_step!r}")


def parse_frame_step(text: str) -> int | str:
    """``--frame-step``'s value: ``auto`` or a whole number (checked by the tracker)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise ParameterError(f"--frame-step takes a whole number in 1-10 or 'auto', got {text!r}") from None


def probe_frame_step(reader, frames: int = PROBE_FRAMES) -> tuple[int, str]:
    """The frame step ``auto`` picks, and why: background subtraction on the video's first ``frames``
    frames; a camera that moves there (:func:`~mov3d.tracking.motion.camera_moves`) gets step 1 (with a
    moving camera, interpolating between kept frames misses where it turns: MODEL_CARD.md), a still one
    ``AUTO_STILL_STEP``. Costs the decoding and subtraction of those frames (~1/6 of a 3 s video's)."""
    from mov3d.tracking.motion import MotionProposer, camera_moves

    propose = MotionProposer()
    for i, (_, rgb) in enumerate(reader.frames()):
        propose(rgb)
        if i + 1 >= frames:
            break
    if camera_moves(propose.foreground_fraction):
        return 1, "frame step 1 (auto: the camera moves in the first frames)"
    return AUTO_STILL_STEP, f"frame step {AUTO_STILL_STEP} (auto: the camera is still in the first frames)"


def fused_options(tracker: str, frame_step: int | str = 1) -> dict | None:
    """The ``fused_options`` of :func:`track_video` for a ``frame_step`` (``mov3d track`` and
    ``reconstruct``'s ``--frame-step``; an integer or ``"auto"``): None for the default, an error for a
    tracker it does not apply to."""
    _check_frame_step(frame_step)
    if frame_step == 1:
        return None
    if tracker != "fused":
        raise ParameterError(f"a frame step applies to the fused tracker only, not {tracker!r}")
    return {"frame_step": frame_step}


@contextlib.contextmanager
def _one_thread_beside_torch():
    import cv2
    from threadpoolctl import threadpool_limits

    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        cv2.setNumThreads(cv_threads)


def _track_video(video, tracker, *, weights, use_audio, max_side, score_threshold, progress, associator_options,
                 audio, fused_options) -> TrackSet:
    from mov3d.scenes.video import VideoReader

    if tracker not in TRACKERS:
        raise UnknownNameError(f"unknown tracker {tracker!r}; known: {', '.join(TRACKERS)}")
    video = Path(video)
    if tracker == "gt":
        meta = find_meta(video)
        if meta is None:
            raise MovError(f"--tracker gt needs a generated sample (meta.json beside {video.name}); "
                           "use --tracker avot or opencv for other videos")
        return from_meta(meta)
    reader = VideoReader(video, max_side=max_side)
    notes = []
    if tracker == "motion":
        return _motion(reader, progress, notes, associator_options or {})
    if not use_audio or tracker == "avot-noaudio":
        audio = None
    elif audio is None:
        audio = reader.audio(44100)
    if use_audio and reader.has_audio is False:
        notes.append("the video has no audio track: visual-only tracking")
    if tracker == "avot-noaudio":
        use_audio = False

    detector = _inference_detector(weights or default_weights(use_audio and tracker != "avot-noaudio"))
    if tracker == "opencv":
        return _opencv(reader, detector, audio, score_threshold, progress, notes)
    if tracker == "fused":
        return _fused(reader, detector, audio, score_threshold, progress, notes, associator_options or {},
                      **(fused_options or {}))
    return _avot(reader, detector, audio, score_threshold, progress, notes, associator_options or {})


DETECTOR_THREADS = 2  # ONNX Runtime threads of the detector (it runs in its own thread beside the rest)


def _inference_detector(path):
    """The detector of weights file ``path``, batch norms folded (:meth:`AVOTDetector.fused`), loaded
    once per process and file version (path, size, modification time): a video after the first
    skips ~0.06 s of loading and copying."""
    path = Path(path)
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    except OSError:  # load_detector says what is wrong
        key = None
    return _cached_detector(key, str(path)) if key else _load_fused(str(path))


def _load_fused(path: str):
    """The ONNX copy of ``path`` when one runs (:func:`mov3d.runtime.onnx_copy`: no torch import),
    else the torch detector with its batch norms folded."""
    from mov3d.runtime import onnx_copy

    copy = onnx_copy(path, threads=DETECTOR_THREADS)
    if copy is not None:
        from mov3d.tracking.detections import OnnxDetector

        return OnnxDetector(copy)
    from mov3d.tracking.detector_training import load_detector

    return load_detector(path).fused()


@functools.lru_cache(maxsize=4)
def _cached_detector(key, path: str):
    return _load_fused(path)


class ChunkPatches:
    """The mix's log-mel patches (64, 25) at a chunk's frame times, made only for the frames asked for:
    ``patches[selection]`` (a boolean mask or indices over the chunk's frames) gives the same rows as
    making every frame's and selecting them, since a frame's patch depends only on its time and the
    clip's loudness reference (:mod:`mov3d.tracking.audio`). The detector is skipped on frames whose
    picture has not changed (:func:`_detected`), and so are their patches."""

    def __init__(self, audio: np.ndarray | None, times, ref: float):
        self.audio, self.times, self.ref = audio, np.asarray(times, np.float64), ref

    def __len__(self) -> int:
        return len(self.times)

    def __getitem__(self, selection) -> np.ndarray:
        from mov3d.tracking.audio import patches_at

        return patches_at(self.audio, 44100, np.atleast_1d(self.times[selection]), self.ref)


def _frames_with_audio(reader, audio, size: int, progress: bool, step: int = 1, all_times: list | None = None):
    """Yield chunks ``(times, rgbs, inputs (n, S, S, 3), patches)`` of every ``step``-th frame (0, step,
    2 step...), ``patches`` a :class:`ChunkPatches` (``patches[:]``: all n, (n, 64, 25)); ``all_times``
    gathers the time of every frame, kept or not."""
    from tqdm import tqdm

    from mov3d.tracking.audio import clip_reference
    from mov3d.tracking.detections import prepare_frame

    ref = clip_reference(audio, 44100) if audio is not None else 1.0
    times, rgbs = [], []
    bar = tqdm(desc="tracking", unit="frame", disable=not progress)

    def flush():
        inputs = np.stack([prepare_frame(f, size) for f in rgbs])
        bar.update(len(rgbs) * step)
        return list(times), list(rgbs), inputs, ChunkPatches(audio, times, ref)

    for i, (t, rgb) in enumerate(reader.frames()):
        if all_times is not None:
            all_times.append(t)
        if i % step:
            continue
        times.append(t)
        rgbs.append(rgb)
        if len(rgbs) == CHUNK:
            yield flush()
            times, rgbs = [], []
    if rgbs:
        yield flush()
    bar.close()


def changed_frames(inputs: np.ndarray, reference: np.ndarray | None, threshold: float,
                   block: int = STILL_BLOCK, max_run: int = 0,
                   run: int = 0) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Which of the frames ``inputs`` (n, S, S, 3) uint8, in order, show a picture other than the reference
    frame's: one whose mean absolute difference from it, over any ``block``² square (and the three
    channels), exceeds ``threshold`` grey levels. A changed frame becomes the reference for the frames after
    it; the first frame of a video (``reference`` None) is changed, and so is a frame after ``max_run``
    unchanged ones in a row (0: no limit; ``run``: those before ``inputs``). Returns ``(changed (n,) bool,
    the reference after the last frame, the unchanged frames in a row at the end)``. Block means, not
    single pixels: sensor noise and coding noise average out over a block, a moving object of a few pixels
    does not."""
    changed = np.zeros(len(inputs), bool)
    ref16 = None if reference is None else reference.astype(np.int16)  # converted once, not once a frame
    for i, frame in enumerate(inputs):
        frame16 = frame.astype(np.int16)
        if ref16 is not None and not (max_run and run >= max_run):
            diff = np.abs(frame16 - ref16).mean(axis=2)
            n, m = diff.shape[0] // block, diff.shape[1] // block
            if n and m and diff[:n * block, :m * block].reshape(n, block, m, block).mean(axis=(1, 3)).max() \
                    <= threshold:
                run += 1
                continue
        changed[i], reference, ref16, run = True, frame, frame16, 0
    return changed, reference, run


def _detected(chunks, detector, audio, size, score_threshold: float, still_diff: float = STILL_DIFF,
              still_run: int = STILL_RUN):
    """``(times, rgbs, detections)`` per chunk of :func:`_frames_with_audio`, the detector running
    on the next chunk in a second thread while the caller works on this one (background
    subtraction, association) and the next frames decode: torch's convolutions release the GIL, so
    on two cores the detector's time and the rest overlap instead of adding up. The order and
    the detections are those of a plain loop, except that a frame whose picture has not changed since
    the last frame the detector ran on (:func:`changed_frames`, ``still_diff`` grey levels; 0: run it
    on every frame) takes that frame's detections: the detector would see the same picture (its audio
    input, the sound of that moment, is then the earlier frame's). It runs again after ``still_run``
    such frames in a row (0: not until the picture changes), so that a miss is not held for long."""
    from concurrent.futures import ThreadPoolExecutor

    def detect(inputs, patches, changed):  # the patches made here too, beside the caller's work
        return detector.detect(inputs, patches[changed] if audio is not None else None, size,
                               score_threshold=score_threshold)

    last = None  # the detections of the last frame the detector ran on

    def resolved(job, changed):
        nonlocal last
        ran = iter(job.result() if job is not None else [])
        out = []
        for c in changed:
            if c:
                last = next(ran)
            out.append(last)
        return out

    reference, run = None, 0
    with ThreadPoolExecutor(1, thread_name_prefix="mov3d-detect") as pool:
        pending = None
        for chunk in chunks:
            times, rgbs, inputs, patches = chunk
            if still_diff > 0:
                changed, reference, run = changed_frames(inputs, reference, still_diff, max_run=still_run, run=run)
            else:
                changed = np.ones(len(inputs), bool)
            job = pool.submit(detect, inputs[changed], patches, changed) if changed.any() else None
            if pending is not None:
                yield pending[0], pending[1], resolved(*pending[2:])
            pending = (times, rgbs, job, changed)
        if pending is not None:
            yield pending[0], pending[1], resolved(*pending[2:])


def _every_frame(tracks: list, step: int, n_frames: int) -> list:
    """Tracks found on every ``step``-th frame (track frame j = video frame j·step) back on every
    frame: boxes interpolated between consecutive kept frames, the last box held to the end of the
    video where the track is alive in the last kept frame; a longer gap stays a gap."""
    from mov3d.tracking.associate import fill_gaps

    if step == 1:
        return tracks
    last_kept = (n_frames - 1) // step
    for t in tracks:
        alive_at_end = t.frames[-1] == last_kept
        t.frames = [f * step for f in t.frames]
        fill_gaps(t, step - 1)
        if alive_at_end:
            for f in range(t.frames[-1] + 1, n_frames):
                t.frames.append(f)
                t.boxes.append(list(t.boxes[-1]))
                t.scores.append(t.scores[-1])
    return tracks


def _avot(reader, detector, audio, score_threshold, progress, notes, options) -> TrackSet:
    from mov3d.tracking.associate import Associator, appearance

    assoc = Associator(**options)
    all_times: list[float] = []
    size = tuple(reader.out_size)
    chunks = _frames_with_audio(reader, audio, detector.input_size, progress)
    for times, rgbs, dets in _detected(chunks, detector, audio, size, score_threshold):
        for t, rgb, (boxes, scores) in zip(times, rgbs, dets, strict=True):
            frame = len(all_times)
            all_times.append(t)
            assoc.update(frame, boxes, scores, [appearance(rgb, b) for b in boxes])
    name = "avot" if detector.use_audio else "avot-noaudio"
    return TrackSet(assoc.finish(), all_times, size, name, notes)


def _motion(reader, progress, notes, options) -> TrackSet:
    from tqdm import tqdm

    from mov3d.tracking.associate import Associator, appearance
    from mov3d.tracking.motion import MotionProposer, camera_moves

    propose = MotionProposer()
    # motion blobs have no score: every proposal may start a track
    assoc = Associator(**{"birth_score": 0.0, "min_hits": 3, **options})
    times: list[float] = []
    for t, rgb in tqdm(reader.frames(), desc="tracking", unit="frame", disable=not progress):
        boxes = propose(rgb)
        assoc.update(len(times), boxes, np.ones(len(boxes)), [appearance(rgb, b) for b in boxes])
        times.append(t)
    if camera_moves(propose.foreground_fraction):
        notes.append("most of the picture moves (a moving camera?): background subtraction cannot tell "
                     "objects from background; use --tracker avot")
    return TrackSet(assoc.finish(), times, tuple(reader.out_size), "motion", notes)


def _fused(reader, detector, audio, score_threshold, progress, notes, options, *, low_score: float = 0.5,
           onset_frames: int = 2, min_overlap: float = 0.05, require_sound: bool = False,
           min_frames: int = 5, max_foreground: float = 0.25,
           onset_blobs: bool = False, stitch: bool = True, frame_step: int = 1,
           birth_score: float = AVOT_BIRTH, still_diff: float = STILL_DIFF,
           still_run: int = STILL_RUN) -> TrackSet:
    """Detector, motion and sound together: avot's tracks, less those that never move. Every detection
    down to ``low_score`` may continue a live track (objects at rest stay tracked), but a track is
    born only from a detection avot would start (score >= ``birth_score``, avot's 0.6, and >= the score
    threshold; a ``birth_score`` below ``low_score`` lets a moving box that weak start a track, where a
    still one that weak is dropped) that is *moving*: it holds
    a background-subtraction blob (at least half of the blob inside it, covering ``min_overlap`` of
    its area). So fused never starts a track avot would not, and a still distractor, a floor pattern
    or a still video start none. With a moving camera background subtraction sees everything move:
    once :func:`~mov3d.tracking.motion.camera_moves` says so (checked from the fifth frame) births
    need score >= 0.7 alone. ``onset_blobs`` (off: on random-look scenes with a panning camera it
    started dozens of tracks on background blobs): also start a track from a blob no detection covers
    within ``onset_frames`` of an audio onset, unless more than ``max_foreground`` of the frame is
    foreground. Tracks shorter than ``min_frames`` are dropped. ``require_sound`` (with a
    soundtrack): keep only :func:`sounding_tracks`. ``stitch``: join the pieces of a track broken where the
    association lost its object for a moment (:func:`~mov3d.tracking.associate.stitch_tracks`), before
    short tracks are dropped. ``frame_step``: detect, subtract background and associate on every k-th
    frame only, then interpolate the tracks' boxes in between (:func:`_every_frame`); the associator's
    frame counts (``max_age``...) are then in kept frames, ``min_frames`` stays in video frames.
    ``"auto"``: 2 where the camera is still in the first frames, else 1 (:func:`probe_frame_step`).
    ``still_diff``, ``still_run``: a frame whose picture has not changed since the last one the detector ran
    on takes its detections, at most ``still_run`` in a row (:func:`_detected`; ``still_diff=0``: the
    detector runs on every kept frame)."""
    from mov3d.tracking.associate import Associator, appearance
    from mov3d.tracking.boxes import box_area, intersection_matrix, iou_matrix
    from mov3d.tracking.motion import MotionProposer, camera_moves
    from mov3d.tracking.onsets import detect_onsets

    _check_frame_step(frame_step)
    if not still_diff >= 0 or isinstance(still_run, bool) or not isinstance(still_run, int) or still_run < 0:
        raise ParameterError(f"still_diff must be grey levels >= 0 (0: off) and still_run a count of frames >= 0, "
                             f"got {still_diff!r}, {still_run!r}")
    if frame_step == "auto":
        frame_step, why = probe_frame_step(reader)
        notes.append(why)
    low_score = min(low_score, score_threshold)
    births_from = max(score_threshold, birth_score) if birth_score >= low_score else birth_score
    assoc = Associator(**{"birth_score": min(low_score, births_from), **options})
    # the background model's warm-up is a span of video time: at a frame step it is fewer kept frames (at
    # step 2 it had been 6 video frames before the first motion blob, so objects in view from the start were
    # born 3 frames late)
    propose = MotionProposer(warmup=-(-MotionProposer.WARMUP // frame_step))
    onsets = detect_onsets(audio, 44100) if audio is not None else np.zeros(0)
    all_times: list[float] = []
    size = tuple(reader.out_size)
    moving_camera = False
    frame = -1
    chunks = _frames_with_audio(reader, audio, detector.input_size, progress, frame_step, all_times)
    for times, rgbs, dets in _detected(chunks, detector, audio, size, min(low_score, births_from), still_diff,
                                       still_run):
        for t, rgb, (boxes, scores) in zip(times, rgbs, dets, strict=True):
            frame += 1
            blobs = propose(rgb)
            if frame >= 4 and not moving_camera and camera_moves(propose.foreground_fraction):
                moving_camera = True
            # in a frame where much of the picture changes (the camera moved, the light flickered) a
            # blob is background, not an object: it starts no track of its own
            frame_moves = propose.foreground_fraction[-1] > max_foreground
            boxes, scores = np.asarray(boxes, float).reshape(-1, 4), np.asarray(scores, float).reshape(-1)
            if moving_camera:
                can_birth = scores >= max(score_threshold, 0.7)
            else:
                # moving: a blob lies mostly inside the box and covers a little of it (a flat-coloured
                # object shows motion only at its leading and trailing edges: the aperture problem)
                inter = intersection_matrix(boxes, blobs)
                inside = inter / np.maximum(box_area(blobs), 1)[None, :] >= 0.5
                covers = inter / np.maximum(box_area(boxes), 1)[:, None] >= min_overlap
                moving = (inside & covers).any(axis=1)
                # births: what avot would start (score >= its birth score), and only where it moves, so
                # that fused never starts more tracks than avot
                can_birth = moving & (scores >= births_from)
                near_onset = onset_blobs and len(onsets) and np.min(np.abs(onsets - t)) * _fps(reader) <= onset_frames
                if near_onset and len(blobs) and not frame_moves:  # a blob no detection covers
                    covered = iou_matrix(blobs, boxes).max(1, initial=0) > 0.3 if len(boxes) else np.zeros(
                        len(blobs), bool)
                    extra = blobs[~covered]
                    boxes = np.concatenate([boxes, extra])
                    scores = np.concatenate([scores, np.full(len(extra), max(low_score, 0.5))])
                    can_birth = np.concatenate([can_birth, np.ones(len(extra), bool)])
            if births_from < low_score:  # a box below low_score is here only to start a track, never to continue one
                keep = (scores >= low_score) | can_birth
                boxes, scores, can_birth = boxes[keep], scores[keep], can_birth[keep]
            assoc.update(frame, boxes, scores, [appearance(rgb, b) for b in boxes], can_birth=can_birth)
    if moving_camera:
        notes.append("the camera moves: the motion cue was dropped (tracks born from the detector's score alone)")
    # a track of a few frames is a flicker
    kept = assoc.finish(min_frames=-(-min_frames // frame_step), stitch=stitch)
    kept = _every_frame(kept, frame_step, len(all_times))
    if assoc.n_joined:
        notes.append(f"{assoc.n_joined} broken track(s) joined to the track they continue")
    if assoc.n_short:
        notes.append(f"{assoc.n_short} track(s) shorter than {min_frames} frames were dropped")
    tracks = TrackSet(kept, all_times, size, "fused", notes)
    if require_sound and audio is not None:
        tracks = sounding_tracks(tracks, onsets)
    return tracks


def sounding_tracks(tracks: TrackSet, onsets) -> TrackSet:
    """Only the tracks that sound: those to which some audio onset is assigned (their motion changes
    at an onset, :func:`mov3d.tracking.onsets.assign_onsets`). A silent video keeps no track; a thing
    that moves but never rings (a pushed distractor, a hand) is dropped."""
    from mov3d.tracking.onsets import assign_onsets

    heard = {a.track_id for a in assign_onsets(tracks, onsets) if a.track_id is not None}
    kept = [t for t in tracks.tracks if t.id in heard]
    dropped = len(tracks.tracks) - len(kept)
    notes = list(tracks.notes) + ([f"{dropped} track(s) that never sounded were dropped"] if dropped else [])
    for new_id, t in enumerate(kept, 1):
        t.id = new_id
    return TrackSet(kept, tracks.times, tracks.size, tracks.tracker, notes)


def _fps(reader) -> float:
    return float(reader.nominal_fps or 30.0)


def _opencv(reader, detector, audio, score_threshold, progress, notes) -> TrackSet:
    try:
        import cv2
    except ImportError:  # pragma: no cover - a dependency of the package
        raise MovError("the opencv tracker needs opencv-contrib-python-headless") from None
    from mov3d.tracking.tracks import Track

    size = tuple(reader.out_size)
    trackers: list[tuple[object, Track]] = []
    all_times: list[float] = []
    started = False
    for times, rgbs, inputs, patches in _frames_with_audio(reader, audio, detector.input_size, progress):
        dets = None if started else detector.detect(inputs, patches[:] if audio is not None else None, size,
                                                    score_threshold=max(score_threshold, 0.6))
        for i, (t, rgb) in enumerate(zip(times, rgbs, strict=True)):
            frame = len(all_times)
            all_times.append(t)
            bgr = np.ascontiguousarray(rgb[:, :, ::-1])
            if not started:
                boxes, scores = dets[i]
                if len(boxes):
                    for b, s in zip(boxes, scores, strict=True):
                        x0, y0, x1, y1 = b
                        tr = cv2.TrackerCSRT_create()
                        tr.init(bgr, (int(x0), int(y0), max(int(x1 - x0), 1), max(int(y1 - y0), 1)))
                        track = Track(len(trackers) + 1)
                        track.add(frame, b, float(s))
                        trackers.append((tr, track))
                    started = True
                continue
            for k, (tr, track) in enumerate(trackers):
                if tr is None:
                    continue
                ok, (x, y, w, h) = tr.update(bgr)
                if ok and w > 0 and h > 0:
                    track.add(frame, [x, y, x + w, y + h], 1.0)
                else:
                    trackers[k] = (None, track)  # lost: CSRT does not re-acquire
    if not started:
        notes.append("no object was detected in any frame")
    return TrackSet([t for _, t in trackers], all_times, size, "opencv", notes)
