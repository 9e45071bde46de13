"""mov3d: 3D shape and material of sounding objects from video frames and impact sounds.

The package follows the pipeline of DESIGN.md; each stage is a subpackage:

- :mod:`mov3d.shapes`     signed-distance shapes, procedural categories, mesh/binvox IO, voxel grids
- :mod:`mov3d.acoustics`  materials, modal analysis, impact synthesis, spectrograms
- :mod:`mov3d.evaluate`   metrics (voxel IoU, ...)

Object frame (one for the whole project): the origin is the centre of the voxel grid; x, y, z run
along the grid's i, j, k axes; z is up (MuJoCo's and robotics' convention). Voxel (i, j, k) of an
N³ grid with edge ``size_m`` has its centre at ``((i + 0.5) / N - 0.5) * size_m`` along x (same for
j, k). Readers of y-up data (ShapeNet, ShapeNetVox32 binvox files) convert on read.
"""

__version__ = "0.1.0"
