"""Shapes: signed-distance programs, procedural categories, mesh and binvox IO, voxel grids."""

from mov3d.shapes.categories import CATEGORIES, Shape, category_names, make_shape
from mov3d.shapes.grid import VoxelGrid
from mov3d.shapes.io import load_mesh, load_voxels, read_binvox, save_voxels, write_binvox
from mov3d.shapes.voxelize import normalize_mesh, occupancy_to_mesh, voxelize_mesh, voxelize_sdf

__all__ = [
    "CATEGORIES", "Shape", "VoxelGrid", "category_names", "load_mesh", "load_voxels", "make_shape",
    "normalize_mesh", "occupancy_to_mesh", "read_binvox", "save_voxels", "voxelize_mesh", "voxelize_sdf",
    "write_binvox",
]
