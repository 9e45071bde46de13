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


THREE_VIEWS = (("front", 0.0, -90.0), ("side", 0.0, 0.0), ("top", 90.0, -90.0))


def save_three_views(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, *, title: str = "",
                     size_px: int = 300) -> Path:
    """Front, side and top views of a mesh in grid units, side by side in one PNG."""
    fig = pyplot().figure(figsize=(3 * size_px / 100, size_px / 100 + (0.3 if title else 0)), dpi=100)
    with png_figure(fig, path):
        for i, (name, elevation, azimuth) in enumerate(THREE_VIEWS):
            ax = fig.add_subplot(1, 3, i + 1, projection="3d")
            draw_mesh(ax, np.asarray(vertices, float), np.asarray(faces), elevation_deg=elevation,
                      azimuth_deg=azimuth)
            ax.set_title(name, fontsize=9)
        if title:
            fig.suptitle(title, fontsize=11)
        fig.subplots_adjust(0, 0, 1, 0.88 if title else 0.95, wspace=0)
    return Path(path)
