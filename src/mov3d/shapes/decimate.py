"""Fewer triangles for drawing: quadric edge-collapse decimation (Garland & Heckbert, via the
``fast_simplification`` package).

A shape's marching-cubes surface at the data engine's ``mesh_res`` (40) has 7,000-27,000 triangles;
on a CPU renderer every pass of every frame (picture, shadow maps, segmentation, amodal masks) draws
them all. At ~2,000 a 256² frame is the same to the eye — object masks agree to IoU ≥ 0.99 — and a
scene renders ~45% faster. Only what is drawn is decimated: voxels, mass properties and collision
boxes come from the voxel grid.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from mov3d.errors import ParameterError


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` with at most about ``max_faces`` triangles (the same arrays, as float64
    and int64, when there are no more than that already). ``max_faces`` 0: unchanged."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ParameterError(f"a triangle mesh needs (V, 3) vertices and (F, 3) faces, got {vertices.shape} "
                             f"and {faces.shape}")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ParameterError("a face refers to a vertex the mesh does not have")
    if max_faces < 0 or 0 < max_faces < 12:
        raise ParameterError(f"max_faces must be 0 (keep every face) or at least 12, got {max_faces}")
    if max_faces == 0 or len(faces) <= max_faces:
        return vertices, faces
    import hashlib

    key = (hashlib.blake2b(vertices.tobytes() + faces.tobytes(), digest_size=16).digest(), len(vertices),
           int(max_faces))
    hit = _DECIMATED.get(key)
    if hit is None:
        import fast_simplification

        v, f = fast_simplification.simplify(vertices.astype(np.float32), faces.astype(np.int32),
                                            target_reduction=1.0 - max_faces / len(faces))
        hit = _DECIMATED[key] = (np.asarray(v, np.float64), np.asarray(f, np.int64))
        while len(_DECIMATED) > DECIMATED_KEPT:
            _DECIMATED.popitem(last=False)
    else:
        _DECIMATED.move_to_end(key)
    return hit[0].copy(), hit[1].copy()


DECIMATED_KEPT = 1024
"""Decimated meshes kept per process (a few dozen kB each): a synth worker drawing from a bank meets the
same shapes scene after scene, and each decimation costs ~20 ms."""
_DECIMATED: OrderedDict[tuple, tuple[np.ndarray, np.ndarray]] = OrderedDict()
