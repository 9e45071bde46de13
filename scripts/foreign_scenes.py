"""Test videos that no part of mov3d made: another physics engine and another renderer.

Objects that ship with pybullet (``pybullet_data``: a duck, a teddy, a soccer ball, a mug, Lego and Jenga
bricks, toy blocks, 1,000 random meshes) fall and tumble on pybullet's floor, simulated by Bullet and drawn
by pybullet's software renderer (TinyRenderer: no anti-aliasing, its own shading and shadows), never by
MuJoCo; floors are pybullet's own textures and plain colours, a backdrop wall in some, lights and cameras
drawn from ranges wider than mov3d's, some cameras orbit or shake, a third of the videos are 25 fps and the
soundtrack is 48 kHz. Impact sounds are a few damped sinusoids per object (not mov3d's modal solver)
struck at each new contact Bullet reports, louder for a faster impact. Some scenes hold a static
distractor that never moves nor sounds.

Each scene is written in mov3d's scene layout so that ``python -m benchmarks tracking`` scores any tracker
on it: ``video.mp4`` (H.264 + AAC) and ``meta.json`` (per sounding object its visible box in every frame,
from Bullet's segmentation, its position and its impacts; the camera's path; the distractors apart), and a
``manifest.json`` that puts every scene in ``test``. There are no voxels: this set measures tracking and
counting objects, not shape.

    python scripts/foreign_scenes.py --out DIR [--n 24] [--seed 0] [--size 256]

Needs ``pip install pybullet==3.2.7`` (``scripts/make_foreign_videos.sh`` installs it). Resumable: a
scene already on disk is kept; each is written to a temporary folder and renamed whole. Deterministic
for a seed (Bullet in DIRECT mode, TinyRenderer on the CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

GENERATOR = "pybullet-tinyrenderer-2"
PHYSICS_HZ = 240

# (urdf in pybullet_data, scale range, whether to recolour it: the textured ones keep their texture); the scales
# put the largest side at ~0.08-0.3 m (mov3d's own objects: 0.12-0.3 m)
CATALOGUE = [
    ("duck_vhacd.urdf", (1.2, 2.4), False),
    ("teddy_vhacd.urdf", (1.2, 2.2), False),
    ("soccerball.urdf", (0.1, 0.25), False),
    ("objects/mug.urdf", (1.0, 1.8), True),
    ("lego/lego.urdf", (2.5, 5.0), True),
    ("jenga/jenga.urdf", (1.0, 2.0), False),
    ("cube_small.urdf", (1.8, 4.5), True),
    ("sphere2red.urdf", (0.1, 0.22), True),
    ("toys/concave_box.obj", (0.1, 0.25), True),
    ("torus/torus_textured.obj", (0.08, 0.22), False),  # an OBJ: the range is its largest side in metres
    ("toys/cylinder.obj", (0.08, 0.22), True),
    ("toys/prism.obj", (0.08, 0.22), True),
    ("random_urdfs", (1.2, 3.0), True),  # one of random_urdfs/000-999
]
FLOOR_TEXTURES = ["checker_blue.png", "checker_grid.jpg", "checker_huge.gif", "tex256.png", "uvmap.png",
                  "jenga/jenga.png", "cube.png"]


def _load(p, client, data: Path, urdf: str, scale: float, pos, orn, fixed: bool = False) -> int:
    """A body from a URDF (``globalScaling``) or, for an OBJ, a convex body ``scale`` metres on its
    largest side."""
    if not urdf.endswith(".obj"):
        return p.loadURDF(urdf, pos, orn, globalScaling=scale, useFixedBase=fixed, physicsClientId=client)
    verts = np.array([line.split()[1:4] for line in (data / urdf).read_text().splitlines()
                      if line.startswith("v ")], float)
    s = scale / float(np.ptp(verts, axis=0).max())
    shift = (-(verts.min(0) + verts.max(0)) / 2 * s).tolist()  # the body's origin at the mesh's centre
    col = p.createCollisionShape(p.GEOM_MESH, fileName=str(data / urdf), meshScale=[s] * 3,
                                 collisionFramePosition=shift, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_MESH, fileName=str(data / urdf), meshScale=[s] * 3,
                              visualFramePosition=shift, physicsClientId=client)
    return p.createMultiBody(0.0 if fixed else 0.1 * (scale / 0.1) ** 3, col, vis, pos, orn,
                             physicsClientId=client)


def _draw_entry(rng: np.random.Generator) -> tuple[str, tuple[float, float], bool]:
    """One CATALOGUE entry, ``random_urdfs`` resolved to one of its 1,000 meshes."""
    urdf, scale_range, recolour = CATALOGUE[int(rng.integers(len(CATALOGUE)))]
    if urdf == "random_urdfs":
        j = int(rng.integers(1000))
        urdf = f"random_urdfs/{j:03d}/{j:03d}.urdf"
    return urdf, scale_range, recolour


def _boxes(seg: np.ndarray, uid: int) -> list[int]:
    """Tight pixel box [x0, y0, x1, y1] (x1, y1 exclusive) of the pixels showing body ``uid``, zeros if none."""
    ys, xs = np.nonzero(seg == uid)
    if not len(xs):
        return [0, 0, 0, 0]
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]


def _modes(rng: np.random.Generator, size_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A few damped sinusoids for one object: smaller objects ring higher."""
    k = int(rng.integers(3, 8))
    f0 = rng.uniform(300.0, 1500.0) * (0.15 / max(size_m, 0.03)) ** 0.7
    freqs = np.clip(f0 * np.sort(np.concatenate([[1.0], rng.uniform(1.3, 6.0, k - 1)])), 80.0, 16000.0)
    damping = rng.uniform(4.0, 60.0) * (1 + 0.3 * np.arange(k))
    gains = rng.uniform(0.3, 1.0, k) / (1 + np.arange(k))
    return freqs, damping, gains


def _strike(audio: np.ndarray, sr: int, t: float, amplitude: float, modes, rng) -> None:
    freqs, damping, gains = modes
    start = int(round(t * sr))
    n = min(len(audio) - start, int(sr * 1.0))
    if n <= 0:
        return
    tt = np.arange(n) / sr
    ring = (gains[:, None] * np.exp(-damping[:, None] * tt) * np.sin(2 * np.pi * freqs[:, None] * tt
                                                                     + rng.uniform(0, 2 * np.pi, (len(freqs), 1))))
    click = np.hanning(max(int(sr * rng.uniform(0.001, 0.003)), 3))  # the contact's short force pulse
    audio[start:start + n] += amplitude * np.convolve(ring.sum(0), click / click.sum())[:n]


def make_scene(out: Path, seed: int, index: int, size: int = 256, duration_s: float = 3.0) -> dict:
    """Simulate, render and write one scene to ``out`` (a new folder); returns its meta."""
    import pybullet as p
    import pybullet_data

    from mov3d.scenes.video import write_video

    rng = np.random.default_rng([seed, index])
    data = Path(pybullet_data.getDataPath())
    client = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(str(data), physicsClientId=client)
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=client)
        floor = p.loadURDF("plane.urdf", physicsClientId=client)
        p.changeDynamics(floor, -1, restitution=0.5, physicsClientId=client)
        look: dict = {}
        choice = rng.integers(0, 3)  # pybullet's own floor, another of its textures, or a plain colour
        if choice == 1:
            tex = str(rng.choice(FLOOR_TEXTURES))
            p.changeVisualShape(floor, -1, textureUniqueId=p.loadTexture(str(data / tex), physicsClientId=client),
                                rgbaColor=[*rng.uniform(0.6, 1.0, 3), 1], physicsClientId=client)
            look["floor"] = tex
        elif choice == 2:
            colour = [*rng.uniform(0.1, 0.9, 3), 1]
            p.changeVisualShape(floor, -1, textureUniqueId=-1, rgbaColor=colour, physicsClientId=client)
            look["floor"] = "plain " + ",".join(f"{c:.2f}" for c in colour[:3])
        else:
            look["floor"] = "plane.urdf"
        yaw0 = float(rng.uniform(-180, 180))
        if rng.random() < 0.4:  # a backdrop wall behind the scene, seen from the camera
            wall_d = 1.2
            ang = np.deg2rad(yaw0 + 90)  # pybullet's camera yaw 0 looks along +y
            shape = p.createVisualShape(p.GEOM_BOX, halfExtents=[2.0, 0.01, 1.0],
                                        rgbaColor=[*rng.uniform(0.1, 0.95, 3), 1], physicsClientId=client)
            p.createMultiBody(0, baseVisualShapeIndex=shape,
                              basePosition=[wall_d * np.cos(ang), wall_d * np.sin(ang), 1.0],
                              baseOrientation=p.getQuaternionFromEuler([0, 0, ang - np.pi / 2]),
                              physicsClientId=client)
            look["backdrop"] = "wall"
        n_obj = int(rng.integers(1, 4))
        objects, bodies = [], []
        for k in range(n_obj):
            urdf, (lo, hi), recolour = _draw_entry(rng)
            scale = float(rng.uniform(lo, hi))
            ang = rng.uniform(0, 2 * np.pi)
            r = rng.uniform(0.0, 0.18)
            pos = [r * np.cos(ang), r * np.sin(ang), float(rng.uniform(0.12, 0.45)) + 0.12 * k]
            orn = p.getQuaternionFromEuler(rng.uniform(-np.pi, np.pi, 3).tolist())
            uid = _load(p, client, data, urdf, scale, pos, orn)
            if recolour:
                p.changeVisualShape(uid, -1, rgbaColor=[*rng.uniform(0.05, 0.95, 3), 1], physicsClientId=client)
            p.changeDynamics(uid, -1, restitution=float(rng.uniform(0.1, 0.6)), physicsClientId=client)
            p.resetBaseVelocity(uid, [*rng.uniform(-0.6, 0.6, 2), float(rng.uniform(-0.5, 0.5))],
                                rng.uniform(-8, 8, 3).tolist(), physicsClientId=client)
            lo_xyz, hi_xyz = p.getAABB(uid, physicsClientId=client)
            size_m = float(np.max(np.subtract(hi_xyz, lo_xyz)))
            objects.append({"name": f"obj{k}", "source": urdf, "scale": round(scale, 3), "size_m": round(size_m, 3),
                            "boxes": [], "amodal_boxes": [], "positions": [], "impacts": []})
            bodies.append(uid)
        distractors = []
        if rng.random() < 0.4:  # a static distractor away from the drop zone: never moves, never sounds
            urdf, (lo, hi), recolour = _draw_entry(rng)
            ang = rng.uniform(0, 2 * np.pi)
            scale = float(rng.uniform(lo, hi))
            uid = _load(p, client, data, urdf, scale, [0.35 * np.cos(ang), 0.35 * np.sin(ang), 0.05], [0, 0, 0, 1],
                        fixed=True)
            distractors.append({"source": urdf, "uid": uid, "boxes": []})
        fps = int(rng.choice([30, 30, 25]))
        n_frames = int(round(duration_s * fps))
        distance = float(rng.uniform(0.7, 1.5))
        pitch = float(rng.uniform(-60, -20))
        fov = float(rng.uniform(40, 65))
        motion = str(rng.choice(["static", "static", "static", "orbit", "shake"]))
        sweep = float(rng.uniform(-35, 35))
        light = {"direction": rng.uniform([-1, -1, 0.5], [1, 1, 2.0]).round(3).tolist(),
                 "colour": rng.uniform(0.7, 1.0, 3).round(3).tolist(),
                 "ambient": round(float(rng.uniform(0.3, 0.8)), 3),
                 "diffuse": round(float(rng.uniform(0.3, 0.8)), 3), "specular": round(float(rng.uniform(0.0, 0.6)), 3),
                 "shadow": int(rng.random() < 0.6)}
        sr = 48000
        audio = np.zeros(int(duration_s * sr) + sr, np.float64)
        modes = [_modes(rng, o["size_m"]) for o in objects]
        names = {uid: o["name"] for uid, o in zip(bodies, objects, strict=True)}
        names[floor] = "floor"
        mass = {uid: p.getDynamicsInfo(uid, -1, physicsClientId=client)[0] for uid in bodies}
        dv_last: dict[tuple[int, int], float] = {}
        last_hit: dict[tuple[int, int], float] = {}
        frames = np.zeros((n_frames, size, size, 3), np.uint8)
        camera_path: list[list[float]] = []  # per frame: yaw (degrees) and the target the camera looks at
        steps = PHYSICS_HZ * duration_s
        frame_at = {int(round(f * PHYSICS_HZ / fps)): f for f in range(n_frames)}
        for step in range(int(steps)):
            if step in frame_at:
                f = frame_at[step]
                yaw = yaw0 + (sweep * f / n_frames if motion == "orbit" else 0.0)
                target = np.array([0.0, 0.0, 0.05])
                if motion == "shake":
                    target = target + rng.normal(0, 0.006, 3)
                view = p.computeViewMatrixFromYawPitchRoll(target.tolist(), distance, yaw, pitch, 0, 2)
                proj = p.computeProjectionMatrixFOV(fov, 1.0, 0.02, 20.0)
                _, _, rgb, _, seg = p.getCameraImage(
                    size, size, view, proj, renderer=p.ER_TINY_RENDERER, shadow=light["shadow"],
                    lightDirection=light["direction"], lightColor=light["colour"],
                    lightAmbientCoeff=light["ambient"], lightDiffuseCoeff=light["diffuse"],
                    lightSpecularCoeff=light["specular"], physicsClientId=client)
                frames[f] = np.asarray(rgb, np.uint8).reshape(size, size, 4)[..., :3]
                seg = np.asarray(seg).reshape(size, size)
                camera_path.append([round(yaw, 3), *np.round(target, 5).tolist()])
                for uid, o in zip(bodies, objects, strict=True):
                    o["boxes"].append(_boxes(seg, uid))
                    o["positions"].append(np.round(p.getBasePositionAndOrientation(uid, physicsClientId=client)[0],
                                                   5).tolist())
                for d in distractors:
                    d["boxes"].append(_boxes(seg, d["uid"]))
            p.stepSimulation(physicsClientId=client)
            # an impact: a pair's contact impulse this step (as a change of velocity of the lighter body) well
            # above both resting contact (g / 240 Hz = 0.04 m/s a step) and the pair's impulse a step earlier
            dv_now: dict[tuple[int, int], float] = {}
            for c in p.getContactPoints(physicsClientId=client):
                a, b = sorted((c[1], c[2]))
                if a in names or b in names:
                    m = min(mass.get(a, np.inf), mass.get(b, np.inf))
                    dv_now[(a, b)] = dv_now.get((a, b), 0.0) + c[9] / PHYSICS_HZ / m
            t = (step + 1) / PHYSICS_HZ
            for (a, b), dv in dv_now.items():
                if dv < max(0.15, 3 * dv_last.get((a, b), 0.0)) or t - last_hit.get((a, b), -1.0) < 0.03:
                    continue
                last_hit[(a, b)] = t
                for me, other in ((a, b), (b, a)):
                    if me in names and names[me] != "floor":
                        k = bodies.index(me)
                        objects[k]["impacts"].append({"time_s": round(t, 4), "other": names.get(other, "distractor"),
                                                      "delta_v_m_s": round(dv, 3)})
                        _strike(audio, sr, t, min(dv, 3.0) ** 1.2, modes[k], rng)
            dv_last = dv_now
        audio = audio[: int(duration_s * sr)]
        audio += rng.normal(0, 1e-4, len(audio))
        audio *= 0.5 / max(float(np.abs(audio).max()), 1e-9)
        if rng.random() < 0.5:  # sensor noise
            noise = rng.normal(0, rng.uniform(2, 6), frames.shape)
            frames = np.clip(frames + noise, 0, 255).astype(np.uint8)
        for o in objects:
            o["amodal_boxes"] = o["boxes"]  # visible boxes only: Bullet's segmentation gives no amodal mask
        meta = {"generator": GENERATOR, "seed": seed, "index": index, "fps": fps, "n_frames": n_frames,
                "duration_s": duration_s, "config": {"width": size, "height": size, "audio_sr": sr},
                "camera": {"distance": round(distance, 3), "yaw": round(yaw0, 2), "pitch": round(pitch, 2),
                           "fov_deg": round(fov, 2), "motion": motion, "sweep_deg": round(sweep, 2),
                           "path": camera_path},
                "light": light, "look": look, "objects": objects,
                "distractors": [{"source": d["source"], "boxes": d["boxes"]} for d in distractors]}
        part = out.with_name(out.name + ".part")
        shutil.rmtree(part, ignore_errors=True)
        part.mkdir(parents=True)
        # x264's `medium` preset where mov3d's scenes use `veryfast`: encoded as another tool would
        write_video(part / "video.mp4", frames, fps, audio.astype(np.float32), sr=sr, crf=int(rng.integers(18, 30)),
                    preset="medium")
        (part / "meta.json").write_text(json.dumps(meta))
        part.rename(out)
        return meta
    finally:
        p.disconnect(physicsClientId=client)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="the dataset folder (made, or continued)")
    parser.add_argument("--n", type=int, default=24, help="scenes (default 24)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=256, help="frame side in pixels (even)")
    args = parser.parse_args(argv)
    try:
        import pybullet  # noqa: F401
    except ImportError:
        print("this set needs pybullet: pip install pybullet==3.2.7 (scripts/make_foreign_videos.sh does)",
              file=sys.stderr)
        return 2
    if args.n < 1 or args.size < 16 or args.size % 2:
        print("--n must be >= 1 and --size even and >= 16", file=sys.stderr)
        return 2
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / "manifest.json"
    config = {"generator": GENERATOR, "seed": args.seed, "size": args.size}
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            print(f"{manifest_path} cannot be read ({exc}); use another --out", file=sys.stderr)
            return 2
        if not isinstance(old, dict) or old.get("config") != config:
            print(f"{root} holds another set ({old.get('config') if isinstance(old, dict) else old}); use another "
                  "--out", file=sys.stderr)
            return 2
    names = [f"scene_{i:05d}" for i in range(args.n)]
    from tqdm import tqdm

    for i, name in enumerate(tqdm(names, desc="foreign scenes", unit="scene")):
        if not (root / name / "meta.json").is_file():
            make_scene(root / name, args.seed, i, args.size)
    manifest = {"kind": "scenes", "n": args.n, "config": config, "protocol": "foreign",
                "splits": {name: "test" for name in names}}
    tmp = manifest_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, manifest_path)
    print(f"{args.n} scenes in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
