"""A contact sheet of tracks a person can check: evenly spaced frames with every track's box and id."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mov3d.tracking.tracks import TrackSet

PALETTE = [(230, 60, 60), (60, 200, 80), (70, 120, 240), (240, 200, 40), (200, 80, 220), (40, 210, 210)]


def draw_tracks(rgb: np.ndarray, tracks: TrackSet, frame: int, *, width: int = 2) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.asarray(rgb, np.uint8))
    draw = ImageDraw.Draw(img)
    for t in tracks.tracks:
        box = t.box_at(frame)
        if box is None:
            continue
        colour = PALETTE[(t.id - 1) % len(PALETTE)]
        draw.rectangle([box[0], box[1], box[2] - 1, box[3] - 1], outline=colour, width=width)
        draw.text((box[0] + 3, box[1] + 2), str(t.id), fill=colour)
    return np.asarray(img)


def track_sheet(video: str | os.PathLike, tracks: TrackSet, out: str | os.PathLike, *, n_frames: int = 8,
                columns: int = 4, max_side: int = 1024) -> Path:
    """PNG grid of ``n_frames`` evenly spaced frames with the tracks drawn, each labelled with its time."""
    from PIL import Image, ImageDraw

    from mov3d.fileio import atomic_file
    from mov3d.scenes.video import VideoReader

    n = max(tracks.n_frames, 1)
    picks = sorted(set(np.linspace(0, n - 1, min(n_frames, n)).round().astype(int).tolist()))
    tiles = []
    for f, (t, rgb) in enumerate(VideoReader(video, max_side=max_side).frames()):
        if f in picks:
            tile = Image.fromarray(draw_tracks(rgb, tracks, f))
            ImageDraw.Draw(tile).text((4, tile.height - 14), f"frame {f}  {t:.2f} s", fill=(255, 255, 255))
            tiles.append(tile)
        if f >= picks[-1]:
            break
    w, h = tiles[0].size
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (w * min(columns, len(tiles)), h * rows), (20, 20, 20))
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % columns) * w, (i // columns) * h))
    out = Path(out)
    with atomic_file(out) as tmp:
        sheet.save(tmp, format="PNG", compress_level=1)  # tracks.png: ~65 ms against ~280 at level 6
    return out
