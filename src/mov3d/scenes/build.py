"""MuJoCo scene description (MJCF) for objects on a floor, with a fixed camera.

Each object is one free body whose frame is the object frame (origin at the centre of its voxel
grid, z up in the object's own pose). Its mass properties come from its voxels (volume × density);
it collides through a box decomposition of its occupancy (greedy merging of voxels into boxes,
computed on a 16³ max-pooled grid), which is exact for concave objects at that resolution — a
bowl catches, a bathtub holds. (The shape program's primitive parts cannot serve directly: MuJoCo
has no difference or shell, and a bowl's parts are a sphere minus a sphere.) It is drawn by its
marching-cubes mesh, which never collides.

Geom groups: 0 the floor, 1 + k the visual mesh of object k (so that each can be rendered alone),
4 the distractors (static primitives that never collide or sound), 5 the collision boxes (hidden).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mov3d.acoustics.materials import Material
from mov3d.errors import ParameterError

# Multisample anti-aliasing of offscreen frames (MuJoCo's default is 4). Off: on this CPU renderer (EGL on
# llvmpipe) it halves the time of an RGB frame (69 -> 34 ms on 3 random-look scenes, contended), and
# the frames differ only along edges (mean absolute difference 0.26 of 255 levels); generator version 6
OFFSCREEN_SAMPLES = 0
COLLISION_GROUP = 5
DISTRACTOR_GROUP = 4  # static objects that never sound
MAX_OBJECTS = 3  # object visual groups 1..3 of MuJoCo's six

# Appearance per material: rgba, specular, shininess, reflectance. Glass is see-through and polished
# metals are specular, so that sight alone is sometimes not enough (the paper's motivation).
APPEARANCE: dict[str, tuple[tuple[float, float, float, float], float, float, float]] = {
    "ceramic": ((0.92, 0.91, 0.88, 1.0), 0.6, 0.6, 0.05),
    "glass": ((0.75, 0.85, 0.9, 0.3), 0.9, 0.9, 0.2),
    "wood": ((0.6, 0.42, 0.25, 1.0), 0.1, 0.1, 0.0),
    "oak": ((0.55, 0.4, 0.22, 1.0), 0.1, 0.1, 0.0),
    "plastic": ((0.2, 0.45, 0.8, 1.0), 0.4, 0.3, 0.0),
    "polycarbonate": ((0.85, 0.85, 0.9, 0.55), 0.7, 0.7, 0.1),
    "iron": ((0.35, 0.35, 0.37, 1.0), 0.7, 0.6, 0.2),
    "steel": ((0.7, 0.72, 0.75, 1.0), 1.0, 1.0, 0.5),
    "aluminium": ((0.8, 0.81, 0.83, 1.0), 0.9, 0.8, 0.35),
    "granite": ((0.5, 0.48, 0.47, 1.0), 0.2, 0.2, 0.0),
    "marble": ((0.9, 0.9, 0.88, 1.0), 0.5, 0.6, 0.1),
    "slate": ((0.27, 0.29, 0.32, 1.0), 0.2, 0.2, 0.0),
}


def box_decomposition(occupancy: np.ndarray) -> np.ndarray:
    """Cover the occupied voxels exactly with disjoint axis-aligned boxes (greedy: grow along x,
    then y, then z).

    Returns:
        int array (B, 6): ``[i0, j0, k0, i1, j1, k1]`` voxel ranges, end exclusive.
    """
    occ = np.asarray(occupancy, dtype=bool).copy()
    n0, n1, n2 = occ.shape
    boxes = []
    for i, j, k in np.argwhere(occ):
        if not occ[i, j, k]:
            continue
        i1 = i + 1
        while i1 < n0 and occ[i1, j, k]:
            i1 += 1
        j1 = j + 1
        while j1 < n1 and occ[i:i1, j1, k].all():
            j1 += 1
        k1 = k + 1
        while k1 < n2 and occ[i:i1, j:j1, k1].all():
            k1 += 1
        occ[i:i1, j:j1, k:k1] = False
        boxes.append((i, j, k, i1, j1, k1))
    return np.array(boxes, dtype=np.int64).reshape(-1, 6)


def mass_properties(occupancy: np.ndarray, size_m: float, density_kg_m3: float) -> tuple[float, np.ndarray,
                                                                                           np.ndarray]:
    """Mass (kg), centre of mass (3,) m in the object frame, and inertia (3, 3) kg·m² about it, of
    uniform-density voxels (each a cube: its own inertia m h²/6 added to the point mass's)."""
    occ = np.asarray(occupancy, dtype=bool)
    n = occ.shape[0]
    h = size_m / n
    centres = ((np.argwhere(occ) + 0.5) / n - 0.5) * size_m
    m_voxel = density_kg_m3 * h**3
    mass = m_voxel * len(centres)
    com = centres.mean(axis=0)
    r = centres - com
    inertia = m_voxel * (np.eye(3) * (r**2).sum() - r.T @ r) + np.eye(3) * mass * h**2 / 6
    return float(mass), com, inertia


@dataclass
class BodySpec:
    """One object as MuJoCo sees it (all lengths in metres, object frame)."""

    name: str
    material: Material
    mesh_vertices: np.ndarray  # (V, 3)
    mesh_faces: np.ndarray  # (F, 3)
    boxes: np.ndarray  # (B, 6) voxel ranges on a grid of `box_res`
    box_res: int
    size_m: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    pos: np.ndarray  # initial position of the object frame, world
    quat: np.ndarray  # initial orientation (w, x, y, z)
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray


def object_body(name: str, grid, mesh, material: Material, pos, quat, linear_velocity, angular_velocity, *,
                max_faces: int = 0) -> BodySpec:
    """A :class:`BodySpec` from an object's voxel grid (mass properties; collision boxes on the grid
    max-pooled 2×2×2) and its mesh in grid units (drawn scaled to ``grid.size_m``, decimated to at
    most ``max_faces`` triangles; 0: all of them)."""
    from mov3d.shapes.decimate import decimate

    res = grid.res
    if res % 2:
        raise ParameterError(f"scene objects need an even grid resolution, got {res}")
    coarse = grid.occupancy.reshape(res // 2, 2, res // 2, 2, res // 2, 2).any(axis=(1, 3, 5))
    mass, com, inertia = mass_properties(grid.occupancy, grid.size_m, material.density_kg_m3)
    vertices, faces = decimate(mesh.vertices, mesh.faces, max_faces)
    return BodySpec(name, material, vertices * grid.size_m, faces,
                    box_decomposition(coarse), res // 2, grid.size_m, mass, com, inertia, np.asarray(pos, float),
                    np.asarray(quat, float), np.asarray(linear_velocity, float), np.asarray(angular_velocity, float))


def _fmt(values) -> str:
    """Numbers as MJCF text, 9 significant digits each (one %-format of the whole array: a mesh's thousands
    of vertices in ~half the time of formatting them one by one)."""
    flat = np.ravel(np.asarray(values, np.float64))
    return ("%.9g " * flat.size % tuple(flat.tolist()))[:-1]


@dataclass(frozen=True)
class CameraSpec:
    position: tuple[float, float, float] = (0.0, -0.85, 0.5)
    target: tuple[float, float, float] = (0.0, 0.0, 0.1)
    fovy_deg: float = 45.0


def camera_xyaxes(position, target) -> np.ndarray:
    """MJCF camera ``xyaxes`` (x right, y up in the image) looking from ``position`` at ``target``."""
    forward = np.asarray(target, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up])


def _floor_texture(look) -> str:
    if look.floor_texture == "image":
        from mov3d.scenes.look import floor_image_file

        return f'<texture name="grid" type="2d" file="{floor_image_file(look.floor_image)}"/>'
    builtin = {"checker": 'builtin="checker"', "gradient": 'builtin="gradient"', "flat": 'builtin="flat"',
               "noise": 'builtin="flat" mark="random" random="0.35"'}[look.floor_texture]
    second = look.floor_rgb2 if look.floor_texture != "noise" else look.floor_rgb1
    mark = f' markrgb="{_fmt(look.floor_rgb2)}"' if look.floor_texture == "noise" else ""
    return (f'<texture name="grid" type="2d" {builtin} rgb1="{_fmt(look.floor_rgb1)}" rgb2="{_fmt(second)}"{mark} '
            'width="256" height="256"/>')


def scene_xml(bodies: list[BodySpec], *, floor: Material, camera: CameraSpec = CameraSpec(),
              timestep: float = 0.002, width: int = 256, height: int = 256, shadows: bool = False,
              with_floor: bool = True, look=None) -> str:
    """The MJCF of a floor, lights, a camera named ``cam`` and the objects. ``look``
    (:class:`~mov3d.scenes.look.SceneLook`) sets floor, backdrop, lights, camera and the objects'
    appearance; without it, the fixed look (``camera`` and ``shadows`` then apply)."""
    from dataclasses import replace

    from mov3d.scenes.look import Light, fixed_look

    if len(bodies) > MAX_OBJECTS:
        raise ParameterError(f"at most {MAX_OBJECTS} objects per scene, got {len(bodies)}")
    if look is None:
        look = replace(fixed_look([b.material.name for b in bodies]),
                       lights=(Light((-0.4, 0.5, -1.0), 0.6, shadows=shadows),),
                       camera_position_m=tuple(camera.position), camera_target_m=tuple(camera.target),
                       fovy_deg=camera.fovy_deg)
    assets = [_floor_texture(look),
              f'<material name="floor" texture="grid" texrepeat="{look.floor_repeat:g} {look.floor_repeat:g}" '
              'specular="0.1" shininess="0.1"/>']
    if look.sky_rgb1 != (0.0, 0.0, 0.0) or look.sky_rgb2 != (0.0, 0.0, 0.0):
        assets.append(f'<texture type="skybox" builtin="gradient" rgb1="{_fmt(look.sky_rgb1)}" '
                      f'rgb2="{_fmt(look.sky_rgb2)}" width="64" height="64"/>')
    world = []
    for b, a in zip(bodies, look.objects, strict=True):
        assets.append(f'<material name="m_{b.name}" rgba="{_fmt(a.rgba)}" specular="{a.specular}" '
                      f'shininess="{a.shininess}" reflectance="{a.reflectance}"/>')
        assets.append(f'<mesh name="mesh_{b.name}" vertex="{_fmt(b.mesh_vertices)}" face="{_fmt(b.mesh_faces)}"/>')
    for k, b in enumerate(bodies):
        geoms = []
        for i0, j0, k0, i1, j1, k1 in b.boxes:
            lo = (np.array([i0, j0, k0]) / b.box_res - 0.5) * b.size_m
            hi = (np.array([i1, j1, k1]) / b.box_res - 0.5) * b.size_m
            geoms.append(f'<geom type="box" pos="{_fmt((lo + hi) / 2)}" size="{_fmt((hi - lo) / 2)}" '
                         f'group="{COLLISION_GROUP}" rgba="1 0 0 0.3" friction="0.6 0.005 0.0001"/>')
        i = b.inertia
        full = (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2])
        world.append(
            f'<body name="{b.name}" pos="{_fmt(b.pos)}" quat="{_fmt(b.quat)}">'
            f'<freejoint name="{b.name}_joint"/>'
            f'<inertial pos="{_fmt(b.com)}" mass="{b.mass:.9g}" fullinertia="{_fmt(full)}"/>'
            f'<geom name="{b.name}_visual" type="mesh" mesh="mesh_{b.name}" material="m_{b.name}" '
            f'contype="0" conaffinity="0" group="{1 + k}"/>' + "".join(geoms) + "</body>")
    floor_geom = ('<geom name="floor" type="plane" size="3 3 0.1" material="floor" group="0" '
                  'friction="0.6 0.005 0.0001"/>') if with_floor else ""
    for k, d in enumerate(look.distractors):  # drawn (group 4), never colliding, never sounding
        yaw = np.deg2rad(d.yaw_deg)
        world.append(f'<body name="distractor{k}" pos="{_fmt((*d.position, d.height_m()))}" '
                     f'quat="{_fmt((np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)))}">'
                     f'<geom type="{d.kind}" size="{_fmt([v for v in d.size if v > 0])}" rgba="{_fmt(d.rgba)}" '
                     f'contype="0" conaffinity="0" group="{DISTRACTOR_GROUP}"/></body>')
    lights = "".join(
        f'<light directional="true" pos="0 0 3" dir="{_fmt(li.direction)}" '
        f'diffuse="{_fmt(np.asarray(li.color) * li.diffuse)}" castshadow="{"true" if li.shadows else "false"}"/>'
        for li in look.lights)
    cam_pos, cam_target = look.camera_position_m, look.camera_target_m
    a, h = look.ambient, look.headlight
    return f"""<mujoco model="mov3d_scene">
  <compiler angle="radian"/>
  <option timestep="{timestep}" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <quality shadowsize="1024" offsamples="{OFFSCREEN_SAMPLES}"/>
    <headlight ambient="{a} {a} {a}" diffuse="{h} {h} {h}" specular="0.2 0.2 0.2"/>
  </visual>
  <asset>{''.join(assets)}</asset>
  <worldbody>
    {lights}
    <camera name="cam" pos="{_fmt(cam_pos)}" xyaxes="{_fmt(camera_xyaxes(cam_pos, cam_target))}"
            fovy="{look.fovy_deg}"/>
    {floor_geom}
    {''.join(world)}
  </worldbody>
</mujoco>"""
