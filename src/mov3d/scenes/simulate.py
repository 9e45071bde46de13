"""Simulate a scene with MuJoCo, render its frames, and find its impacts.

Impacts: at every physics step the normal impulse of each contacting pair of bodies is summed
(``mj_contactForce`` × timestep). An impact starts when a pair's impulse jumps: the pair was not
in contact at the previous step, or its impulse is ``jump_ratio`` times the previous step's. Its
impulse is the excess over the pre-impact level summed over ``window_s`` (10 ms), its point the
force-weighted mean contact point, its normal the force-weighted mean normal. A pair is quiet for
``cooldown_s`` after an impact, so that one collision is one event. Resting contact produces a
steady impulse and no events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mov3d.errors import MovError


@dataclass
class Impact:
    """A collision, as it drives sound synthesis.

    Attributes:
        time_s: when it starts.
        body: index of the object (0..n-1), or -1 for the floor.
        other: the other body's index (-1: floor).
        point_world: (3,) contact point, metres.
        normal_world: (3,) unit normal pointing from ``other`` into ``body`` (the impulse's
            direction on ``body``).
        impulse_ns: N·s.
        point_obj, normal_obj: the same in ``body``'s own frame at the impact (None for the floor).
    """

    time_s: float
    body: int
    other: int
    point_world: np.ndarray
    normal_world: np.ndarray
    impulse_ns: float
    point_obj: np.ndarray | None = None
    normal_obj: np.ndarray | None = None


@dataclass
class Simulation:
    """Everything the sample writer needs from one simulated scene."""

    frames: np.ndarray  # (F, H, W, 3) uint8
    frame_times_s: np.ndarray  # (F,)
    segmentation: np.ndarray  # (F, H, W) int8: object index, -1 background
    solo_masks: np.ndarray  # (F, n_objects, H, W) bool: each object rendered alone (amodal)
    poses: np.ndarray  # (F, n_objects, 7): position (3) + quaternion wxyz (4) of each object frame
    impacts: list[Impact]
    camera: dict
    timings: dict = field(default_factory=dict)


def import_mujoco():
    """The ``mujoco`` module, its GL backend chosen first: MuJoCo picks it when first imported, and
    without a display EGL renders on the CPU (a user's own ``MUJOCO_GL``, e.g. osmesa, is kept).
    Set here, where MuJoCo is needed, not when mov3d is imported."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    return mujoco


_GL_CONTEXTS: dict[tuple[int, int, int, int], object] = {}


def _gl_context(width: int, height: int):
    """This process's and thread's offscreen GL context for ``width`` × ``height`` frames (made current),
    created once and kept: a new context costs ~0.3 s on the first MuJoCo render context made in it
    (EGL on the CPU), every later one ~0.02 s. None where MuJoCo has no offscreen backend."""
    import os
    import threading

    try:
        from mujoco import gl_context
    except ImportError:
        return None
    if getattr(gl_context, "GLContext", None) is None:
        return None
    key = (os.getpid(), threading.get_ident(), width, height)  # a forked child does not use its parent's
    context = _GL_CONTEXTS.get(key)
    if context is None:
        context = _GL_CONTEXTS[key] = gl_context.GLContext(width, height)
    context.make_current()
    return context


class OffscreenRenderer:
    """The part of ``mujoco.Renderer`` that scenes use (``update_scene`` with a fixed camera, ``render`` of
    the picture, ``scene``, ``height``, ``width``, ``close``), on this thread's kept GL context
    (:func:`_gl_context`) instead of a new one per renderer: each scene then makes only its own render
    context (its meshes and textures), ~0.3 s a scene less. It keeps the classic Renderer's ``_rect``,
    ``_mjr_context`` and ``_gl_context`` fields, which :class:`_FrameRenderer` reads pixels with."""

    def __init__(self, mujoco, model, height: int, width: int, max_geom: int | None = None):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise MovError(f"a {width}x{height} frame does not fit the model's offscreen buffer "
                           f"({model.vis.global_.offwidth}x{model.vis.global_.offheight}: <global offwidth offheight>)")
        self._mujoco, self._model = mujoco, model
        self.height, self.width = height, width
        self._gl_context = _gl_context(width, height)
        if self._gl_context is None:
            raise MovError("MuJoCo has no offscreen GL backend; set MUJOCO_GL=egl (or osmesa)")
        self._mjr_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50.value)  # no text drawn
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        # room for every geom of the model and MuJoCo's decor (lights, frames) beside them: a scene of 10,000
        # (mujoco.Renderer's) costs twice as long to allocate, every scene
        self.scene = mujoco.MjvScene(model=model, maxgeom=max_geom or min(10000, model.ngeom + 1000))
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rgb = np.empty((height, width, 3), np.uint8)

    def update_scene(self, data, camera: int, scene_option) -> None:
        """The scene of ``data`` seen from the model's camera ``camera`` (an id), ``scene_option``'s groups."""
        mujoco = self._mujoco
        self._camera.fixedcamid = int(camera)
        mujoco.mjv_updateScene(self._model, data, scene_option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self.scene)

    def render(self) -> np.ndarray:
        """(height, width, 3) uint8: the picture of the last ``update_scene``, top row first."""
        mujoco = self._mujoco
        self._gl_context.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._mjr_context)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr_context)
        return self._rgb[::-1].copy()  # EGL and OSMesa images are upside down

    def close(self) -> None:
        """Free this model's render context (the GL context is kept for the next scene)."""
        if self._mjr_context is not None:
            self._gl_context.make_current()
            self._mjr_context.free()
            self._mjr_context = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: GL may already be gone
            pass


def simulate(xml: str, n_objects: int, *, duration_s: float, fps: int, width: int, height: int,
             jump_ratio: float = 3.0, window_s: float = 0.01, cooldown_s: float = 0.03,
             min_impulse_ns: float = 1e-5, render: bool = True,
             velocities: list[tuple[np.ndarray, np.ndarray]] | None = None,
             camera_path: np.ndarray | None = None, exact_masks: bool = False) -> Simulation:
    """Step the scene for ``duration_s`` and render ``fps`` frames per second.

    ``velocities``: per object, the initial linear (m/s, world) and angular (rad/s, body frame)
    velocity of its free joint (MJCF has no attribute for them). ``camera_path``: (n_frames, 2, 3)
    camera position and target per frame (a moving camera; None: MJCF's camera ``cam`` stays put);
    the camera of every frame is then in ``Simulation.camera["path"]``. ``exact_masks``: render every
    object alone for its amodal mask in every frame, even where nothing occludes it (the default
    takes an unoccluded object's mask from the segmentation: the same pixels, ~3 renders a frame fewer).
    """
    import time

    mujoco = import_mujoco()

    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise MovError(f"MuJoCo rejected the scene: {exc}") from None
    data = mujoco.MjData(model)
    for k, (v, w) in enumerate(velocities or []):
        adr = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"obj{k}_joint")]
        data.qvel[adr:adr + 3] = v
        data.qvel[adr + 3:adr + 6] = w
    mujoco.mj_forward(model, data)  # poses and camera of the first frame
    dt = model.opt.timestep
    n_steps = int(round(duration_s / dt))
    n_frames = int(round(duration_s * fps))
    frame_steps = np.round(np.arange(n_frames) / fps / dt).astype(int)
    body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{k}") for k in range(n_objects)]
    body_to_obj = {b: k for k, b in enumerate(body_ids)}
    geom_obj = np.array([body_to_obj.get(int(b), -1) for b in model.geom_bodyid])  # -1: world (floor)
    codes = pair_codes(geom_obj)
    try:
        renderer = None
        if render:
            renderer = (OffscreenRenderer(mujoco, model, height, width) if _gl_context(width, height) is not None
                        else mujoco.Renderer(model, height, width))
    except mujoco.FatalError as exc:
        raise MovError(f"MuJoCo cannot render offscreen ({exc}); set MUJOCO_GL=egl (or osmesa, after "
                       "`apt-get install libosmesa6`) before anything imports mujoco") from None
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
    draw = _FrameRenderer(mujoco, model, renderer, geom_obj, n_objects, exact=exact_masks) if render else None
    frames = np.zeros((n_frames, height, width, 3), np.uint8)
    seg = np.full((n_frames, height, width), -1, np.int8)
    solo = np.zeros((n_frames, n_objects, height, width), bool)
    poses = np.zeros((n_frames, n_objects, 7))
    timings = {"simulate_s": 0.0, "render_s": 0.0, "alone_renders": 0}
    impacts: list[Impact] = []
    prev: dict[tuple[int, int], float] = {}
    open_events: dict[tuple[int, int], dict] = {}
    quiet_until: dict[tuple[int, int], float] = {}
    pyramidal = int(model.opt.cone) == int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    window_steps = max(1, int(round(window_s / dt)))
    next_frame = 0
    path: list[dict] = []
    for step in range(n_steps):  # impacts at t < duration: the audio ends there
        clock = time.perf_counter()
        if step:
            mujoco.mj_step(model, data)
        t = data.time
        now = pair_totals(model, data, codes, pyramidal)
        sums = None  # the force-weighted points and normals, summed only on a step where an impact starts
        for key, imp in now.items():
            before = prev.get(key, 0.0)
            event = open_events.get(key)
            if event is not None:  # inside an impact's window: gather its impulse
                event["impulse"] += max(imp - event["base"], 0.0)
            elif (t >= quiet_until.get(key, -1.0) and imp > min_impulse_ns
                  and (before == 0.0 or imp > jump_ratio * before)):
                sums = pair_impulses(model, data, geom_obj, pyramidal) if sums is None else sums
                _, pw, nw = sums[key]
                f_total = imp / dt
                open_events[key] = {"step": step, "time": t, "base": before, "impulse": imp - before,
                                    "point": pw / f_total, "normal": nw / max(np.linalg.norm(nw), 1e-12),
                                    "key": key, "frames": {o: (np.array(data.xpos[body_ids[o]]),
                                                              np.array(data.xmat[body_ids[o]]).reshape(3, 3))
                                                          for o in key if o >= 0}}
                quiet_until[key] = t + cooldown_s
        for key in [k for k, ev in open_events.items() if step - ev["step"] >= window_steps - 1]:
            _emit(impacts, open_events.pop(key))
        prev = now
        timings["simulate_s"] += time.perf_counter() - clock
        while next_frame < n_frames and frame_steps[next_frame] == step:
            clock = time.perf_counter()
            for k, bid in enumerate(body_ids):
                poses[next_frame, k, :3] = data.xpos[bid]
                poses[next_frame, k, 3:] = data.xquat[bid]
            if camera_path is not None:
                _place_camera(data, cam_id, *camera_path[next_frame])
                path.append(camera_parameters(model, data, cam_id, width, height))
            if draw is not None:
                draw(data, cam_id, frames, seg, solo, next_frame)
            timings["render_s"] += time.perf_counter() - clock
            next_frame += 1
    for ev in open_events.values():
        _emit(impacts, ev)
    impacts.sort(key=lambda e: (e.time_s, e.body, e.other))
    camera = camera_parameters(model, data, cam_id, width, height)
    if camera_path is not None:  # the first frame's camera, and every frame's position and rotation
        camera = {**path[0], "path": [{"position": np.round(c["position"], 6).tolist(),
                                       "R_world_to_cam": np.round(c["R_world_to_cam"], 6).tolist()} for c in path]}
    if renderer is not None:
        timings["alone_renders"] = draw.n_alone_renders
        timings["shared_renders"] = draw.n_shared_renders
        timings["masks_in_front"] = draw.n_behind
        renderer.close()
    return Simulation(frames, np.arange(n_frames) / fps, seg, solo, poses, impacts, camera, timings)


def normal_forces(data, pyramidal: bool = True, contact=None) -> np.ndarray:
    """The normal force (N) of each of ``data``'s ``ncon`` contacts, as ``mj_contactForce``'s first
    component but for all at once: with a pyramidal friction cone the sum of the contact's pyramid-edge
    forces in ``efc_force`` (2 (dim - 1) of them; one for a frictionless contact), with an elliptic cone
    the first of its rows; 0 for a contact with no constraint rows (excluded). ``contact``: ``data.contact``
    where the caller has it already."""
    n = data.ncon
    if n == 0:
        return np.zeros(0)
    con = data.contact if contact is None else contact
    adr = np.asarray(con.efc_address, np.int64)[:n]
    dim = np.asarray(con.dim, np.int64)[:n]
    force = np.asarray(data.efc_force)
    if pyramidal and adr.min() >= 0 and (dim == dim[0]).all():  # the usual step: all with rows, of one cone
        d = int(dim[0])
        edges = 1 if d == 1 else 2 * (d - 1)
        return force[adr] if edges == 1 else force[adr[:, None] + np.arange(edges)].sum(axis=1)
    out = np.zeros(n)
    live = adr >= 0
    if not pyramidal:
        out[live] = force[adr[live]]
        return out
    count = np.where(dim == 1, 1, 2 * (dim - 1))[live]
    first = np.cumsum(count) - count
    rows = np.repeat(adr[live], count) + (np.arange(count.sum()) - np.repeat(first, count))
    out[live] = np.add.reduceat(force[rows], first) if len(rows) else 0.0
    return out


def pair_codes(geom_obj: np.ndarray) -> np.ndarray:
    """(ngeom, ngeom) table of the code of the pair of bodies two geoms belong to, for
    :func:`pair_totals`: ``(lo + 1) * m + (hi + 1)`` with ``lo < hi`` their object indices (-1 the world)
    and ``m = max(geom_obj) + 2``; ``m * m`` where both are of one body (a contact that is left out)."""
    geom_obj = np.asarray(geom_obj, np.int64)
    m = int(geom_obj.max()) + 2
    code = (np.minimum.outer(geom_obj, geom_obj) + 1) * m + np.maximum.outer(geom_obj, geom_obj) + 1
    code[geom_obj[:, None] == geom_obj[None, :]] = m * m
    return code.astype(np.intp)


def pair_totals(model, data, codes: np.ndarray, pyramidal: bool = True) -> dict[tuple[int, int], float]:
    """This step's normal impulse (N·s) between each touching pair of bodies ``(a, b)``, a < b: the first
    entry of :func:`pair_impulses`' values alone, in a few array operations (``codes``: :func:`pair_codes`
    of the model's geoms) — the per-step test of impact tracking, ~4× cheaper than the full sums."""
    n = data.ncon
    if n == 0:
        return {}
    con = data.contact
    geoms = np.asarray(con.geom)[:n]
    dump = int(codes[0, 0])  # a geom and itself: one body, m * m
    m = math.isqrt(dump)
    fn = np.maximum(normal_forces(data, pyramidal, con), 0.0)  # a contact pushing nothing adds nothing
    impulse = np.bincount(codes[geoms[:, 0], geoms[:, 1]], weights=fn, minlength=dump + 1)
    dt = model.opt.timestep
    return {(c // m - 1, c % m - 1): float(impulse[c]) * dt for c in np.flatnonzero(impulse[:-1]).tolist()}


def pair_impulses(model, data, geom_obj: np.ndarray, pyramidal: bool = True) -> dict[tuple[int, int], list]:
    """This step's normal impulse (N·s) between each touching pair of bodies ``(a, b)``, a < b (object
    indices, -1 the world), with the force-weighted sums of its contact points and of its normals
    (pointing from ``a`` towards ``b``): ``{(a, b): [impulse, Σ f·point, Σ f·normal]}``. Contacts
    within one body are left out, and those pushing nothing."""
    n = data.ncon
    if n == 0:
        return {}
    con = data.contact
    geoms = np.asarray(con.geom, np.int64)[:n]
    a, b = geom_obj[geoms[:, 0]], geom_obj[geoms[:, 1]]
    fn = np.maximum(normal_forces(data, pyramidal, con), 0.0)
    keep = (a != b) & (fn > 0)
    if not keep.any():
        return {}
    a, b, fn = a[keep], b[keep], fn[keep]
    pos = np.asarray(con.pos)[:n][keep]
    normal = np.asarray(con.frame)[:n, :3][keep]  # from geom1 to geom2
    sign = np.where(a < b, 1.0, -1.0)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    out = {}
    dt = model.opt.timestep
    for pa, pb in sorted(set(zip(lo.tolist(), hi.tolist(), strict=True))):
        sel = (lo == pa) & (hi == pb)
        f = fn[sel]
        out[(pa, pb)] = [float(f.sum() * dt), f @ pos[sel], (f * sign[sel]) @ normal[sel]]
    return out


def _emit(impacts: list[Impact], ev: dict) -> None:
    a, b = ev["key"]  # a < b; the normal points from a to b; the impulse on b is along it
    if ev["impulse"] <= 0:
        return
    for body, other, sign in ((b, a, 1.0), (a, b, -1.0)):
        normal = sign * ev["normal"]
        p_obj = n_obj = None
        if body >= 0:
            pos, rot = ev["frames"][body]
            p_obj, n_obj = rot.T @ (ev["point"] - pos), rot.T @ normal
        impacts.append(Impact(float(ev["time"]), body, other, ev["point"].copy(), normal, float(ev["impulse"]),
                              p_obj, n_obj))


def picture_option(mujoco):
    """The scene option of a scene's picture: every group but the collision boxes — the floor (0), the
    objects (1-3) and distractors (4). MuJoCo shows only groups 0-2 by default, which hid every scene's
    third object."""
    from mov3d.scenes.build import COLLISION_GROUP

    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[:COLLISION_GROUP] = 1
    return option


class _FrameRenderer:
    """Renders one frame's picture, segmentation and amodal masks.

    The picture shows every group but the collision boxes. The segmentation leaves the floor out:
    nothing an object does puts part of it under the floor but contact penetration (< 1 mm), so
    a floor pixel is background either way, and the pass is 2-3× cheaper without the full-frame
    plane. An object's amodal mask is its pixels in a render of it alone. Two exact shortcuts avoid most
    of those renders (``exact=True`` renders every object alone anyway; the two agree — tests/test_scenes.py):

    - the object's *reach*: the convex hull of its drawn vertices projected with this frame's camera, filled
      in software and grown by 2 px (more than the rasteriser's sub-pixel rules can differ by). Where no other geom's
      pixel of the segmentation lies in its reach, nothing occludes it, and a render of it alone would
      show exactly its pixels in the segmentation (same geometry, same camera): they are taken from there;
    - the objects that remain are rendered together wherever their reaches do not overlap (a greedy
      grouping): in such a pass each one's pixels are the pixels it alone would give, since no other
      member can reach them.
    """

    PAD = 2

    def __init__(self, mujoco, model, renderer, geom_obj: np.ndarray, n_objects: int, *, exact: bool = False):
        from mov3d.scenes.build import COLLISION_GROUP

        self.mujoco, self.model, self.renderer = mujoco, model, renderer
        self.geom_obj, self.n_objects, self.exact = geom_obj, n_objects, exact
        self.picture = picture_option(mujoco)
        self.segment_option = mujoco.MjvOption()
        self.segment_option.geomgroup[:] = 0
        self.segment_option.geomgroup[1:COLLISION_GROUP] = 1
        fields = ("_rect", "_mjr_context", "_gl_context")  # MuJoCo's classic Renderer's; else render() is used
        self.raw = (renderer is not None and all(hasattr(renderer, a) for a in fields)
                    and renderer._gl_context is not None)
        self._rgb = np.empty((renderer.height, renderer.width, 3), np.uint8) if renderer is not None else None
        self.passes: dict[tuple[int, ...], object] = {}
        # each object's drawn mesh geoms and their vertices (in the geom's frame, as MuJoCo stores them)
        self.meshes = []
        for k in range(n_objects):
            ids = [g for g in range(model.ngeom) if geom_obj[g] == k and model.geom_group[g] == 1 + k]
            if ids and all(model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH for g in ids):
                parts = []
                for g in ids:
                    m = model.geom_dataid[g]
                    start, count = model.mesh_vertadr[m], model.mesh_vertnum[m]
                    parts.append((g, np.asarray(model.mesh_vert[start:start + count], float)))
                self.meshes.append(parts)
            else:  # another kind of geom: always rendered alone
                self.meshes.append([])
        self.object_geoms = [np.flatnonzero((geom_obj == k) & (model.geom_group == 1 + k)) for k in range(n_objects)]
        drawn = (model.geom_group >= 1) & (model.geom_group < COLLISION_GROUP)  # what the segmentation shows
        self.other_geoms = np.flatnonzero((geom_obj < 0) & drawn)
        self._cam: dict[int, np.ndarray | None] = {}
        self.n_alone_renders = 0  # renders for amodal masks, shared or not
        self.n_behind = 0  # objects whose reach holds other pixels, all of them behind it: no render
        self.n_shared_renders = 0  # of them, renders of two or more objects at once

    def _option(self, members: tuple[int, ...]):
        """The scene option that shows only the objects ``members`` (made once per set)."""
        if members not in self.passes:
            only = self.mujoco.MjvOption()
            only.geomgroup[:] = 0
            for k in members:
                only.geomgroup[1 + k] = 1
            self.passes[members] = only
        return self.passes[members]

    def _camera_points(self, data, camera: dict, k: int) -> np.ndarray | None:
        """Object ``k``'s drawn vertices in this frame's camera coordinates (z: depth along the optical
        axis), made once a frame (:meth:`__call__` empties ``self._cam``); None where it is not all meshes."""
        if k not in self._cam:
            if not self.meshes[k]:
                self._cam[k] = None
            else:
                R, t = np.asarray(camera["R_world_to_cam"]), np.asarray(camera["t_world_to_cam"])
                pts = np.concatenate([np.asarray(data.geom_xpos[g])
                                      + verts @ np.asarray(data.geom_xmat[g]).reshape(3, 3).T
                                      for g, verts in self.meshes[k]])
                self._cam[k] = pts @ R.T + t
        return self._cam[k]

    def _nearest(self, data, camera: dict, who: int) -> float:
        """A lower bound of the depth of anything ``who`` draws (an object's index, or -2: every geom of no
        object that the segmentation shows, the distractors): its nearest vertex for an object of meshes, else
        the nearest point of each geom's bounding sphere (MuJoCo's ``geom_rbound``)."""
        if who >= 0:
            cam = self._camera_points(data, camera, who)
            if cam is not None:
                return float(cam[:, 2].min())
            geoms = self.object_geoms[who]
        else:
            geoms = self.other_geoms
        if not len(geoms):
            return np.inf
        R, t = np.asarray(camera["R_world_to_cam"]), np.asarray(camera["t_world_to_cam"])
        centre = np.asarray(data.geom_xpos[geoms]) @ R[2] + t[2]
        return float((centre - self.model.geom_rbound[geoms]).min())

    def _reach(self, data, camera: dict, k: int, found: np.ndarray, is_geom: np.ndarray):
        """Object ``k``'s reach ``(y0, y1, x0, x1, mask)`` and whether it may be covered: whether another
        geom's pixel of the segmentation (``found``, ``is_geom``) lies in it that is not wholly behind the
        object. The reach: the pixel box around its projected vertices grown by ``PAD`` and clipped to the
        frame, and in it their convex hull grown by ``PAD`` (a superset of every pixel the object can cover),
        filled only where the box holds another geom's pixel. A geom whose nearest point lies deeper than the
        object's farthest vertex cannot hide any of it (along a ray through the camera centre depth only
        grows), so then the object is not covered. Where the reach is not needed (nothing else in the box, or
        the box off the frame: an empty box) it is the box alone, its mask None; it is None where it cannot be
        drawn (a vertex behind the camera, or the object not all meshes: covered then). The object's pixels
        lie in its box either way."""
        import cv2

        cam = self._camera_points(data, camera, k)
        if cam is None:
            return None, True
        depth = cam[:, 2]
        if (depth <= 1e-6).any():
            return None, True
        uv = np.stack([camera["cx"] + camera["fx"] * cam[:, 0] / depth,
                       camera["cy"] + camera["fy"] * cam[:, 1] / depth], axis=1)
        pad = self.PAD
        x0, y0 = (int(np.floor(c)) - pad for c in uv.min(0))
        x1, y1 = (int(np.ceil(c)) + pad for c in uv.max(0))
        y0, y1, x0, x1 = max(y0, 0), min(y1, camera["height"]), max(x0, 0), min(x1, camera["width"])
        if y1 <= y0 or x1 <= x0:  # wholly outside the frame: nothing to render
            return (0, 0, 0, 0, None), False
        box = found[y0:y1, x0:x1]
        others = is_geom[y0:y1, x0:x1] & (box != k)
        if not others.any():
            return (y0, y1, x0, x1, None), False
        # pixel (i, j) covers [j, j+1) × [i, i+1) here (cx = width / 2); OpenCV draws with centres on integers
        shift = 4
        hull = cv2.convexHull(np.round((uv - [x0, y0] - 0.5) * (1 << shift)).astype(np.int32))
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=shift)
        mask = cv2.dilate(mask, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)).astype(bool)
        inside = others & mask
        if not inside.any():
            return (y0, y1, x0, x1, mask), False
        farthest = float(depth.max())
        if all(self._nearest(data, camera, int(who)) > farthest for who in np.unique(box[inside])):
            self.n_behind += 1
            return (y0, y1, x0, x1, mask), False
        return (y0, y1, x0, x1, mask), True

    def segment(self, data, cam_id: int, option, *, raw: bool | None = None) -> np.ndarray:
        """(H, W) int16 of a segmentation render of ``option``'s groups: per pixel the object's index, -2 for
        a geom of no object (a distractor, the floor), -1 for none. ``raw`` (default: where this MuJoCo's
        renderer has the fields) renders and reads the pixels with ``mjr_render``/``mjr_readPixels`` and
        maps segmentation ids to objects with one lookup, instead of ``Renderer.render``'s conversion to
        (id, type) pairs first (~1.4 ms of a 2 ms pass at 256²); the two give the same (tested)."""
        mujoco, renderer = self.mujoco, self.renderer
        renderer.update_scene(data, camera=cam_id, scene_option=option)
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        if not (self.raw if raw is None else raw):
            renderer.enable_segmentation_rendering()
            try:
                ids = renderer.render()
            finally:
                renderer.disable_segmentation_rendering()
            geom = np.clip(ids[..., 0], 0, len(self.geom_obj) - 1)
            owner = np.where(self.geom_obj[geom] >= 0, self.geom_obj[geom], -2)
            return np.where((ids[..., 1] == geom_type) & (ids[..., 0] >= 0), owner, -1).astype(np.int16)
        scene = renderer.scene
        flags = scene.flags
        keys = (int(mujoco.mjtRndFlag.mjRND_SEGMENT), int(mujoco.mjtRndFlag.mjRND_IDCOLOR))
        before = [flags[k] for k in keys]
        for k in keys:
            flags[k] = 1
        try:
            renderer._gl_context.make_current()
            mujoco.mjr_render(renderer._rect, scene, renderer._mjr_context)
            mujoco.mjr_readPixels(self._rgb, None, renderer._rect, renderer._mjr_context)
        finally:
            for k, v in zip(keys, before, strict=True):
                flags[k] = v
        lut = np.full(max(scene.ngeom + 2, 256), -1, np.int16)
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.segid >= 0 and g.objtype == geom_type and 0 <= g.objid < len(self.geom_obj):
                lut[g.segid + 1] = self.geom_obj[g.objid] if self.geom_obj[g.objid] >= 0 else -2
        if scene.ngeom + 1 < 256:  # every id (segid + 1, 0: nothing) lies in the red byte; green and blue are 0
            return lut[self._rgb[..., 0]][::-1]  # EGL and OSMesa images are upside down
        rgb = self._rgb.astype(np.int32)
        segid = rgb[..., 0] | (rgb[..., 1] << 8) | (rgb[..., 2] << 16)
        return lut[np.minimum(segid, scene.ngeom + 1)][::-1]

    def __call__(self, data, cam_id: int, frames, seg, solo, f: int) -> None:
        renderer = self.renderer
        renderer.update_scene(data, camera=cam_id, scene_option=self.picture)
        frames[f] = renderer.render()
        found = self.segment(data, cam_id, self.segment_option)
        is_geom = found != -1
        owner = np.maximum(found, -1)
        seg[f] = owner
        height, width = owner.shape
        camera = None if self.exact else camera_parameters(self.model, data, cam_id, width, height)
        self._cam = {}
        pending: list[tuple[int, object]] = []  # (object, its reach or None)
        for k in range(self.n_objects):
            reach, covered = (None, True) if self.exact else self._reach(data, camera, k, found, is_geom)
            if not covered:  # nothing in front of it: alone it would look the same (and all of it in its box)
                y0, y1, x0, x1, _ = reach
                solo[f, k, y0:y1, x0:x1] = owner[y0:y1, x0:x1] == k
                continue
            pending.append((k, reach))
        # objects whose reaches are pairwise apart share a pass; one without a reach is rendered alone
        groups: list[list[tuple[int, object]]] = []
        for k, reach in pending:
            for group in groups if reach is not None else []:
                if all(r is not None and _apart(reach, r) for _, r in group):
                    group.append((k, reach))
                    break
            else:
                groups.append([(k, reach)])
        for group in groups:
            members = tuple(k for k, _ in group)
            who = self.segment(data, cam_id, self._option(members))
            for k, reach in group:  # solo starts all False: only the reach's box can hold the object
                if reach is None:
                    solo[f, k] = who == k
                else:
                    y0, y1, x0, x1, _ = reach
                    solo[f, k, y0:y1, x0:x1] = who[y0:y1, x0:x1] == k
            if len(members) > 1:
                self.n_shared_renders += 1
            self.n_alone_renders += 1


def _apart(a, b) -> bool:
    """Whether two reaches ``(y0, y1, x0, x1, mask)`` share no pixel."""
    ay0, ay1, ax0, ax1, am = a
    by0, by1, bx0, bx1, bm = b
    y0, y1, x0, x1 = max(ay0, by0), min(ay1, by1), max(ax0, bx0), min(ax1, bx1)
    if y1 <= y0 or x1 <= x0:
        return True
    return not (am[y0 - ay0:y1 - ay0, x0 - ax0:x1 - ax0] & bm[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0]).any()


def _place_camera(data, cam_id: int, position, target) -> None:
    """Point camera ``cam_id`` from ``position`` at ``target`` (z up) for the next render: MuJoCo
    recomputes ``cam_xpos``/``cam_xmat`` from the model at every step, so setting them here moves the
    camera for this frame only."""
    from mov3d.scenes.build import camera_xyaxes

    xy = np.asarray(camera_xyaxes(position, target), float).reshape(2, 3)
    z = np.cross(xy[0], xy[1])
    data.cam_xpos[cam_id] = position
    data.cam_xmat[cam_id] = np.stack([xy[0], xy[1], z], axis=1).reshape(-1)  # columns: camera x, y, z


def camera_parameters(model, data, cam_id: int, width: int, height: int) -> dict:
    """Pinhole intrinsics (pixels) and extrinsics (world→camera) of MuJoCo camera ``cam_id``.

    MuJoCo cameras look along their -z axis with +y up; the returned ``R_world_to_cam`` maps to
    OpenCV's convention (x right, y down, z forward).
    """
    fovy = np.deg2rad(model.cam_fovy[cam_id])
    f = 0.5 * height / np.tan(fovy / 2)
    pos = np.array(data.cam_xpos[cam_id])
    r_cam_to_world = np.array(data.cam_xmat[cam_id]).reshape(3, 3)  # columns: camera x, y, z in world
    flip = np.diag([1.0, -1.0, -1.0])  # MuJoCo (x right, y up, looking -z) -> OpenCV
    r = flip @ r_cam_to_world.T
    return {"width": width, "height": height, "fx": f, "fy": f, "cx": width / 2, "cy": height / 2,
            "fovy_deg": float(model.cam_fovy[cam_id]), "position": pos.tolist(),
            "R_world_to_cam": r.tolist(), "t_world_to_cam": (-r @ pos).tolist()}


def boxes_from_masks(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tight pixel boxes ``[x0, y0, x1, y1]`` (x1, y1 exclusive) of boolean masks (..., H, W), and
    whether each mask is non-empty. Empty masks give ``[0, 0, 0, 0]``."""
    rows = masks.any(axis=-1)
    cols = masks.any(axis=-2)
    present = rows.any(axis=-1)
    h, w = masks.shape[-2:]
    y0 = np.argmax(rows, axis=-1)
    y1 = h - np.argmax(rows[..., ::-1], axis=-1)
    x0 = np.argmax(cols, axis=-1)
    x1 = w - np.argmax(cols[..., ::-1], axis=-1)
    boxes = np.stack([x0, y0, x1, y1], axis=-1)
    return np.where(present[..., None], boxes, 0), present
