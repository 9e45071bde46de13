"""Voxelizing a ~30k-face closed mesh at 32³ and 64³: mov3d's ray-parity voxelizer against
trimesh's ``mesh.voxelized(pitch).fill()`` in the same run.

Reported per resolution: best-of-N seconds for each, the time ratio (mov3d / trimesh), the IoU
between the two grids, and each grid's IoU against the exact occupancy of the signed-distance
program the mesh was made from (the ground truth both approximate).
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks import best_of


def trimesh_grid(mesh, res: int) -> np.ndarray:
    """trimesh's surface voxelization + fill, binned into mov3d's grid over [-0.5, 0.5]³."""
    from mov3d.shapes.grid import point_to_index

    # trimesh centres voxels on multiples of the pitch; shift by half a pitch so that its centres
    # coincide with mov3d's ((i + 0.5) / res - 0.5) and the two grids compare cell for cell.
    pitch = 1.0 / res
    shifted = mesh.copy()
    shifted.apply_translation([-pitch / 2] * 3)
    vg = shifted.voxelized(pitch=pitch).fill()
    idx = point_to_index(vg.points + pitch / 2, res)
    idx = idx[np.all((idx >= 0) & (idx < res), axis=1)]
    occ = np.zeros((res, res, res), dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return occ


def run(argv: list[str]) -> dict:
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.shapes.categories import make_shape
    from mov3d.shapes.voxelize import voxelize_mesh, voxelize_sdf

    parser = argparse.ArgumentParser(prog="python -m benchmarks voxelize", description=__doc__)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--category", default="mug")
    parser.add_argument("--target-faces", type=int, default=30000)
    parser.add_argument("--meshes", default=None,
                        help="a folder of mesh files made elsewhere: each voxelized at 32³ by mov3d's auto rule "
                             "and by trimesh's voxelized().fill(), with their IoU (instead of the timing run)")
    args = parser.parse_args(argv)
    if args.meshes:
        return foreign_meshes(args.meshes)

    shape = make_shape(args.category, 0)
    mesh_res = 48
    mesh = shape.mesh(mesh_res)
    while len(mesh.faces) < args.target_faces * 0.9 and mesh_res < 256:  # grow to ~target faces
        mesh_res = int(mesh_res * np.sqrt(args.target_faces / len(mesh.faces)) + 1)
        mesh = shape.mesh(mesh_res)
    out = {"benchmark": "voxelize", "mesh": {"category": args.category, "faces": int(len(mesh.faces)),
                                             "watertight": bool(mesh.is_watertight)}, "results": []}
    for res in (32, 64):
        t_ours, ours = best_of(lambda r=res: voxelize_mesh(mesh, r), args.repeat)
        t_tm, theirs = best_of(lambda r=res: trimesh_grid(mesh, r), args.repeat)
        truth = voxelize_sdf(shape.sdf, res)
        out["results"].append({
            "res": res,
            "mov3d_s": round(t_ours, 4),
            "trimesh_voxelized_fill_s": round(t_tm, 4),
            "time_ratio_mov3d_over_trimesh": round(t_ours / t_tm, 3),
            "iou_mov3d_vs_trimesh": round(float(voxel_iou(ours, theirs)[0, 0]), 4),
            "iou_mov3d_vs_sdf_truth": round(float(voxel_iou(ours, truth)[0, 0]), 4),
            "iou_trimesh_vs_sdf_truth": round(float(voxel_iou(theirs, truth)[0, 0]), 4),
        })
    return out


def foreign_meshes(folder: str, res: int = 32) -> dict:
    """mov3d's ``auto`` voxelizer against trimesh's on meshes nobody here made (closed or not)."""
    import time

    from mov3d.datasets.bank import mesh_files
    from mov3d.errors import MovError
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.shapes.io import load_mesh
    from mov3d.shapes.voxelize import normalize_mesh, voxelize_mesh

    rows = []
    for path in mesh_files([folder]):
        row = {"mesh": path.rsplit("/", 1)[-1]}
        try:
            mesh = normalize_mesh(load_mesh(path))
        except MovError as exc:
            rows.append({**row, "refused": str(exc)[:120]})
            continue
        start = time.perf_counter()
        ours = voxelize_mesh(mesh, res)
        seconds = time.perf_counter() - start
        theirs = trimesh_grid(mesh, res)
        row.update(faces=int(len(mesh.faces)), watertight=bool(mesh.is_watertight), mov3d_voxels=int(ours.sum()),
                   trimesh_voxels=int(theirs.sum()), iou=round(float(voxel_iou(ours, theirs)[0, 0]), 4),
                   mov3d_s=round(seconds, 3))
        rows.append(row)
    done = [r for r in rows if "iou" in r]
    ious = np.array([r["iou"] for r in done])
    return {"benchmark": "voxelize foreign meshes", "folder": folder, "res": res, "meshes": len(rows),
            "refused": len(rows) - len(done), "open_meshes": sum(not r["watertight"] for r in done),
            "empty_mov3d": sum(r["mov3d_voxels"] == 0 for r in done),
            "iou_median": round(float(np.median(ious)), 4) if len(ious) else None,
            "iou_p10": round(float(np.percentile(ious, 10)), 4) if len(ious) else None, "rows": rows}
