"""Tracks: which box each object occupies in which frame, with MOTChallenge-text and JSON I/O.

MOTChallenge rows are ``frame, id, bb_left, bb_top, bb_width, bb_height, conf, -1, -1, -1`` with
1-based frame numbers; the JSON file also keeps the frame times, the frame size and the tracker.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mov3d.errors import MovError


@dataclass
class Track:
    """One object followed through the video: ``frames`` (0-based indices, increasing), ``boxes``
    (len(frames), 4) ``[x0, y0, x1, y1]`` pixels, ``scores`` (len(frames),) confidences."""

    id: int
    frames: list[int] = field(default_factory=list)
    boxes: list[list[float]] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    label: str = ""  # e.g. the ground-truth object name

    def add(self, frame: int, box, score: float = 1.0) -> None:
        if self.frames and frame <= self.frames[-1]:
            raise MovError(f"track {self.id}: frame {frame} after frame {self.frames[-1]}")
        self.frames.append(int(frame))
        self.boxes.append([float(v) for v in box])
        self.scores.append(float(score))

    def box_at(self, frame: int):
        """The box in ``frame``, or None where the track has none."""
        try:
            return self.boxes[self.frames.index(frame)]
        except ValueError:
            return None

    def __len__(self) -> int:
        return len(self.frames)


@dataclass
class TrackSet:
    """All tracks of one video."""

    tracks: list[Track]
    times: list[float]  # presentation time (s) of every frame
    size: tuple[int, int]  # (width, height) of the frames the boxes refer to
    tracker: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def to_dict(self) -> dict:
        return {"tracker": self.tracker, "size": list(self.size), "times": [round(t, 6) for t in self.times],
                "notes": self.notes,
                "tracks": [{"id": t.id, "label": t.label, "frames": t.frames,
                            "boxes": [[round(v, 2) for v in b] for b in t.boxes],
                            "scores": [round(s, 4) for s in t.scores]} for t in self.tracks]}

    @classmethod
    def from_dict(cls, data: dict) -> TrackSet:
        """A TrackSet from :meth:`to_dict`'s form, checked: a positive integer frame size, finite
        non-decreasing times, and per track increasing frame indices within the video, one finite box
        ``[x0, y0, x1, y1]`` (x1 >= x0, y1 >= y0) and one finite score per frame."""
        import math

        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        if not isinstance(data, dict):
            raise MovError("not a mov3d tracks file (a JSON object is expected)")
        times, size, raw = data.get("times"), data.get("size"), data.get("tracks")
        if not isinstance(times, list) or not all(number(t) for t in times) or any(
                b < a for a, b in zip(times, times[1:], strict=False)):
            raise MovError("not a mov3d tracks file ('times' must be finite, non-decreasing seconds)")
        if not (isinstance(size, list) and len(size) == 2 and all(
                isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 2**16 for v in size)):
            raise MovError("not a mov3d tracks file ('size' must be [width, height] in pixels)")
        if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
            raise MovError("not a mov3d tracks file ('tracks' must be a list of objects)")
        tracks = []
        for t in raw:
            tid, frames, boxes, scores = t.get("id"), t.get("frames"), t.get("boxes"), t.get("scores")
            label, where = t.get("label", ""), f"track {t.get('id')!r}"
            if isinstance(tid, bool) or not isinstance(tid, int) or not isinstance(label, str):
                raise MovError(f"not a mov3d tracks file ({where}: 'id' must be an integer, 'label' a string)")
            if not (isinstance(frames, list) and isinstance(boxes, list) and isinstance(scores, list)
                    and len(frames) == len(boxes) == len(scores)):
                raise MovError(f"not a mov3d tracks file ({where}: 'frames', 'boxes' and 'scores' must be "
                               "lists of one length)")
            if not all(isinstance(f, int) and not isinstance(f, bool) and 0 <= f < len(times) for f in frames) \
                    or any(b <= a for a, b in zip(frames, frames[1:], strict=False)):
                raise MovError(f"not a mov3d tracks file ({where}: frames must be increasing indices "
                               f"below {len(times)})")
            for b in boxes:
                if not (isinstance(b, list) and len(b) == 4 and all(number(v) for v in b)
                        and b[2] >= b[0] and b[3] >= b[1]):
                    raise MovError(f"not a mov3d tracks file ({where}: box {b!r} is not [x0, y0, x1, y1])")
            if not all(number(s) for s in scores):
                raise MovError(f"not a mov3d tracks file ({where}: scores must be finite numbers)")
            tracks.append(Track(tid, list(frames), [[float(v) for v in b] for b in boxes],
                                [float(s) for s in scores], label))
        notes = data.get("notes", [])
        tracker = data.get("tracker", "")
        if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes) or not isinstance(tracker, str):
            raise MovError("not a mov3d tracks file ('notes' must be strings, 'tracker' a string)")
        return cls(tracks, [float(t) for t in times], (size[0], size[1]), tracker, list(notes))

    def write_json(self, path: str | os.PathLike) -> Path:
        from mov3d.fileio import atomic_file

        with atomic_file(path) as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return Path(path)

    @classmethod
    def read_json(cls, path: str | os.PathLike) -> TrackSet:
        """A ``tracks.json`` written by :meth:`write_json` (``mov3d track``), checked by :meth:`from_dict`."""
        from mov3d.fileio import read_json

        data = read_json(path, "tracks file")
        try:
            return cls.from_dict(data)
        except MovError as exc:
            raise MovError(f"{path}: {exc}") from None

    def mot_rows(self) -> list[tuple]:
        rows = []
        for t in self.tracks:
            for f, (x0, y0, x1, y1), s in zip(t.frames, t.boxes, t.scores, strict=True):
                rows.append((f + 1, t.id, x0, y0, x1 - x0, y1 - y0, s))
        return sorted(rows)

    def write_mot(self, path: str | os.PathLike) -> Path:
        """MOTChallenge text: one line per (frame, track)."""
        from mov3d.fileio import atomic_file

        lines = [f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.4f},-1,-1,-1" for f, i, x, y, w, h, s in self.mot_rows()]
        with atomic_file(path) as tmp:
            Path(tmp).write_text("\n".join(lines) + ("\n" if lines else ""))
        return Path(path)


def read_mot(path: str | os.PathLike, times: list[float], size: tuple[int, int]) -> TrackSet:
    """Tracks from a MOTChallenge text file (frame numbers 1-based)."""
    by_id: dict[int, Track] = {}
    try:
        text = Path(path).read_text()
        for line in text.splitlines():
            if not line.strip():
                continue
            f, i, x, y, w, h, s = (float(v) for v in line.split(",")[:7])
            by_id.setdefault(int(i), Track(int(i))).add(int(f) - 1, [x, y, x + w, y + h], s)
    except (OSError, ValueError) as exc:
        raise MovError(f"{path}: not a MOTChallenge tracks file ({exc})") from None
    return TrackSet(sorted(by_id.values(), key=lambda t: t.id), times, size, "mot")


def from_meta(meta: dict, *, amodal: bool = False) -> TrackSet:
    """Ground-truth tracks from a scene's ``meta.json``: one track per object, a box in every frame
    where the object is visible (``amodal``: the box of the whole object, occluded parts included)."""
    key = "amodal_boxes" if amodal else "boxes"
    n = int(meta["n_frames"])
    tracks = []
    for k, obj in enumerate(meta["objects"]):
        t = Track(k + 1, label=obj["name"])
        for f, box in enumerate(obj[key][:n]):
            if box[2] > box[0] and box[3] > box[1]:
                t.add(f, box)
        tracks.append(t)
    width, height = meta["config"]["width"], meta["config"]["height"]
    return TrackSet(tracks, [f / meta["fps"] for f in range(n)], (width, height), "gt")


def boxes_per_frame(tracks: TrackSet) -> list[tuple[list[int], np.ndarray]]:
    """For every frame: (track ids, (k, 4) boxes)."""
    out: list[tuple[list[int], list]] = [([], []) for _ in range(tracks.n_frames)]
    for t in tracks.tracks:
        for f, b in zip(t.frames, t.boxes, strict=True):
            if 0 <= f < tracks.n_frames:
                out[f][0].append(t.id)
                out[f][1].append(b)
    return [(ids, np.asarray(bs, np.float64).reshape(-1, 4)) for ids, bs in out]
