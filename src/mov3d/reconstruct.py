"""``mov3d reconstruct VIDEO``: track every object, run 3D-MOV on each track, write what a person
opens — per object ``objK.npz`` (occupancy probabilities), ``objK.ply`` (marching-cubes mesh),
``objK_views.png`` (three views), ``objK_spectrogram.png``, the material with its probabilities (and
the shape category with its probabilities, for a model trained with a category head);
``result.json`` and ``report.html`` (an offline page: the frames with tracks, each object's sound
and an interactive 3D view of its mesh).

The model sees, per track, windows of its preset's length (4 frames for ``tiny``, 10 for
``3d-mov``) of 84×84 grayscale crops and the aligned log-mel patches, with half-window stride; the
occupancy, material and category probabilities are averaged over the windows.
"""

from __future__ import annotations

import functools
import json
import os
import time
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mov3d.errors import MovError, ParameterError


def default_model() -> Path:
    """The AV model shipped with the package."""
    return Path(str(resources.files("mov3d") / "weights" / "3d-mov-av.pt"))


def load_model(path: str | os.PathLike | None = None):
    """(model, checkpoint) — a 3D-MOV checkpoint as a torch model; clear errors for anything else."""
    from mov3d.models.checkpoint import load_checkpoint

    model, ckpt = load_checkpoint(path or default_model())
    if ckpt["model_name"] != "3d-mov":
        raise MovError(f"{path}: reconstruct needs a 3D-MOV model, this is {ckpt['model_name']!r}")
    return model.eval(), ckpt


class TorchPredictor:
    """A torch 3D-MOV model as a predictor: ``(frames, audio)`` float32 arrays (B, T, 1, S, S) ->
    {``occupancy`` (B, N, N, N), ``material`` (B, M) or None, ``category`` (B, C) or None}
    probabilities."""

    runtime = "torch"

    def __init__(self, model):
        self.model = model.eval()

    def __call__(self, frames: np.ndarray, audio: np.ndarray) -> dict:
        import torch

        with torch.no_grad():
            out = self.model(torch.from_numpy(frames), torch.from_numpy(audio))
        return {"occupancy": torch.sigmoid(out["occupancy_logits"]).numpy(),
                "material": torch.softmax(out["material_logits"], 1).numpy()
                if out.get("material_logits") is not None else None,
                "category": torch.softmax(out["category_logits"], 1).numpy()
                if out.get("category_logits") is not None else None}


class OnnxPredictor:
    """The ONNX copy of a 3D-MOV checkpoint (:func:`export_model_onnx`) as a predictor, the same
    interface as :class:`TorchPredictor`."""

    runtime = "onnx"

    def __init__(self, model):
        self.model = model

    def __call__(self, frames: np.ndarray, audio: np.ndarray) -> dict:
        out = self.model.run(frames=frames, audio=audio)
        return {k: out.get(k) for k in ("occupancy", "material", "category")}


# the checkpoint fields a predictor's caller reads; an ONNX copy carries them in its metadata
_CHECKPOINT_FIELDS = ("model_name", "model_args", "input_spec", "labels", "config", "threshold")


def _checkpoint_fields(ckpt: dict) -> dict:
    return {k: ckpt[k] for k in _CHECKPOINT_FIELDS if k in ckpt}


def load_predictor(path: str | os.PathLike | None = None):
    """(predictor, checkpoint fields) of a 3D-MOV weights file: its ONNX copy when one runs
    (:func:`mov3d.runtime.onnx_copy`; then torch is never imported), else the torch model. The
    fields are :data:`_CHECKPOINT_FIELDS` plus ``notes`` and ``runtime``. Loaded once per process,
    version of the files (the weights' and their ONNX copy's path, size and modification time) and
    ``MOV3D_RUNTIME``: a video after the first skips building the session (~0.2-0.3 s)."""
    from mov3d.runtime import runtime_choice

    path = Path(path or default_model())
    try:
        stat = path.stat()
    except OSError:
        return _load_predictor(path)  # it says what is wrong
    try:
        copy = path.with_suffix(".onnx").stat()
        copy_version = (copy.st_size, copy.st_mtime_ns)
    except OSError:  # no copy: torch runs it
        copy_version = None
    predictor, fields = _cached_predictor(str(path.resolve()), (stat.st_size, stat.st_mtime_ns), copy_version,
                                          runtime_choice())
    return predictor, {**fields, "notes": list(fields["notes"])}


@functools.lru_cache(maxsize=2)
def _cached_predictor(path: str, version: tuple, copy_version: tuple | None, runtime: str):
    return _load_predictor(Path(path))


def _load_predictor(path: Path):
    from mov3d.runtime import onnx_copy

    copy = onnx_copy(path)
    if copy is not None:
        meta = copy.metadata
        if meta.get("kind") != "mov3d-model" or meta.get("model_name") != "3d-mov":
            raise MovError(f"{copy.path}: reconstruct needs an ONNX copy of a 3D-MOV model")
        return OnnxPredictor(copy), {**_checkpoint_fields(meta), "notes": [], "runtime": "onnx"}
    model, ckpt = load_model(path)
    return TorchPredictor(model), {**_checkpoint_fields(ckpt), "notes": ckpt["notes"], "runtime": "torch"}


def export_model_onnx(weights: str | os.PathLike, dst: str | os.PathLike | None = None) -> Path:
    """Write the ONNX copy of the 3D-MOV checkpoint ``weights`` (default: beside it, ``.onnx``) that
    :func:`load_predictor` runs: inputs ``frames`` and ``audio`` (B, T, 1, S, S) with the model's
    window T; outputs ``occupancy`` and, where the model has the heads, ``material`` and ``category``
    probabilities. Needs torch and onnx."""
    import torch

    from mov3d.models.presets import frames_per_window
    from mov3d.runtime import export_onnx

    model, ckpt = load_model(weights)
    model = model.float().eval()
    if hasattr(model, "decoder"):  # the channels-last layout is a torch speed-up ONNX does not express
        model.decoder.memory_format = torch.contiguous_format
    window = frames_per_window(ckpt["config"]["preset"], ckpt["config"].get("window") or 0)
    size = int(ckpt["model_args"].get("image_size", 84))
    x = torch.rand(2, window, 1, size, size)
    names = ["occupancy"] + (["material"] if model.material_head is not None else []) + \
        (["category"] if model.category_head is not None else [])
    input_names = {"av": ["frames", "audio"], "v": ["frames"], "a": ["audio"]}[model.variant]

    library = getattr(model, "library", None)

    class ForExport(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = model
            if library is not None:  # the shape library as bits (an eighth of the bytes), unpacked in the graph
                self.register_buffer("library_bits", torch.from_numpy(np.packbits(library.numpy().reshape(
                    len(library), -1), axis=1)))
                self.register_buffer("bit_values", torch.tensor([128, 64, 32, 16, 8, 4, 2, 1], dtype=torch.int32))

        def forward(self, *xs):
            given = dict(zip(input_names, xs, strict=True))
            shapes = None
            if library is not None:  # byte b's bits, first element first (numpy.packbits' order): b // 2^k % 2
                bits = self.library_bits.to(torch.int32).unsqueeze(-1) // self.bit_values % 2
                shapes = bits.flatten(1).float()
            out = self.net(given.get("frames"), given.get("audio"), library=shapes)
            outs = [torch.sigmoid(out["occupancy_logits"])]
            for key in ("material_logits", "category_logits"):
                if out.get(key) is not None:
                    outs.append(torch.softmax(out[key], 1))
            return tuple(outs)

    meta = {"kind": "mov3d-model", **_checkpoint_fields(ckpt)}
    dst = Path(dst) if dst is not None else Path(weights).with_suffix(".onnx")
    return export_onnx(ForExport(), (x,) * len(input_names), dst, input_names=input_names, output_names=names,
                       metadata=meta, source=weights)


class Prediction(NamedTuple):
    """One track's reconstruction: occupancy probabilities (N, N, N); material probabilities
    (n_materials,) and category probabilities (n_categories,), each None where the model has no
    such head."""

    occupancy: np.ndarray
    material: np.ndarray | None
    category: np.ndarray | None = None


MAX_WINDOWS = 6  # windows per track that reconstruct averages (spread over the track); 12 before session 7:
# with 10-frame windows 6 already cover a 3 s track, and on 20 seen-set scenes mean IoU was 0.273 vs 0.272
# (python -m benchmarks reconstruct_quality) for half the model's time


def predict_object(model, window: int, crops: np.ndarray, patches: np.ndarray, *,
                   max_windows: int = MAX_WINDOWS) -> Prediction:
    """The :class:`Prediction` for one track's crops (F, S, S) and patches (F, n_mels, n_steps)
    (:mod:`mov3d.datasets.inputs`), averaged over half-overlapping windows; at most ``max_windows``
    of them, evenly spread from the track's first window to its last (a 3 s track of the tiny model
    has ~44 half-overlapping 4-frame windows: decoding each to 32³ was half of reconstruct's time)."""
    from mov3d.acoustics.spectrogram import pad_to_image

    predictor = model if isinstance(model, (TorchPredictor, OnnxPredictor)) else TorchPredictor(model)
    f = len(crops)
    if f == 0:
        raise MovError("a track without frames cannot be reconstructed")
    idx = np.arange(f)
    if f < window:  # repeat the last frame to fill one window
        idx = np.concatenate([idx, np.full(window - f, f - 1)])
    starts = list(range(0, len(idx) - window + 1, max(window // 2, 1)))
    if starts[-1] != len(idx) - window:
        starts.append(len(idx) - window)
    if len(starts) > max_windows:
        starts = [starts[i] for i in np.linspace(0, len(starts) - 1, max_windows).round().astype(int)]
    windows = np.stack([idx[s:s + window] for s in starts])
    frames = np.ascontiguousarray(crops[windows][:, :, None], dtype=np.float32)
    audio = np.ascontiguousarray(pad_to_image(patches[windows].astype(np.float32), crops.shape[-1])[:, :, None])
    out = predictor(frames, audio)
    return Prediction(out["occupancy"].mean(0),
                      out["material"].mean(0) if out.get("material") is not None else None,
                      out["category"].mean(0) if out.get("category") is not None else None)


def _object_audio(video: Path, tracks, meta: dict | None):
    """Per track id: its own source where the video is a generated sample (tracks matched to the
    ground-truth objects by overlap), else nothing (the mix is used)."""
    from mov3d.acoustics.wav import read_wav, source_file

    if meta is None:
        return {}, {}
    from mov3d.tracking.mot import match_tracks
    from mov3d.tracking.tracks import from_meta

    labels = {t.id: t.label for t in tracks.tracks if t.label} if tracks.tracker == "gt" else match_tracks(
        from_meta(meta), tracks)
    sources = {}
    for tid, name in labels.items():
        path = source_file(video.parent, name)
        if path is not None:
            sources[tid] = read_wav(path)
    return sources, labels


def _mesh_json(vertices, faces, color) -> str:
    v = np.round(np.asarray(vertices, float), 4).ravel().tolist()
    return json.dumps({"v": v, "f": np.asarray(faces).ravel().tolist(), "color": list(color)})


def reconstruct(video: str | os.PathLike, out: str | os.PathLike, *, model: str | os.PathLike | None = None,
                tracker: str = "fused", weights: str | os.PathLike | None = None, threshold: float | None = None,
                max_side: int = 1024, progress: bool = True, frame_step: int = 1,
                known_shapes: str | os.PathLike | None = None) -> dict:
    """Run the whole pipeline on ``video`` and write ``out/``; returns the ``result.json`` content.
    ``frame_step``: the fused tracker detects and associates on every k-th frame only, boxes
    interpolated between (:func:`~mov3d.tracking.trackers.fused_options`). ``known_shapes``: a shape bank
    of the objects the video may hold (e.g. a robot's own objects, ``mov3d synth bank --meshes DIR``): each
    object's sound (its own where the sample has it, else the mix after its onsets) is matched against
    their modal combs (:mod:`mov3d.acoustics.signature`) and, where the match is clear, the object's
    shape is that known shape, in the model's frame (``shape_by``: ``sound``), else the network's."""
    from mov3d.fileio import atomic_dir, check_writable_dir
    from mov3d.models.checkpoint import input_spec_of
    from mov3d.models.presets import frames_per_window
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.inputs import track_inputs
    from mov3d.tracking.onsets import assign_onsets, detect_onsets, refine_onsets
    from mov3d.tracking.trackers import find_meta, fused_options, track_video

    video = Path(video)
    check_writable_dir(out)
    tracking_options = fused_options(tracker, frame_step)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    net, ckpt = load_predictor(model)
    window = frames_per_window(ckpt["config"]["preset"], ckpt["config"].get("window") or 0)
    spec = input_spec_of(ckpt)
    known = None
    if known_shapes is not None:
        from mov3d.acoustics.signature import KnownShapes

        known = KnownShapes.from_bank(known_shapes)
        res = int(ckpt["model_args"].get("res", 32))
        if known.grids.shape[1:] != (res,) * 3:
            raise ParameterError(f"--known-shapes {known_shapes} holds {known.grids.shape[1]}³ shapes; the model "
                                 f"draws {res}³: make the bank at --res {res}")
    timings["load_model_s"] = time.perf_counter() - clock
    clock = time.perf_counter()
    reader = VideoReader(video, max_side=max_side)
    mix_signal = reader.audio(spec.sr)
    timings["decode_audio_s"] = time.perf_counter() - clock
    clock = time.perf_counter()
    tracks = track_video(video, tracker, weights=weights, max_side=max_side, progress=progress, audio=mix_signal,
                         fused_options=tracking_options)
    timings["tracking_s"] = time.perf_counter() - clock
    notes = list(ckpt["notes"]) + list(tracks.notes)
    if not tracks.tracks:
        raise MovError(f"{video}: no object was found (tracker {tracker}); nothing to reconstruct")
    clock = time.perf_counter()
    meta = find_meta(video)
    sources, labels = _object_audio(video, tracks, meta)
    inputs = track_inputs(video, tracks, spec=spec, sources=sources,
                          mix=(mix_signal, spec.sr) if mix_signal is not None else None, max_side=max_side)
    onsets = assign_onsets(tracks, refine_onsets(mix_signal, spec.sr, detect_onsets(mix_signal, spec.sr))) \
        if mix_signal is not None else []
    timings["crops_and_audio_s"] = time.perf_counter() - clock
    clock = time.perf_counter()
    predictions = [predict_object(net, window, obj.crops, obj.patches) for obj in inputs]
    timings["model_s"] = time.perf_counter() - clock
    matches: dict[int, dict] = {}
    if known is not None:
        from mov3d.shapes.grid import to_frame

        clock = time.perf_counter()
        for i, obj in enumerate(inputs):
            matches[obj.track_id] = found = _known_shape(known, obj.track_id, sources, mix_signal, spec.sr, onsets)
            if found.get("trusted"):
                shape = to_frame(known.grids[found["index"]], spec.target_frame).astype(np.float32)
                predictions[i] = predictions[i]._replace(occupancy=shape)
        timings["known_shapes_s"] = time.perf_counter() - clock
    if mix_signal is None:
        notes.append("no audio track: the audio input is silence, so the material is a guess")
    level = float(threshold if threshold is not None else ckpt.get("threshold", 0.4))
    clock = time.perf_counter()
    labels_of_heads = ckpt["labels"]
    gt_voxels = {}
    if meta is not None:
        from mov3d.shapes.grid import VoxelGrid, to_frame

        for o in meta["objects"]:
            path = video.parent / "voxels" / f"{o['name']}.npz"
            if path.is_file():
                # in the frame the model was asked for its shapes in (InputSpec.target_frame)
                gt_voxels[o["name"]] = to_frame(VoxelGrid.load(path).occupancy, spec.target_frame)
    sounds = materials_from_sound([obj.track_id for obj in inputs], sources, mix_signal, spec.sr, onsets)
    objects = []
    with atomic_dir(out) as tmp:
        for k, (obj, pred) in enumerate(zip(inputs, predictions, strict=True), 1):
            entry = _write_object(tmp, k, obj, pred, labels_of_heads, level, labels, sources,
                                  (mix_signal, spec.sr), onsets, sounds[obj.track_id], meta, gt_voxels)
            if known is not None:
                found = {k2: v for k2, v in matches[obj.track_id].items() if k2 != "index"}
                entry.update(known_shape=found, shape_by="sound" if found.get("trusted") else "network")
            objects.append(entry)
        from mov3d.tracking.view import track_sheet

        track_sheet(video, tracks, tmp / "tracks.png", max_side=max_side)
        tracks.write_json(tmp / "tracks.json")
        tracks.write_mot(tmp / "tracks.txt")
        timings["writing_s"] = time.perf_counter() - clock
        duration = tracks.times[-1] - tracks.times[0] + (1 / 30 if len(tracks.times) < 2 else
                                                        np.median(np.diff(tracks.times)))
        result = {"video": str(video), "tracker": tracks.tracker, "frame_step": frame_step,
                  "model": str(model or default_model()),
                  "runtime": ckpt["runtime"],
                  "threshold": level, "target_frame": spec.target_frame,
                  "known_shapes": known.source if known is not None else None,
                  "frames": tracks.n_frames, "duration_s": round(float(duration), 3),
                  "frame_size": list(tracks.size), "audio": mix_signal is not None, "notes": notes,
                  "objects": objects,
                  "onsets": [{"time_s": round(a.time_s, 4), "track": a.track_id, "confidence": round(a.confidence, 3)}
                             for a in onsets],
                  "timings_s": {k: round(v, 3) for k, v in timings.items()}}
        total = sum(v for k, v in timings.items() if k != "load_model_s")
        result["real_time_factor"] = round(float(duration) / max(total, 1e-9), 3)
        (tmp / "result.json").write_text(json.dumps(result, indent=1) + "\n")
        from mov3d.report.html import write_report

        write_report(tmp, result)
    return result


def _write_object(folder: Path, k: int, obj, pred: Prediction, head_labels: dict, level, labels, sources,
                  mix: tuple, onsets, sound: dict, meta, gt_voxels) -> dict:
    """``head_labels``: the checkpoint's label lists; ``mix``: (signal or None, sr); ``sound``: what the object's
    ring says of its material (:func:`materials_from_sound`)."""
    from mov3d.acoustics.spectrogram import save_spectrogram_png
    from mov3d.shapes.grid import write_npz
    from mov3d.shapes.io import write_ply
    from mov3d.shapes.voxelize import occupancy_surface
    from mov3d.viz import save_voxel_views

    occ, mat = pred.occupancy, pred.material
    name = f"obj{k}"
    write_npz(folder / f"{name}.npz", {"probability": occ.astype(np.float32), "threshold": np.float32(level)})
    entry = {"name": name, "track": obj.track_id, "frames": len(obj.frames), "audio": obj.audio_source,
             "occupied_voxels": int((occ >= level).sum())}
    if (occ >= level).any():
        vertices, faces = occupancy_surface(occ, level=level)
        write_ply(folder / f"{name}.ply", vertices, faces)
        save_voxel_views(folder / f"{name}_views.png", occ >= level)
        (folder / f"{name}_mesh.json").write_text(_mesh_json(vertices, faces, (176, 184, 205)))
        entry.update(mesh=f"{name}.ply", views=f"{name}_views.png", triangles=int(len(faces)))
    else:
        entry["mesh"] = None
    for key, probabilities, names in (("material", mat, head_labels["materials"]),
                                      ("category", pred.category, head_labels["categories"])):
        if probabilities is not None:
            top = _most_likely(probabilities, names)
            entry[key] = next(iter(top))
            entry[f"{key}_probabilities"] = top
    if mat is not None:
        entry["material_network"] = entry["material"]
    y, sr = sources.get(obj.track_id, mix)
    entry["material_from_sound"] = sound
    # who names the material, as measured: the damping fit where it decides (its own sound: 0.93 over 7
    # materials, benchmarks/material_audio), else the network. From the mix, at refined onsets (session 27),
    # the fit beats the network where it decides on 5 of the 8 product sets (benchmarks/reconstruct_quality:
    # mean 0.511 against 0.472; it loses on robosuite's meshes, the generic validation scenes and the unseen
    # test scenes by 0.03-0.07); before refined onsets it lost on 7 (0.34-0.51 against 0.33-0.58)
    if sound.get("material"):
        entry["material"], entry["material_by"] = sound["material"], "ring"
    elif mat is not None:
        entry["material_by"] = "network"
    if obj.track_id in labels:
        entry["ground_truth_object"] = labels[obj.track_id]
        if meta is not None:
            gt = next((o for o in meta["objects"] if o["name"] == labels[obj.track_id]), None)
            if gt is not None:
                # what the sample's meta names of it (another generator's may name neither)
                entry["ground_truth"] = {k: gt[k] for k in ("category", "material") if k in gt}
                truth = gt_voxels.get(labels[obj.track_id])
                if truth is not None and truth.shape == occ.shape:
                    from mov3d.metrics.voxel import voxel_iou

                    entry["ground_truth"]["iou"] = round(float(voxel_iou(occ[None], truth[None], [level])[0, 0]), 4)
    if y is not None and len(y):
        markers = [a.time_s for a in onsets if a.track_id == obj.track_id]
        save_spectrogram_png(folder / f"{name}_spectrogram.png", y, sr=sr, markers_s=markers,
                             title=f"{name}: {'own source' if obj.track_id in sources else 'mix'}")
        entry["spectrogram"] = f"{name}_spectrogram.png"
    _crop_strip(folder / f"{name}_crops.png", obj.crops)
    entry["crops"] = f"{name}_crops.png"
    return entry


def _known_shape(known, track_id: int, sources: dict, mix, sr: int, onsets) -> dict:
    """The known shape whose modal comb fits this track's sound best (:meth:`KnownShapes.match`), voted over
    its onsets: after each, until the next onset of any track (at most ``SEGMENT_S``), its own source where
    the sample has one, else the mix, whose bins count only where ``NEW_DB`` louder than before the onset;
    its own source as a whole where no onset of it was heard. ``heard`` says which."""
    from mov3d.acoustics.signature import NEW_DB, impact_peaks

    mine = [a.time_s for a in onsets if a.track_id == track_id]
    if track_id in sources:
        y, rate = sources[track_id]
        y, rate, heard, new_db = np.asarray(y, np.float64), int(rate), "source", None
    elif mix is not None and len(mix) and mine:
        y, rate, heard, new_db = np.asarray(mix, np.float64), int(sr), "mix", NEW_DB
    else:
        return {"trusted": False, "why": "no onset of this object was heard"}
    sets = impact_peaks(y, rate, mine, [a.time_s for a in onsets], new_db=new_db)
    if not sets:
        return {"trusted": False, "heard": heard, "why": "no spectral peak in its sound"}
    return {**known.match(sets), "heard": heard}


def materials_from_sound(track_ids, sources: dict, mix, sr: int, onsets, *, own_modes: bool = True,
                         rise_db: float | None = None, mix_range_db: float | None = None) -> dict:
    """What each track's ring says of its material (:mod:`mov3d.acoustics.damping`): the decays of the modes
    heard after its onsets (the most confident first, each segment ending at the next onset of any track),
    the material whose Rayleigh damping fits them, α and β and each material's misfit
    (:func:`~mov3d.acoustics.damping.read_material`: no material where the ring fits none well). A track with
    its own source (``sources``) is heard there; the others in ``mix``, where, with ``own_modes``, each keeps
    only the peaks that recur more over its own onsets than over any other track's
    (:func:`~mov3d.acoustics.damping.own_decays`: the other body of a collision, the floor at every bounce).
    Each line of a peak ends where it rises ``rise_db`` again (default :data:`~mov3d.acoustics.damping.RISE_DB`;
    ``float("inf")``: never); in the mix, decoded from the video, only the peaks within ``mix_range_db`` of the
    loudest after each onset count (default :data:`~mov3d.acoustics.damping.CODEC_RANGE_DB`: below them is the
    codec's noise)."""
    from mov3d.acoustics.damping import CODEC_RANGE_DB, RISE_DB, impact_decay_sets, own_decays, read_material
    from mov3d.tracking.onsets import REFINED_GAP_S

    rise_db = RISE_DB if rise_db is None else rise_db
    mix_range_db = CODEC_RANGE_DB if mix_range_db is None else mix_range_db

    every = [a.time_s for a in onsets]
    out, heard = {}, {}
    for tid in track_ids:
        mine = [a.time_s for a in sorted((a for a in onsets if a.track_id == tid), key=lambda a: -a.confidence)]
        y, rate = sources.get(tid, (mix, sr))
        if y is None or not len(y) or not mine:
            out[tid] = {"material": None, "why": "no onset of this object was heard"}
            continue
        # the onsets are refined (tracking.onsets.refine_onsets): no allowance before them
        extra = {} if tid in sources else {"dynamic_range_db": mix_range_db}
        sets = impact_decay_sets(np.asarray(y, np.float64), int(rate), mine, all_onsets_s=every,
                                 before_gap_s=REFINED_GAP_S, rise_db=rise_db, **extra)
        if tid in sources or not own_modes:
            out[tid] = read_material([d for impact in sets for d in impact])
        else:
            heard[tid] = sets
    for tid, decays in (own_decays(heard, sr=int(sr)) if heard else {}).items():
        out[tid] = read_material(decays)
    return out


def _most_likely(probabilities: np.ndarray, names: list[str], k: int = 5) -> dict[str, float]:
    """The ``k`` most likely names with their probabilities (rounded), most likely first."""
    order = np.argsort(-probabilities)[:k]
    return {names[i]: round(float(probabilities[i]), 4) for i in order}


def _crop_strip(path: Path, crops: np.ndarray, n: int = 8) -> None:
    from PIL import Image

    picks = np.linspace(0, len(crops) - 1, min(n, len(crops))).round().astype(int)
    strip = np.concatenate([np.round(crops[i] * 255).astype(np.uint8) for i in picks], axis=1)
    Image.fromarray(strip).save(path, format="PNG", compress_level=1)
