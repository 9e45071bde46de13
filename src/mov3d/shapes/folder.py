"""One shape as a folder a person opens: ``voxels.npz``, ``mesh.ply`` (metres), ``preview.png`` and
``shape.json`` (``mov3d shapes make``, ``mov3d demo --shapes``)."""

from __future__ import annotations

import json
from pathlib import Path


def write_shape_folder(out: Path, category: str, seed: int, res: int, *, size_m: float | None = None,
                       mesh_res: int | None = None, preview: bool = True) -> dict:
    """Write ``voxels.npz``, ``mesh.ply``, ``preview.png`` and ``shape.json`` into ``out`` atomically.

    The mesh is in metres in the object frame, like the voxels. Returns the shape's summary.
    """
    from mov3d.fileio import atomic_dir
    from mov3d.shapes.categories import make_shape
    from mov3d.shapes.grid import check_res
    from mov3d.shapes.io import save_mesh
    from mov3d.viz import save_mesh_preview

    res = check_res(res)
    shape = make_shape(category, seed)
    grid = shape.voxelize(res, size_m=size_m)
    mesh = shape.mesh(mesh_res or max(64, 2 * res))
    summary = {
        "category": shape.category, "seed": shape.seed, "res": res, "size_m": grid.size_m,
        "occupied_voxels": grid.count, "volume_m3": grid.volume_m3,
        "mesh_faces": int(len(mesh.faces)), "mesh_watertight": bool(mesh.is_watertight),
        "params": shape.params, "program": shape.sdf.describe(),
    }
    with atomic_dir(out) as tmp:
        grid.save(tmp / "voxels.npz")
        preview_title = f"{shape.category}  seed {shape.seed}  ({grid.count} voxels at {res}³)"
        if preview:
            save_mesh_preview(tmp / "preview.png", mesh.vertices, mesh.faces, title=preview_title)
        mesh_m = mesh.copy()
        mesh_m.apply_scale(grid.size_m)
        save_mesh(tmp / "mesh.ply", mesh_m)
        (tmp / "shape.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
