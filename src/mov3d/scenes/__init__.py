"""Scenes: MuJoCo scenes of falling, colliding objects, their video, sounds and ground truth."""

import os

# MuJoCo picks its GL backend when first imported: without a display, EGL renders on the CPU
# (set MUJOCO_GL=osmesa to use OSMesa instead).
os.environ.setdefault("MUJOCO_GL", "egl")
