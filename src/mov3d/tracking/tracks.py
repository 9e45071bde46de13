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
        try:
            tracks = [Track(int(t["id"]), list(t["frames"]), [list(b) for b in t["boxes"]], list(t["scores"]),
                            t.get("label", "")) for t in data["tracks"]]
            return cls(tracks, list(data["times"]), tuple(data["size"]), data.get("tracker", ""),
                       list(data.get("notes", [])))
        except (KeyError, TypeError, ValueError) as exc:
            raise MovError(f"not a mov3d tracks file ({exc})") from None

    def write_json(self, path: str | os.PathLike) -> Path:
        from mov3d.fileio import atomic_file

        with atomic_file(path) as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return Path(path)

    @classmethod
    def read_json(cls, path: str | os.PathLike) -> TrackSet:
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise MovError(f"{path}: cannot read tracks ({exc})") from None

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
