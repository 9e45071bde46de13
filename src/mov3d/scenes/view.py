"""``mov3d view SAMPLE``: one contact sheet PNG to check a sample at a glance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mov3d.errors import MovError

BOX_COLOURS = [(230, 60, 60), (60, 200, 80), (70, 120, 240)]


def contact_sheet(sample: str | Path, out: str | Path | None = None, n_frames: int = 6) -> Path:
    """Scene sample: frames with their boxes, the mix's spectrogram with impact markers, each
    object's voxels. Single-view sample: its views, a hit's spectrogram, the voxels."""
    from mov3d.acoustics.wav import read_wav
    from mov3d.fileio import read_image
    from mov3d.scenes.video import VideoReader
    from mov3d.shapes.grid import VoxelGrid
    from mov3d.shapes.voxelize import occupancy_to_mesh
    from mov3d.viz import draw_mesh, png_figure, pyplot

    sample = Path(sample)
    meta_path = sample / "meta.json"
    if not meta_path.is_file():
        raise MovError(f"{sample} is not a mov3d sample (no meta.json)")
    from mov3d.datasets.torch_data import read_meta

    meta = read_meta(sample)
    out = Path(out) if out else sample / "contact_sheet.png"
    single = meta.get("generator") == "mov3d.scenes.single"
    try:
        if single:
            frames = [read_image(p) for p in sorted((sample / "views").glob("*.png"))]
            if not frames:
                raise MovError(f"{sample}/views holds no PNG views")
            picks = np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).round().astype(int)
            images = [frames[i] for i in picks]
            audio, sr = read_wav(sample / "audio" / "hit0.wav")
            markers = [0.0]
            grids = [VoxelGrid.load(sample / "voxels.npz")]
            labels = [f"{meta['object']['category']} ({meta['object']['material']})"]
        else:
            meta = read_meta(sample, kind="scenes")
            frames = [img for _, img in VideoReader(sample / "video.mp4").frames()]
            picks = np.linspace(0, len(frames) - 1, n_frames).round().astype(int)
            images = []
            for f in picks:
                img = frames[f].copy()
                h, w = img.shape[:2]
                for k, obj in enumerate(meta["objects"]):
                    x0, y0, x1, y1 = (int(np.clip(v, 0, w if i % 2 == 0 else h)) for i, v in enumerate(obj["boxes"][f]))
                    if x1 > x0 and y1 > y0:
                        c = BOX_COLOURS[k % 3]
                        img[y0:y1, [x0, x1 - 1]] = c
                        img[[y0, y1 - 1], x0:x1] = c
                images.append(img)
            audio, sr = read_wav(sample / "audio.wav")
            markers = sorted({float(i["time_s"]) for o in meta["objects"] for i in o["impacts"]})
            grids = [VoxelGrid.load(sample / "voxels" / f"{o['name']}.npz") for o in meta["objects"]]
            labels = [f"{o['name']}: {o['category']} ({o['material']})" for o in meta["objects"]]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise MovError(f"{sample}/meta.json does not describe the sample's files "
                       f"({type(exc).__name__}: {exc})") from None

    cols = max(len(images), len(grids) + 2)
    fig = pyplot().figure(figsize=(2.2 * cols, 5.0), dpi=100)
    with png_figure(fig, out, tight=True):
        for i, img in enumerate(images):
            ax = fig.add_subplot(2, cols, i + 1)
            ax.imshow(img)
            ax.set_axis_off()
            ax.set_title(f"view {picks[i]}" if single else f"frame {picks[i]}", fontsize=8)
        ax = fig.add_subplot(2, cols, (cols + 1, cols + 2))
        from mov3d.acoustics.spectrogram import draw_mel

        draw_mel(ax, np.asarray(audio, np.float64), sr=sr, n_mels=96)
        for t in markers:
            ax.axvline(t, color="cyan", lw=0.6, ls="--")
        ax.set_title("mix, impacts dashed" if not single else "hit 0", fontsize=8)
        ax.set_xlabel("time (s)", fontsize=7)
        ax.set_ylabel("Hz", fontsize=7)
        ax.tick_params(labelsize=6)
        for k, (grid, label) in enumerate(zip(grids, labels, strict=True)):
            ax = fig.add_subplot(2, cols, cols + 3 + k, projection="3d")
            mesh = occupancy_to_mesh(grid.occupancy)
            draw_mesh(ax, mesh.vertices, mesh.faces, color=np.array(BOX_COLOURS[k % 3]) / 255)
            ax.set_title(label, fontsize=7)
        fig.suptitle(f"{sample.name}  seed {meta['seed']}  split {meta.get('split')}", fontsize=9)
    return out


def dataset_sheet(dataset: str | Path, out: str | Path | None = None, *, n: int = 16, seed: int = 0,
                  columns: int = 4) -> Path:
    """``mov3d view DATASET``: the middle frame of ``n`` scenes drawn at random (seeded) from a scene
    dataset, with their boxes, in a grid PNG — the variety of looks and objects at a glance."""
    from PIL import Image, ImageDraw

    from mov3d.datasets.torch_data import read_manifest, read_meta
    from mov3d.fileio import atomic_file
    from mov3d.scenes.video import VideoReader

    dataset = Path(dataset)
    manifest = read_manifest(dataset)
    if manifest.get("kind") != "scenes":
        raise MovError(f"{dataset} holds a '{manifest.get('kind')}' dataset; a grid of scenes needs a scene dataset")
    names = sorted(name for name in manifest.get("splits", {}) if (dataset / name / "meta.json").is_file())
    if not names:
        raise MovError(f"{dataset} has no finished scene yet")
    picks = sorted(np.random.default_rng(seed).choice(len(names), size=min(n, len(names)), replace=False))
    tiles = []
    for i in picks:
        sample = dataset / names[i]
        meta = read_meta(sample)
        middle = meta["n_frames"] // 2
        frame = next(rgb for f, (_, rgb) in enumerate(VideoReader(sample / "video.mp4").frames()) if f == middle)
        tile = Image.fromarray(frame)
        draw = ImageDraw.Draw(tile)
        for k, obj in enumerate(meta["objects"]):
            box = obj["boxes"][middle]
            if box[2] > box[0] and box[3] > box[1]:
                draw.rectangle(box, outline=BOX_COLOURS[k % len(BOX_COLOURS)], width=2)
        draw.text((4, 4), f"{names[i]} ({meta['split']})", fill=(255, 255, 255))
        tiles.append(tile)
    w, h = tiles[0].size
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * w, rows * h), "white")
    for k, tile in enumerate(tiles):
        sheet.paste(tile, ((k % columns) * w, (k // columns) * h))
    out = Path(out) if out else dataset / "scenes.png"
    with atomic_file(out) as tmp:
        sheet.save(tmp, format="PNG")
    return out
