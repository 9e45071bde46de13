"""Random scene looks: seeded, recorded, and object colour decoupled from material."""

import json

import numpy as np
import pytest

from mov3d.scenes.look import ALPHA, draw_appearance, draw_look, fixed_look
from mov3d.scenes.sample import OBJECT_MATERIALS


def _nearest_centroid_accuracy(x: np.ndarray, y: np.ndarray, folds: int = 5) -> float:
    """Cross-validated accuracy of a nearest-centroid classifier (an independent, plain numpy one)."""
    order = np.random.default_rng(0).permutation(len(y))
    hits = 0
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        labels = np.unique(y[train])
        centroids = np.stack([x[train][y[train] == c].mean(0) for c in labels])
        guess = labels[np.argmin(((x[test][:, None] - centroids[None]) ** 2).sum(-1), axis=1)]
        hits += int((guess == y[test]).sum())
    return hits / len(y)


def test_colour_does_not_name_the_material():
    rng = np.random.default_rng(3)
    materials = np.array([OBJECT_MATERIALS[i] for i in rng.integers(len(OBJECT_MATERIALS), size=350)])
    rgb = np.array([draw_appearance(rng, m).rgba[:3] for m in materials])
    chance = 1 / len(OBJECT_MATERIALS)
    assert _nearest_centroid_accuracy(rgb, materials) < chance + 0.08
    # the fixed look of older datasets: colour names the material exactly (the classifier can succeed)
    fixed = np.array([fixed_look([m]).objects[0].rgba[:3] for m in materials])
    assert _nearest_centroid_accuracy(fixed, materials) > 0.95


def test_material_physics_of_light_is_kept(rng):
    for material in OBJECT_MATERIALS:
        for _ in range(20):
            a = draw_appearance(rng, material)
            lo, hi = ALPHA.get(material, (1.0, 1.0))
            assert lo <= a.rgba[3] <= hi  # see-through stays see-through, opaque stays opaque
            assert all(0 <= c <= 1 for c in a.rgba)
            if material in ("steel", "iron"):
                assert a.specular >= 0.7 and a.reflectance >= 0.15


def test_looks_are_seeded_and_recorded(tmp_path):
    a = draw_look(np.random.default_rng([5, 1]), ["wood", "glass"])
    b = draw_look(np.random.default_rng([5, 1]), ["wood", "glass"])
    c = draw_look(np.random.default_rng([6, 1]), ["wood", "glass"])
    assert a == b and a != c and len(a.objects) == 2
    assert json.loads(json.dumps(a.to_dict())) == json.loads(json.dumps(b.to_dict()))
    target = np.asarray(a.camera_target_m)
    assert 0.8 - 1e-3 <= np.linalg.norm(np.asarray(a.camera_position_m) - target) <= 1.25 + 1e-3
    assert 1 <= len(a.lights) <= 3


@pytest.mark.parametrize("randomize", [True, False])
def test_a_scene_records_its_look(randomize):
    from mov3d.scenes.sample import SceneConfig, generate_scene

    config = SceneConfig(objects=(1, 1), width=48, height=48, duration_s=0.4, fps=10, res=16, mesh_res=24,
                         categories=["mug"], materials=["wood"], randomize=randomize)
    meta = generate_scene(config, 4).meta
    look = json.loads(json.dumps(meta["look"]))  # as meta.json holds it
    assert len(look["objects"]) == 1
    if randomize:
        assert look == json.loads(json.dumps(draw_look(np.random.default_rng([4, 1]), ["wood"]).to_dict()))
    else:
        assert look == json.loads(json.dumps(fixed_look(["wood"]).to_dict()))


def test_sensor_noise_is_standard_normal_within_a_frame_and_independent_over_time():
    """The pooled draws: within a frame, Kolmogorov-Smirnov against N(0, 1) and no correlation between
    neighbouring values; a pixel's values over 400 frames are uncorrelated from frame to frame and N(0, 1)."""
    from scipy import stats

    from mov3d.scenes.look import NOISE_POOL_FRAMES, sensor_noise

    frames = [f.copy() for f in sensor_noise(np.random.default_rng(0), 400, (16, 16, 3))]
    assert all(f.shape == (16, 16, 3) and f.dtype == np.float32 for f in frames)
    first = frames[0].ravel()
    assert stats.kstest(first, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(first[:-1], first[1:])[0, 1]) < 4 / np.sqrt(first.size)
    pixel = np.array([f[5, 7, 1] for f in frames])  # one value over time
    assert stats.kstest(pixel, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(pixel[:-1], pixel[1:])[0, 1]) < 4 / np.sqrt(pixel.size)
    same = sum(np.array_equal(frames[i], frames[i + 1]) for i in range(399))
    assert same <= 2  # offsets agree with chance 1 in ~(NOISE_POOL_FRAMES - 1) * 768
    assert NOISE_POOL_FRAMES >= 2


def test_sensor_effects(rng):
    from dataclasses import replace

    from mov3d.scenes.look import SceneLook, apply_sensor

    frames = rng.integers(40, 200, size=(3, 32, 32, 3)).astype(np.uint8)
    neutral = SceneLook()
    assert apply_sensor(frames, neutral, rng) is frames  # the fixed look changes nothing
    brighter = apply_sensor(frames, replace(neutral, exposure=1.2), rng)
    assert abs(brighter.mean() / frames.mean() - 1.2) < 0.01  # a gain, nothing clips at these levels
    blurred = apply_sensor(frames, replace(neutral, blur_px=1.0), rng)
    assert blurred.std() < 0.8 * frames.std() and abs(blurred.mean() - frames.mean()) < 1.0
    from scipy.ndimage import gaussian_filter  # the reference: the same Gaussian, per frame, in the plane

    reference = np.round(gaussian_filter(frames.astype(np.float64), sigma=(0, 1.0, 1.0, 0)))
    assert np.abs(blurred.astype(float) - reference).max() <= 1
    noisy = replace(neutral, noise=0.02)
    a = apply_sensor(frames, noisy, np.random.default_rng(1))
    assert np.array_equal(a, apply_sensor(frames, noisy, np.random.default_rng(1)))  # seeded
    assert abs((a.astype(float) - frames).std() - 0.02 * 255) < 1.0  # sigma as asked, in 8-bit levels
    # frame by frame equals the whole clip at once, the same pixels
    import cv2

    from mov3d.scenes.look import sensor_noise

    every = replace(neutral, blur_px=0.7, exposure=0.9, noise=0.03)
    clip = frames.astype(np.float32)
    for f in range(len(clip)):
        clip[f] = cv2.GaussianBlur(clip[f], (0, 0), sigmaX=0.7, sigmaY=0.7, borderType=cv2.BORDER_REFLECT)
    clip *= 0.9
    clip += np.stack(list(sensor_noise(np.random.default_rng(4), len(clip), clip.shape[1:]))) * np.float32(0.03 * 255.0)
    whole = np.rint(np.clip(clip, 0, 255)).astype(np.uint8)
    assert np.array_equal(apply_sensor(frames, every, np.random.default_rng(4)), whole)
    mine = frames.copy()  # over the renders themselves: the same pixels
    assert apply_sensor(mine, every, np.random.default_rng(4), in_place=True) is mine and np.array_equal(mine, whole)
    # without blur, and gain alone (clipping at 255), the same against numpy
    plain = replace(neutral, exposure=0.8, noise=0.05)
    noise = np.stack(list(sensor_noise(np.random.default_rng(5), len(frames), frames.shape[1:])))
    expect = np.rint(np.clip(frames.astype(np.float32) * np.float32(0.8) + noise * np.float32(0.05 * 255.0), 0, 255))
    assert np.array_equal(apply_sensor(frames, plain, np.random.default_rng(5)), expect.astype(np.uint8))
    bright = apply_sensor(frames, replace(neutral, exposure=1.5), rng)
    assert np.array_equal(bright, np.rint(np.clip(frames * 1.5, 0, 255)).astype(np.uint8)) and bright.max() == 255


def test_floor_images_and_held_out_pictures(tmp_path, monkeypatch):
    from PIL import Image

    from mov3d.errors import ParameterError
    from mov3d.scenes.look import HELD_OUT_IMAGES, TRAIN_IMAGES, floor_image_file
    from mov3d.scenes.sample import SceneConfig, generate_scene

    assert not set(TRAIN_IMAGES) & set(HELD_OUT_IMAGES)  # a test set can use pictures training never saw
    monkeypatch.setenv("MOV3D_CACHE", str(tmp_path))
    path = floor_image_file("coffee")
    assert Image.open(path).mode == "RGB" and path.startswith(str(tmp_path))
    with pytest.raises(ParameterError, match="unknown floor image"):
        floor_image_file("my_holiday")
    config = SceneConfig(objects=(1, 1), width=48, height=48, duration_s=0.3, fps=10, res=16, mesh_res=24,
                         categories=["mug"], materials=["wood"], floor_images=list(HELD_OUT_IMAGES))
    looks = [generate_scene(config, s).meta["look"] for s in range(12)]
    images = {look["floor_image"] for look in looks if look["floor_texture"] == "image"}
    assert images and images <= set(HELD_OUT_IMAGES)


def test_distractors_are_drawn_but_never_tracked_or_heard():
    from dataclasses import replace

    from mov3d.acoustics.materials import get_material
    from mov3d.scenes.build import object_body, scene_xml
    from mov3d.scenes.look import Distractor, fixed_look
    from mov3d.scenes.simulate import simulate
    from mov3d.shapes.categories import make_shape

    shape = make_shape("mug", 0)
    grid = shape.voxelize(16, size_m=0.15)
    body = object_body("obj0", grid, shape.mesh(24), get_material("wood"), (0.25, 0.0, 0.2), (1, 0, 0, 0),
                       (0, 0, 0), (0, 0, 0))
    red = Distractor("box", (0.08, 0.08, 0.08), (0.0, 0.0), 0.0, (1.0, 0.0, 0.0, 1.0))  # at the camera's target
    look = replace(fixed_look(["wood"]), distractors=(red,))
    sim = simulate(scene_xml([body], floor=get_material("wood"), width=64, height=64, look=look), 1,
                   duration_s=0.4, fps=10, width=64, height=64)
    redness = sim.frames[..., 0].astype(int) - sim.frames[..., 1:].max(-1)
    drawn = redness > 100
    assert drawn[0].sum() > 50, "the distractor is not drawn"
    assert not (sim.segmentation[drawn] == 0).any()  # never part of the object's mask
    assert all(i.other == -1 and i.body == 0 for i in sim.impacts if i.body >= 0)  # it is never hit


@pytest.mark.parametrize("motion", ["pan", "shake"])
def test_a_moving_camera_is_recorded_and_the_boxes_follow_it(motion):
    """Every frame's camera is in meta; each object's centre, projected through that frame's camera
    (a pinhole projection written here, not the renderer's), lands inside its box of that frame."""
    from mov3d.scenes.sample import SceneConfig, generate_scene

    config = SceneConfig(objects=(2, 2), width=96, height=96, duration_s=1.0, fps=15, res=16, mesh_res=24,
                         categories=["table", "bowl", "hollow_box"], camera_motion=motion)
    meta = generate_scene(config, 3).meta
    path = meta["camera"]["path"]
    assert len(path) == meta["n_frames"] == 15
    positions = np.array([c["position"] for c in path])
    moved = np.linalg.norm(positions - positions[0], axis=1).max()
    assert moved > (0.05 if motion == "pan" else 0.002), moved
    assert meta["look"]["camera_pan_deg" if motion == "pan" else "camera_shake_m"] != 0
    cam = meta["camera"]
    hits = total = 0
    for f, c in enumerate(path):
        r, p = np.array(c["R_world_to_cam"]), np.array(c["position"])
        for obj in meta["objects"]:
            x0, y0, x1, y1 = obj["boxes"][f]
            if x1 - x0 < 4 or y1 - y0 < 4 or obj["visible_fraction"][f] < 0.8:
                continue
            xc = r @ (np.array(obj["poses"][f][:3]) - p)
            u, v = cam["fx"] * xc[0] / xc[2] + cam["cx"], cam["fy"] * xc[1] / xc[2] + cam["cy"]
            total += 1
            hits += x0 - 2 <= u <= x1 + 2 and y0 - 2 <= v <= y1 + 2
    assert total >= 10 and hits / total >= 0.9, (hits, total)


def test_a_static_camera_is_unchanged_by_the_option():
    from mov3d.scenes.sample import SceneConfig, generate_scene

    kw = dict(objects=(1, 1), width=64, height=64, duration_s=0.4, fps=15, res=16, mesh_res=24, categories=["bowl"])
    a = generate_scene(SceneConfig(**kw), 4)
    b = generate_scene(SceneConfig(**kw, camera_motion="static"), 4)
    assert np.array_equal(a.frames, b.frames) and "path" not in a.meta["camera"]


def test_pattern_floors_are_busy_fixed_pictures(tmp_path, monkeypatch):
    from PIL import Image

    from mov3d.errors import ParameterError
    from mov3d.scenes.look import PATTERN_IMAGES, TRAIN_IMAGES, floor_image_file, pattern_image
    from mov3d.scenes.sample import SceneConfig

    a = pattern_image(3)
    assert a.shape == (512, 512, 3) and a.dtype == np.uint8
    assert np.array_equal(a, pattern_image(3)) and not np.array_equal(a, pattern_image(4))  # fixed, and distinct
    # busy: many distinct colours and sharp edges (a flat or gradient floor has few of either)
    colours = np.unique(a.reshape(-1, 3), axis=0)
    edges = (np.abs(np.diff(a.astype(int), axis=1)).max(-1) > 40).mean()
    assert len(colours) >= 30 and edges > 0.01
    monkeypatch.setenv("MOV3D_CACHE", str(tmp_path))
    path = floor_image_file("pattern-3")
    assert np.array_equal(np.asarray(Image.open(path)), a)  # PNG: lossless
    with pytest.raises(ParameterError, match="unknown floor image"):
        floor_image_file(f"pattern-{len(PATTERN_IMAGES)}")
    SceneConfig(floor_images=list(TRAIN_IMAGES + PATTERN_IMAGES)).validate()  # valid names
    with pytest.raises(ParameterError, match="unknown floor image"):
        SceneConfig(floor_images=["pattern-99"]).validate()
