"""Pictures a person can look at: lit previews of meshes and voxel grids (PNG, via matplotlib)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from mov3d.fileio import atomic_file

# A 3/4 view from the front-left and above, in mov3d's z-up frame.
DEFAULT_ELEVATION_DEG = 25.0
DEFAULT_AZIMUTH_DEG = -55.0
_LIGHT = np.array([-0.4, -0.6, 0.7])


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def png_figure(fig, path: str | os.PathLike, *, tight: bool = False) -> Iterator:
    """Draw into ``fig`` inside the block; on leaving it the figure is written to ``path`` as PNG,
    atomically (after ``tight_layout`` when ``tight``). The figure is closed either way; if drawing
    fails, nothing is written."""
    import matplotlib.pyplot as plt

    try:
        yield fig
        if tight:
            fig.tight_layout()
        with atomic_file(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def save_figure(fig, path: str | os.PathLike, *, tight: bool = False) -> Path:
    """Write a figure as PNG atomically and close it."""
    with png_figure(fig, path, tight=tight):
        pass
    return Path(path)


def _figure(size_px: int):
    fig = pyplot().figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    return fig, fig.add_subplot(projection="3d")


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, *, color=(0.72, 0.74, 0.8),
              elevation_deg: float = DEFAULT_ELEVATION_DEG, azimuth_deg: float = DEFAULT_AZIMUTH_DEG) -> None:
    """Draw a triangle mesh with Lambert shading into a matplotlib 3D axis (grid units expected)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tri = vertices[faces]  # (F, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(norm > 0, norm, 1.0)
    light = _LIGHT / np.linalg.norm(_LIGHT)
    shade = 0.25 + 0.75 * np.clip(normals @ light, 0.0, 1.0)
    colors = np.clip(np.asarray(color)[None, :] * shade[:, None], 0, 1)
    coll = Poly3DCollection(tri, facecolors=colors, edgecolors="none", linewidths=0)
    ax.add_collection3d(coll)
    lim = 0.5
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elevation_deg, azim=azimuth_deg)
    ax.set_axis_off()


def save_mesh_preview(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, *, title: str = "",
                      size_px: int = 512, **view) -> Path:
    """Write a lit 3/4-view PNG of a mesh in grid units (the grid cube is [-0.5, 0.5]³)."""
    fig, ax = _figure(size_px)
    with png_figure(fig, path):
        draw_mesh(ax, np.asarray(vertices, float), np.asarray(faces), **view)
        if title:
            fig.suptitle(title, fontsize=11)
        fig.subplots_adjust(0, 0, 1, 0.95 if title else 1)
    return Path(path)


def save_voxel_preview(path: str | os.PathLike, occupancy: np.ndarray, *, title: str = "", size_px: int = 512,
                       **view) -> Path:
    """Write a lit 3/4-view PNG of a voxel grid (its exact cubes, via marching cubes at level 0.5)."""
    from mov3d.shapes.voxelize import occupancy_to_mesh

    mesh = occupancy_to_mesh(occupancy)
    return save_mesh_preview(path, mesh.vertices, mesh.faces, title=title, size_px=size_px, **view)


def voxel_views(occupancy: np.ndarray, *, size_px: int = 300, color=(176, 184, 205)) -> np.ndarray:
    """Front (from -y), side (from +x) and top (from +z) orthographic views of a voxel grid
    ``[i, j, k]`` = (x, y, z), depth-shaded (nearer is brighter), side by side on white: an
    (size_px, 3 * size_px, 3) uint8 image made with numpy alone (milliseconds, where drawing the
    mesh with matplotlib 3D took ~0.4 s)."""
    occ = np.asarray(occupancy, bool)
    n = occ.shape[0]
    views = []
    # (grid seen along the view axis from the near side, rows top-down, columns left to right)
    front = np.transpose(occ, (2, 1, 0))[::-1]  # [z from the top, y from the camera at -y, x]
    side = np.transpose(occ, (2, 0, 1))[::-1, ::-1]  # [z from the top, x from the camera at +x, y]
    top = np.transpose(occ, (1, 2, 0))[::-1, ::-1]  # [y from the top, z from the camera at +z, x]
    for grid in (front, side, top):
        hit = grid.any(axis=1)
        depth = np.argmax(grid, axis=1).astype(np.float64)
        shade = np.where(hit, 1.0 - 0.6 * depth / max(n - 1, 1), 0.0)
        # a little relief: darken where the depth steps (edges and creases)
        step = np.zeros_like(shade)
        step[:, 1:] = np.abs(np.diff(depth, axis=1))
        step[1:, :] = np.maximum(step[1:, :], np.abs(np.diff(depth, axis=0)))
        shade = np.where(hit, shade * np.where(step > 1, 0.8, 1.0), 0.0)
        rgb = np.where(hit[..., None], shade[..., None] * np.asarray(color, float), 255.0)
        views.append(rgb)
    image = np.concatenate(views, axis=1).astype(np.uint8)
    scale = max(1, size_px // n)
    return np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)


def save_voxel_views(path: str | os.PathLike, occupancy: np.ndarray, *, size_px: int = 300) -> Path:
    """:func:`voxel_views` as a PNG with the view names, written atomically."""
    from PIL import Image, ImageDraw

    from mov3d.fileio import atomic_file

    image = Image.fromarray(voxel_views(occupancy, size_px=size_px))
    draw = ImageDraw.Draw(image)
    w = image.width // 3
    for i, name in enumerate(("front", "side", "top")):
        draw.text((i * w + 6, 4), name, fill=(60, 60, 60))
        if i:
            draw.line([(i * w, 0), (i * w, image.height)], fill=(220, 220, 220))
    with atomic_file(path) as tmp:
        image.save(tmp, format="PNG", compress_level=1)  # ~4× faster than level 6, files ~10% larger
    return Path(path)
