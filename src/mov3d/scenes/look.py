"""How a scene looks: floor and backdrop, lights, camera, and each object's appearance — drawn at
random (seeded) so that a learned model meets many worlds, not one.

:class:`SceneLook` holds every choice and goes into ``meta.json`` whole; :func:`draw_look` draws one
from a generator; :func:`fixed_look` is the single world of datasets made before randomization
(one checkered floor, one light, one camera, each material in its own colour).

Object colour is decoupled from material: an albedo is drawn per object from the whole colour wheel
(hue uniform, saturation and value in wide ranges), whatever the material. What stays tied to the
material is what a material physically does to light: glass and polycarbonate stay see-through
(their alpha), polished metals stay specular and reflective, stone and wood stay matte — so sight
alone still cannot always name the material, and colour never does.
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass, field

import numpy as np

FLOOR_TEXTURES = ("checker", "gradient", "flat", "noise", "image")
# photographs and textures that scikit-image ships (skimage.data), used as floor images: one set for
# training data, another kept out of it for test sets unlike the training data
TRAIN_IMAGES = ("brick", "grass", "gravel", "moon", "camera")
HELD_OUT_IMAGES = ("coffee", "chelsea", "rocket", "astronaut", "coins")
# busy procedural floors (`pattern_image`): many small, saturated, sharp-edged shapes, the kind of floor a
# detector trained on calmer ones boxes as objects (another renderer's test-pattern textures did)
PATTERN_IMAGES = tuple(f"pattern-{i}" for i in range(16))
# see-through materials keep their alpha (mov3d's fixed look: 0.3 glass, 0.55 polycarbonate)
ALPHA = {"glass": (0.25, 0.4), "polycarbonate": (0.45, 0.65)}
# (specular, shininess, reflectance) ranges by how a material treats light
FINISH = {
    "metal": ((0.7, 1.0), (0.6, 1.0), (0.15, 0.5)),
    "glossy": ((0.4, 0.8), (0.4, 0.9), (0.0, 0.2)),
    "matte": ((0.0, 0.3), (0.0, 0.3), (0.0, 0.02)),
}
MATERIAL_FINISH = {"steel": "metal", "iron": "metal", "aluminium": "metal", "glass": "glossy",
                   "polycarbonate": "glossy", "ceramic": "glossy", "plastic": "glossy", "marble": "glossy",
                   "wood": "matte", "oak": "matte", "granite": "matte", "slate": "matte"}


@dataclass(frozen=True)
class Light:
    direction: tuple[float, float, float]  # where the light points (world), not normalised
    diffuse: float  # intensity, 0..1 per channel
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shadows: bool = False


@dataclass(frozen=True)
class Appearance:
    rgba: tuple[float, float, float, float]
    specular: float
    shininess: float
    reflectance: float


@dataclass(frozen=True)
class Distractor:
    """A static object that never moves and never sounds (drawn, occluding, never tracked or
    reconstructed): a MuJoCo primitive standing on the floor."""

    kind: str  # box, cylinder, sphere, capsule or ellipsoid
    size: tuple[float, float, float]  # MuJoCo's size parameters, metres (unused entries 0)
    position: tuple[float, float]  # x, y on the floor, metres
    yaw_deg: float
    rgba: tuple[float, float, float, float]

    def height_m(self) -> float:
        """How high its centre stands, so that it rests on the floor."""
        return {"box": self.size[2], "cylinder": self.size[1], "sphere": self.size[0],
                "capsule": self.size[0] + self.size[1], "ellipsoid": self.size[2]}[self.kind]


DISTRACTOR_KINDS = ("box", "cylinder", "sphere", "capsule", "ellipsoid")


def draw_distractor(rng: np.random.Generator) -> Distractor:
    """One distractor 0.3-0.8 m from the drop zone's centre (objects land within ~0.35 m), 4-15 cm."""
    kind = str(DISTRACTOR_KINDS[int(rng.integers(len(DISTRACTOR_KINDS)))])
    a, b, c = (float(v) for v in rng.uniform(0.02, 0.075, 3))
    size = {"box": (a, b, c), "cylinder": (a, b, 0.0), "sphere": (a, 0.0, 0.0), "capsule": (a, b, 0.0),
            "ellipsoid": (a, b, c)}[kind]
    radius, angle = rng.uniform(0.3, 0.8), rng.uniform(0, 2 * np.pi)
    return Distractor(kind, tuple(round(v, 4) for v in size),
                      (round(float(radius * np.cos(angle)), 4), round(float(radius * np.sin(angle)), 4)),
                      round(float(rng.uniform(0, 360)), 2), (*_rgb(rng), 1.0))


@dataclass(frozen=True)
class SceneLook:
    """Everything about a scene's look (all of it written to ``meta.json``)."""

    floor_texture: str = "checker"  # one of FLOOR_TEXTURES
    floor_rgb1: tuple[float, float, float] = (0.55, 0.55, 0.52)
    floor_rgb2: tuple[float, float, float] = (0.42, 0.42, 0.4)
    floor_repeat: float = 6.0  # texture repeats across the 6 m floor
    sky_rgb1: tuple[float, float, float] = (0.0, 0.0, 0.0)  # backdrop gradient, top
    sky_rgb2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # and bottom (black: MuJoCo's default)
    ambient: float = 0.35
    headlight: float = 0.5
    lights: tuple[Light, ...] = (Light((-0.4, 0.5, -1.0), 0.6),)
    camera_position_m: tuple[float, float, float] = (0.0, -0.85, 0.5)
    camera_target_m: tuple[float, float, float] = (0.0, 0.0, 0.1)
    fovy_deg: float = 45.0
    objects: tuple[Appearance, ...] = field(default_factory=tuple)
    floor_image: str = ""  # with floor_texture "image": a skimage.data name
    exposure: float = 1.0  # sensor: gain on the rendered frames
    blur_px: float = 0.0  # sensor: Gaussian blur sigma, pixels
    noise: float = 0.0  # sensor: Gaussian noise sigma, in [0, 1] units of the 8-bit range
    crf: int = 20  # H.264 quality of video.mp4 (higher: more compression)
    distractors: tuple[Distractor, ...] = ()
    camera_pan_deg: float = 0.0  # a slow pan: the camera swings this far around its target over the clip
    camera_shake_m: float = 0.0  # hand-held shake: smooth wobble of this amplitude (position; target a third)
    camera_shake_seed: int = 0  # the wobble's phases

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def camera_moves(self) -> bool:
        return bool(self.camera_pan_deg or self.camera_shake_m)


CAMERA_MOTIONS = ("static", "pan", "shake", "random")  # random: a third each of static, pan, shake


def camera_path(look: SceneLook, n_frames: int, fps: float) -> np.ndarray:
    """The camera's (position, target) in every frame, (n_frames, 2, 3) metres: the look's fixed
    camera, swung by ``camera_pan_deg`` about the vertical through its target (linearly, centred on
    the clip's middle) and wobbled by ``camera_shake_m`` (a sum of three sinusoids per axis between 0.5
    and 3 Hz with phases from ``camera_shake_seed``; the target moves a third as much)."""
    t = np.arange(n_frames) / float(fps)
    duration = max(t[-1], 1e-9) if n_frames else 1.0
    pos0, target = np.asarray(look.camera_position_m, float), np.asarray(look.camera_target_m, float)
    angle = np.deg2rad(look.camera_pan_deg) * (t / duration - 0.5)
    offset = pos0 - target
    c, s = np.cos(angle), np.sin(angle)
    pos = np.stack([target[0] + c * offset[0] - s * offset[1], target[1] + s * offset[0] + c * offset[1],
                    np.full(n_frames, pos0[2])], axis=1)
    tgt = np.repeat(target[None], n_frames, 0)
    if look.camera_shake_m:
        rng = np.random.default_rng(look.camera_shake_seed)
        freqs, phases = rng.uniform(0.5, 3.0, (2, 3, 3)), rng.uniform(0, 2 * np.pi, (2, 3, 3))
        wobble = np.sin(2 * np.pi * freqs[..., None] * t + phases[..., None]).sum(1) / 3  # (2, 3, T) in [-1, 1]
        pos = pos + look.camera_shake_m * wobble[0].T
        tgt = tgt + look.camera_shake_m / 3 * wobble[1].T
    return np.stack([pos, tgt], axis=1)


def with_camera_motion(look: SceneLook, motion: str, rng: np.random.Generator) -> SceneLook:
    """``look`` with the camera motion ``motion`` (one of CAMERA_MOTIONS) drawn from ``rng``: a pan of
    15-60 degrees, or a shake of 3-12 mm."""
    from dataclasses import replace

    if motion == "random":
        motion = ("static", "pan", "shake")[int(rng.integers(3))]
    if motion == "pan":
        return replace(look, camera_pan_deg=round(float(rng.choice([-1, 1]) * rng.uniform(15, 60)), 3))
    if motion == "shake":
        return replace(look, camera_shake_m=round(float(rng.uniform(0.003, 0.012)), 5),
                       camera_shake_seed=int(rng.integers(2**31)))
    return look


def _fixed_appearance(material: str) -> Appearance:
    from mov3d.scenes.build import APPEARANCE

    rgba, spec, shine, refl = APPEARANCE.get(material, ((0.7, 0.7, 0.7, 1.0), 0.3, 0.3, 0.0))
    return Appearance(tuple(rgba), spec, shine, refl)


def fixed_look(materials: list[str]) -> SceneLook:
    """The one world of datasets made without randomization (each material in its own colour)."""
    return SceneLook(objects=tuple(_fixed_appearance(m) for m in materials))


def _rgb(rng: np.random.Generator, saturation=(0.0, 0.9), value=(0.15, 0.95)) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(*saturation), rng.uniform(*value))
    return (round(r, 4), round(g, 4), round(b, 4))


def draw_appearance(rng: np.random.Generator, material: str) -> Appearance:
    """An object's look: a colour from the whole wheel, whatever the material; transparency and finish
    from what the material does to light."""
    rgb = _rgb(rng)
    lo, hi = ALPHA.get(material, (1.0, 1.0))
    spec, shine, refl = (round(float(rng.uniform(*r)), 4) for r in FINISH[MATERIAL_FINISH.get(material, "glossy")])
    return Appearance((*rgb, round(float(rng.uniform(lo, hi)), 4)), spec, shine, refl)


def draw_look(rng: np.random.Generator, materials: list[str], images: tuple[str, ...] = TRAIN_IMAGES) -> SceneLook:
    """A random look for a scene whose objects are of ``materials`` (in order); ``images``: the
    skimage.data pictures a floor may show (none: no image floors)."""
    n_lights = int(rng.integers(1, 4))
    lights = []
    for _ in range(n_lights):
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.deg2rad(25), np.deg2rad(85))
        direction = (-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), -np.sin(el))
        warmth = rng.uniform(-0.15, 0.15)
        lights.append(Light(tuple(round(float(v), 4) for v in direction), round(float(rng.uniform(0.25, 0.8)), 4),
                            (round(1.0 + min(warmth, 0), 4), 1.0, round(1.0 - max(warmth, 0), 4)),
                            bool(rng.random() < 0.5)))
    textures = FLOOR_TEXTURES if images else FLOOR_TEXTURES[:-1]
    texture = str(textures[int(rng.integers(len(textures)))])
    image = str(images[int(rng.integers(len(images)))]) if texture == "image" else ""
    # the camera on a sphere around a target near the drop zone (the fixed look: 0.94 m, 25°, from -y)
    distance, azimuth = rng.uniform(0.8, 1.25), rng.uniform(-np.pi, np.pi)
    elevation = np.deg2rad(rng.uniform(15.0, 45.0))
    target = np.round([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.05, 0.15)], 4)
    offset = distance * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                  np.sin(elevation)])
    return SceneLook(
        floor_texture=texture, floor_rgb1=_rgb(rng), floor_rgb2=_rgb(rng),
        floor_repeat=round(float(rng.uniform(2.0, 14.0)), 3), sky_rgb1=_rgb(rng, value=(0.0, 0.9)),
        sky_rgb2=_rgb(rng, value=(0.0, 0.9)), ambient=round(float(rng.uniform(0.15, 0.45)), 4),
        headlight=round(float(rng.uniform(0.2, 0.6)), 4), lights=tuple(lights),
        camera_position_m=tuple(round(float(v), 4) for v in target + offset), camera_target_m=tuple(target),
        fovy_deg=round(float(rng.uniform(38.0, 55.0)), 3),
        objects=tuple(draw_appearance(rng, m) for m in materials), floor_image=image,
        exposure=round(float(rng.uniform(0.7, 1.3)), 4),
        blur_px=round(float(rng.uniform(0.3, 1.2)), 4) if rng.random() < 0.5 else 0.0,
        noise=round(float(rng.uniform(0.005, 0.03)), 4) if rng.random() < 0.5 else 0.0,
        crf=int(rng.integers(18, 31)),
        distractors=tuple(draw_distractor(rng) for _ in range(int(rng.choice([0, 0, 1, 2, 3])))))


NOISE_POOL_FRAMES = 4
"""Frames' worth of standard normals that :func:`sensor_noise` draws per clip."""


def sensor_noise(rng: np.random.Generator, n_frames: int, frame_shape: tuple[int, ...]):
    """Per frame, a float32 array of ``frame_shape`` of independent standard normals, as views into one
    pool of :data:`NOISE_POOL_FRAMES` frames' worth drawn once (``rng.standard_normal``), each frame at a
    uniformly drawn offset (then a draw of ``rng.integers``). Within a frame every value is an independent
    N(0, 1) draw; a pixel's values in two frames are two different pool entries unless the offsets agree
    (chance 1 in ~3 frames' worth of values). What it saves: drawing 17.7 M normals for a 3 s 256² clip
    (~0.2 s, the sensor stage's cost) for 0.8 M. Yields ``n_frames`` arrays (read them before the next)."""
    size = int(np.prod(frame_shape))
    pool = rng.standard_normal(size * NOISE_POOL_FRAMES, dtype=np.float32)
    starts = rng.integers(0, size * (NOISE_POOL_FRAMES - 1) + 1, size=n_frames)
    for start in starts.tolist():
        yield pool[start:start + size].reshape(frame_shape)


def apply_sensor(frames: np.ndarray, look: SceneLook, rng: np.random.Generator, *,
                 in_place: bool = False) -> np.ndarray:
    """The camera's own effects on rendered frames (F, H, W, 3) uint8: blur, exposure, noise
    (:func:`sensor_noise` times ``look.noise`` of the 8-bit range; the ground truth — boxes, masks — is the
    renderer's, unaffected). ``in_place``: write over ``frames`` (a scene's renders, not needed after;
    a fresh 18 MB array costs ~5-30 ms of page faults on first touch) instead of a new array."""
    if look.blur_px == 0 and look.exposure == 1 and look.noise == 0:
        return frames
    import cv2

    # frame by frame (buffers that stay in cache), each frame's gain, noise, clipping and rounding in one
    # OpenCV pass (cv2.addWeighted to 8 bits: round half to even and saturate, as np.rint(np.clip(...)));
    # the same pixels as the whole clip at once in numpy (tested)
    out = frames if in_place else np.empty_like(frames)
    buf = np.empty(frames.shape[1:], np.float32)
    blurred = np.empty_like(buf)
    draws = sensor_noise(rng, len(frames), frames.shape[1:]) if look.noise > 0 else None
    sigma = float(np.float32(look.noise * 255.0))
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # a 256² frame is too small to share out: blur + gain + noise of a 90-frame clip
    try:                  # 0.026 s on one thread against 0.044 s on OpenCV's pool of two (this host, alone)
        _sensor_frames(frames, out, look, buf, blurred, draws, sigma)
    finally:
        cv2.setNumThreads(threads)
    return out


def _sensor_frames(frames, out, look, buf, blurred, draws, sigma) -> None:
    import cv2

    for f in range(len(frames)):
        src = frames[f]
        if look.blur_px > 0:  # in the image plane only (scipy.ndimage's "reflect" border)
            np.copyto(buf, src)
            cv2.GaussianBlur(buf, (0, 0), dst=blurred, sigmaX=look.blur_px, sigmaY=look.blur_px,
                             borderType=cv2.BORDER_REFLECT)
            src = blurred
        if draws is not None:
            cv2.addWeighted(src, float(look.exposure), next(draws), sigma, 0.0, dst=out[f], dtype=cv2.CV_8U)
        else:
            cv2.convertScaleAbs(src, dst=out[f], alpha=float(look.exposure))  # values ≥ 0: abs changes none


def pattern_image(index: int, size: int = 512) -> np.ndarray:
    """Procedural floor picture ``pattern-<index>`` (RGB uint8, ``size``²; the same pixels for an index on
    every machine): a background of one or two colours (plain, stripes or tiles), then 40-160 disks,
    rectangles, triangles and bars of saturated colours, 2-12% of the side each."""
    from PIL import Image, ImageDraw

    rng = np.random.default_rng([7919, index])

    def colour():
        h, sat, v = rng.random(), rng.uniform(0.5, 1.0), rng.uniform(0.4, 1.0)
        return tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(h, sat, v))

    img = Image.new("RGB", (size, size), colour())
    draw = ImageDraw.Draw(img)
    style, other, step = int(rng.integers(3)), colour(), int(rng.integers(size // 16, size // 4))
    for k in range(0, size, step):
        if style == 1 and (k // step) % 2:  # stripes
            draw.rectangle([k, 0, k + step - 1, size], fill=other)
        elif style == 2:  # tiles
            for m in range(0, size, step):
                if (k // step + m // step) % 2:
                    draw.rectangle([k, m, k + step - 1, m + step - 1], fill=other)
    for _ in range(int(rng.integers(40, 161))):
        x, y = rng.uniform(0, size, 2)
        r = rng.uniform(0.01, 0.06) * size
        kind = int(rng.integers(4))
        if kind == 0:
            draw.ellipse([x - r, y - r, x + r, y + r], fill=colour())
        elif kind == 1:
            draw.rectangle([x - r, y - r * rng.uniform(0.3, 1), x + r, y + r * rng.uniform(0.3, 1)], fill=colour())
        elif kind == 2:
            a = rng.uniform(0, 2 * np.pi) + np.array([0, 2.1, 4.2])
            draw.polygon([(float(x + r * np.cos(t)), float(y + r * np.sin(t))) for t in a], fill=colour())
        else:
            draw.line([x - r, y - r, x + r, y + r * rng.uniform(-1, 1)], fill=colour(), width=int(max(2, r / 4)))
    return np.asarray(img)


def check_floor_image(name: str) -> str:
    """``name`` if it is a floor picture mov3d knows (skimage.data's train and held-out sets, the patterns),
    else a ParameterError that lists them."""
    from mov3d.errors import ParameterError

    if name not in (*TRAIN_IMAGES, *HELD_OUT_IMAGES, *PATTERN_IMAGES):
        raise ParameterError(f"unknown floor image {name!r}; known: {', '.join((*TRAIN_IMAGES, *HELD_OUT_IMAGES))}, "
                             f"pattern-0 ... pattern-{len(PATTERN_IMAGES) - 1}")
    return name


def floor_image_file(name: str) -> str:
    """A skimage.data picture or a pattern (:func:`pattern_image`) as an RGB PNG that MuJoCo can load (written
    once into the mov3d cache)."""
    from pathlib import Path

    import skimage.data
    from PIL import Image

    from mov3d.acoustics.modal import default_cache_dir
    from mov3d.fileio import atomic_file

    check_floor_image(name)
    path = Path(default_cache_dir()) / "textures" / f"{name}.png"
    if not path.is_file():
        picture = pattern_image(int(name.split("-")[1])) if name in PATTERN_IMAGES else np.asarray(
            getattr(skimage.data, name)())
        if picture.ndim == 2:
            picture = np.stack([picture] * 3, axis=-1)
        with atomic_file(path) as tmp:
            Image.fromarray(picture[..., :3].astype(np.uint8)).save(tmp, format="PNG")
    return str(path)
