import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import soundfile as sf

from mov3d.acoustics.materials import get_material
from mov3d.acoustics.wav import read_wav
from mov3d.datasets.synth import synth
from mov3d.errors import MeshError, MovError, ParameterError, UnknownNameError
from mov3d.scenes.build import BodySpec, box_decomposition, mass_properties, scene_xml
from mov3d.scenes.sample import SceneConfig, generate_scene, split_of_shape, write_scene
from mov3d.scenes.simulate import boxes_from_masks, simulate
from mov3d.scenes.video import probe_video
from mov3d.shapes.grid import VoxelGrid

SMALL = dict(width=64, height=64, duration_s=1.0, fps=15, res=16, mesh_res=24,
             categories=["chair", "table", "mug", "hollow_box", "bowl"])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    config = SceneConfig(objects=(3, 3), **SMALL)
    result = generate_scene(config, 11)
    out = tmp_path_factory.mktemp("scene") / "scene"
    write_scene(out, result)
    return config, result, out


def test_box_decomposition_covers_exactly(rng):
    occ = rng.random((10, 10, 10)) < 0.4
    boxes = box_decomposition(occ)
    cover = np.zeros(occ.shape, int)
    for i0, j0, k0, i1, j1, k1 in boxes:
        cover[i0:i1, j0:j1, k0:k1] += 1
    assert np.array_equal(cover, occ.astype(int))  # every voxel once, nothing else
    assert len(box_decomposition(np.ones((6, 6, 6), bool))) == 1


def test_mass_properties_of_a_box_by_hand():
    occ = np.zeros((8, 8, 8), bool)
    occ[0:8, 2:6, 3:5] = True  # 8 x 4 x 2 voxels of 0.1 m: 0.8 x 0.4 x 0.2 m
    mass, com, inertia = mass_properties(occ, 0.8, 1000.0)
    assert np.isclose(mass, 0.8 * 0.4 * 0.2 * 1000)
    assert np.allclose(com, [0.0, 0.0, -0.0])
    a, b, c = 0.8, 0.4, 0.2
    assert np.allclose(np.diag(inertia), mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]))


def test_dropped_box_hits_the_floor_when_physics_says():
    occ = np.zeros((16, 16, 16), bool)
    occ[4:12, 4:12, 4:12] = True  # a 0.1 m cube in a 0.2 m grid
    steel = get_material("steel")
    mass, com, inertia = mass_properties(occ, 0.2, steel.density_kg_m3)
    height = 0.5  # the cube's bottom starts 0.5 m above the floor
    body = BodySpec("obj0", steel, np.zeros((4, 3)) + [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]],
                    np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]), box_decomposition(occ[::2, ::2, ::2]),
                    8, 0.2, mass, com, inertia, np.array([0, 0, height + 0.05]), np.array([1.0, 0, 0, 0]),
                    np.zeros(3), np.zeros(3))
    sim = simulate(scene_xml([body], floor=get_material("wood")), 1, duration_s=0.6, fps=10, width=32,
                   height=32, render=False)
    first = [i for i in sim.impacts if i.body == 0][0]
    t_fall = np.sqrt(2 * height / 9.81)  # free fall
    assert abs(first.time_s - t_fall) < 0.01
    v = 9.81 * t_fall
    assert mass * v * 0.8 < first.impulse_ns < mass * v * 2.05  # between inelastic and fully elastic
    assert first.normal_world[2] > 0.99  # the floor pushes the cube up
    assert abs(first.point_obj[2] + 0.05) < 0.02  # on the cube's bottom face, in its own frame


def test_sample_folder_contract(scene):
    config, result, out = scene
    names = sorted(p.name for p in out.iterdir())
    assert names == ["audio.wav", "meta.json", "sources", "video.mp4", "voxels"]
    info = probe_video(out / "video.mp4")
    assert info["frames"] == config.fps * config.duration_s and info["audio"] and info["audio_rate"] == 44100
    assert (info["width"], info["height"]) == (64, 64)
    mix, sr = sf.read(out / "audio.wav", dtype="float32")
    assert sr == 44100 and len(mix) == 44100
    total = np.zeros_like(mix, dtype=np.float64)
    bound = 2.0**-24 * np.abs(mix).max()  # the mix's own float32 rounding
    for name in ["obj0", "obj1", "obj2", "floor"]:
        with sf.SoundFile(out / "sources" / f"{name}.flac") as f:  # 24-bit FLAC with a power-of-two gain
            assert f.subtype == "PCM_24"
            gain = float(f.comment.split("=")[1])
        y, _ = read_wav(out / "sources" / f"{name}.flac")
        exact = result.sources[name].astype(np.float64)
        assert gain >= np.abs(exact).max() and np.log2(gain) == round(np.log2(gain))
        assert np.abs(y - exact).max() <= gain * 2.0**-24  # one half step of 24 bits at the gain
        total += y
        bound += gain * 2.0**-24
    assert np.abs(total - mix).max() <= bound
    meta = json.loads((out / "meta.json").read_text())
    for k, obj in enumerate(meta["objects"]):
        grid = VoxelGrid.load(out / "voxels" / f"obj{k}.npz")
        assert grid.count == obj["voxels"] and np.isclose(grid.size_m, obj["size_m"])
        assert len(obj["boxes"]) == len(obj["visible_fraction"]) == info["frames"]
    assert {"fx", "fy", "cx", "cy", "R_world_to_cam", "t_world_to_cam"} <= set(meta["camera"])


def test_boxes_lie_in_the_frame_and_match_the_segmentation(scene):
    _, result, _ = scene
    seg = result.segmentation
    for k, obj in enumerate(result.meta["objects"]):
        for f, box in enumerate(obj["boxes"]):
            ys, xs = np.nonzero(seg[f] == k)  # the naive reference
            expected = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1] if len(xs) else [0, 0, 0, 0]
            assert box == expected
            assert 0 <= box[0] <= box[2] <= 64 and 0 <= box[1] <= box[3] <= 64
        vis = np.asarray(obj["visible_fraction"])
        assert np.all((vis >= 0) & (vis <= 1))


def test_every_object_is_drawn(scene):
    """Each of the three objects (geom groups 1-3) is in the rendered frames and the segmentation
    wherever it is in view alone — MuJoCo shows only groups 0-2 unless told, which once hid the third."""
    _, result, _ = scene
    assert len(result.meta["objects"]) == 3
    for k, obj in enumerate(result.meta["objects"]):
        in_view = np.asarray(obj["in_view"], bool)
        assert in_view.any(), f"obj{k} never in view: the scene cannot check it"
        assert (result.segmentation[in_view] == k).any(), f"obj{k} is in view but never drawn"
        assert max(obj["visible_fraction"]) > 0.2


def test_every_impact_is_audible_in_its_source(scene):
    from mov3d.acoustics.modal import modal_model

    _, result, _ = scene
    sounding = 0
    for k, obj in enumerate(result.meta["objects"]):
        y = result.sources[f"obj{k}"].astype(np.float64)
        if not obj["impacts"]:
            assert not np.any(y), "an object never hit makes no sound"
            continue
        if not np.any(y):  # silent although hit: only if it has no mode in 20 Hz - 20 kHz
            assert modal_model(result.grids[k], obj["material"]).n_modes == 0, f"obj{k} is hit but silent"
            continue
        sounding += 1
        first = int(np.ceil(obj["impacts"][0]["time_s"] * 44100))
        assert not np.any(y[:first]), "sound before the first impact"
        for imp in obj["impacts"]:
            start = int(np.ceil(imp["time_s"] * 44100))
            assert np.sum(y[start:start + 441] ** 2) > 0, f"impact at {imp['time_s']} s is silent"
    assert sounding >= 1, "no object of the scene was hit and heard: the checks above checked nothing"


def test_boxes_from_masks_handles_empty():
    masks = np.zeros((2, 5, 7), bool)
    masks[1, 1:3, 2:6] = True
    boxes, present = boxes_from_masks(masks)
    assert boxes.tolist() == [[0, 0, 0, 0], [2, 1, 6, 3]] and present.tolist() == [False, True]


def _bytes(folder):
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.suffix in (".wav", ".flac", ".npz", ".json") and p.name != "manifest.json":
            out[str(p.relative_to(folder))] = p.read_bytes()
    return out


@pytest.mark.slow
def test_same_bytes_whatever_workers_and_shards(tmp_path):
    config = SceneConfig(objects=(1, 2), **SMALL)
    synth("scenes", tmp_path / "a", n=3, seed=5, config=config, workers=1, progress=False)
    synth("scenes", tmp_path / "b", n=3, seed=5, config=config, workers=2, progress=False)
    synth("scenes", tmp_path / "c", n=3, seed=5, config=config, shard=(1, 2), progress=False)
    synth("scenes", tmp_path / "c", n=3, seed=5, config=config, shard=(0, 2), progress=False)
    a = _bytes(tmp_path / "a")
    assert len(a) >= 3 * 4 and a == _bytes(tmp_path / "b") == _bytes(tmp_path / "c")


def test_split_has_no_shape_leakage(tmp_path):
    config = SceneConfig(objects=(1, 1), **{**SMALL, "duration_s": 0.3})
    synth("scenes", tmp_path / "d", n=8, seed=3, config=config, progress=False)
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    seen = {}
    for name, split in manifest["splits"].items():
        meta = json.loads((tmp_path / "d" / name / "meta.json").read_text())
        assert meta["split"] == split
        for obj in meta["objects"]:
            key = (obj["category"], obj["shape_seed"])
            assert split_of_shape(*key) == split
            assert seen.setdefault(key, split) == split


def test_kill_and_resume(tmp_path):
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "mov3d", "synth", "scenes", "--n", "3", "--out", str(out), "--seed", "9",
           "--size", "64x64", "--duration", "0.5", "--fps", "10", "--objects", "1", "--categories", "table,mug",
           "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "scene_000000").is_dir():
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in out.iterdir() if p.name.startswith("scene_"))
    assert len(done) < 3, "the run finished before it could be killed"
    for name in done:  # what is there is complete
        assert (out / name / "meta.json").is_file() and (out / name / "video.mp4").is_file()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "scene_000000", "scene_000001", "scene_000002"]
    assert f"{len(done)} already there" in proc.stdout


def test_bad_input_leaves_existing_data_alone(tmp_path):
    with pytest.raises(UnknownNameError):
        SceneConfig(materials=["vibranium"]).validate()
    with pytest.raises(UnknownNameError):
        SceneConfig(categories=["spaceship"]).validate()
    with pytest.raises(ParameterError, match="objects"):
        SceneConfig(objects=(0, 0)).validate()
    with pytest.raises(MeshError, match="not found"):
        SceneConfig(meshes=[str(tmp_path / "nope.obj")]).validate()
    (tmp_path / "junk.off").write_text("this is not a mesh")
    with pytest.raises(MeshError):
        SceneConfig(meshes=[str(tmp_path / "junk.off")]).validate()
    config = SceneConfig(objects=(1, 1), **{**SMALL, "duration_s": 0.2})
    synth("scenes", tmp_path / "ds", n=1, seed=1, config=config, progress=False)
    before = _bytes(tmp_path / "ds") | {"manifest": (tmp_path / "ds" / "manifest.json").read_bytes()}
    with pytest.raises(MovError, match="holds another dataset"):
        synth("scenes", tmp_path / "ds", n=1, seed=2, config=config, progress=False)
    with pytest.raises(MovError, match="holds another dataset"):
        synth("single", tmp_path / "ds", n=1, seed=1, progress=False)
    assert _bytes(tmp_path / "ds") | {"manifest": (tmp_path / "ds" / "manifest.json").read_bytes()} == before
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "thesis.tex").write_text("mine")
    with pytest.raises(MovError, match="not a mov3d dataset"):
        synth("scenes", tmp_path / "other", n=1, config=config, progress=False)
    assert [p.name for p in (tmp_path / "other").iterdir()] == ["thesis.tex"]
    # a damaged manifest (not JSON; JSON of the wrong shape) is reported and left as it is
    for damaged in ('{"kind": ', '{"kind": "scenes", "n": "many", "splits": {}}', '{"kind": "scenes", "splits": '
                    '{"../escape": "train"}}'):
        (tmp_path / "ds" / "manifest.json").write_text(damaged)
        with pytest.raises(MovError, match="repair the manifest"):
            synth("scenes", tmp_path / "ds", n=1, seed=1, config=config, progress=False)
        assert (tmp_path / "ds" / "manifest.json").read_text() == damaged


def test_mesh_files_as_objects(tmp_path):
    import trimesh

    from mov3d.shapes.io import save_mesh

    save_mesh(tmp_path / "box.off", trimesh.creation.box((0.3, 0.2, 0.1)))
    config = SceneConfig(objects=(1, 1), **{**SMALL, "duration_s": 0.5, "categories": ["mug"]},
                         meshes=[str(tmp_path / "box.off")])
    cats = {generate_scene(config, s).meta["objects"][0]["category"] for s in range(6)}
    assert any(c.startswith("mesh:") for c in cats)


def test_single_view_sample(tmp_path):
    from PIL import Image

    from mov3d.scenes.single import SingleConfig, generate_single, write_single

    config = SingleConfig(views=3, hits=2, image_size=48, res=16, mesh_res=24, categories=["mug"])
    write_single(tmp_path / "s", generate_single(config, 4))
    views = sorted((tmp_path / "s" / "views").iterdir())
    assert [p.name for p in views] == ["00.png", "01.png", "02.png"]
    img = Image.open(views[0])
    assert img.mode == "L" and img.size == (48, 48) and np.asarray(img).std() > 5
    for k in range(2):
        y, sr = sf.read(tmp_path / "s" / "audio" / f"hit{k}.wav")
        assert sr == 44100 and len(y) == 3 * 44100
    meta = json.loads((tmp_path / "s" / "meta.json").read_text())
    assert [v["hit"] for v in meta["views"]] == [0, 1, 0]
    assert all(25 <= v["elevation_deg"] <= 30 for v in meta["views"])
    assert VoxelGrid.load(tmp_path / "s" / "voxels.npz").res == 16


def _cube_body(name, pos, material="steel", half=0.04):
    occ = np.ones((8, 8, 8), bool)
    size = 2 * half
    mat = get_material(material)
    mass, com, inertia = mass_properties(occ, size, mat.density_kg_m3)
    corners = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return BodySpec(name, mat, corners, faces, box_decomposition(occ[::2, ::2, ::2]), 4, size, mass, com, inertia,
                    np.asarray(pos, float), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("which", ["random", "occluding", "two-hidden"])
def test_amodal_masks_from_the_segmentation_equal_rendering_each_object_alone(scene, which):
    """Where nothing covers an object its amodal mask is taken from the segmentation instead of a
    render of it alone: the masks must be the very pixels those renders give, occluded or not."""
    if which == "random":
        xml, n = scene[1].xml, 3
    elif which == "two-hidden":  # a large obj1 falls in front of obj0 and obj2, which stand apart
        xml, n = scene_xml([_cube_body("obj0", (-0.12, 0.15, 0.05)), _cube_body("obj1", (0, -0.2, 0.25), half=0.07),
                            _cube_body("obj2", (0.12, 0.15, 0.05))],
                           floor=get_material("wood"), width=64, height=64), 3
    else:  # the camera (0, -0.85, 0.5) looks at obj0 through obj1 as obj1 falls past
        xml, n = scene_xml([_cube_body("obj0", (0, 0.1, 0.05)), _cube_body("obj1", (0, -0.2, 0.2))],
                           floor=get_material("wood"), width=64, height=64), 2
    kw = dict(duration_s=0.5, fps=20, width=64, height=64)
    fast, exact = simulate(xml, n, **kw), simulate(xml, n, exact_masks=True, **kw)
    assert exact.timings["alone_renders"] == 10 * n
    assert np.array_equal(fast.segmentation, exact.segmentation)
    assert np.array_equal(fast.solo_masks, exact.solo_masks)
    assert np.array_equal(fast.frames, exact.frames)
    for k in range(n):  # amodal ⊇ visible
        assert not (fast.segmentation == k)[~fast.solo_masks[:, k]].any()
    if which == "occluding":
        assert 0 < fast.timings["alone_renders"] < 10 * n  # both branches ran
        assert fast.timings["masks_in_front"] > 0  # obj1, in front, had obj0's pixels in its reach: no render
        hidden = fast.solo_masks[:, 0].sum() - (fast.segmentation == 0).sum()
        assert hidden > 20  # obj1 does hide part of obj0
    if which == "two-hidden":  # obj0 and obj2, both partly hidden, were rendered together
        assert fast.timings["shared_renders"] > 0
        assert all(fast.solo_masks[:, k].sum() > (fast.segmentation == k).sum() for k in (0, 2))


def test_pair_impulses_are_mj_contact_forces_summed(scene):
    """At every step of a 3-object scene, per pair of bodies: the impulse, force-weighted point and
    normal from the constraint forces at once equal those summed contact by contact from MuJoCo's own
    ``mj_contactForce`` (the reference)."""
    from mov3d.scenes.simulate import import_mujoco, pair_codes, pair_impulses, pair_totals

    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string(scene[1].xml)
    data = mujoco.MjData(model)
    body_obj = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{k}"): k for k in range(3)}
    geom_obj = np.array([body_obj.get(int(b), -1) for b in model.geom_bodyid])
    codes = pair_codes(geom_obj)
    force, dt, touching = np.zeros(6), model.opt.timestep, 0
    for _ in range(400):
        mujoco.mj_step(model, data)
        ref = {}
        for c in range(data.ncon):
            con = data.contact[c]
            a, b = int(geom_obj[con.geom1]), int(geom_obj[con.geom2])
            mujoco.mj_contactForce(model, data, c, force)
            if a == b or force[0] <= 0:
                continue
            key, sign = ((a, b), 1.0) if a < b else ((b, a), -1.0)
            acc = ref.setdefault(key, [0.0, np.zeros(3), np.zeros(3)])
            acc[0] += force[0] * dt
            acc[1] += force[0] * np.asarray(con.pos)
            acc[2] += force[0] * sign * np.asarray(con.frame[:3])
        got = pair_impulses(model, data, geom_obj)
        assert set(got) == set(ref)
        totals = pair_totals(model, data, codes)  # the impulses alone, as the step loop asks for them
        assert set(totals) == set(ref) and all(np.isclose(totals[k], ref[k][0], rtol=1e-12) for k in ref)
        for key, (imp, pw, nw) in ref.items():
            assert np.isclose(got[key][0], imp, rtol=1e-12)
            assert np.allclose(got[key][1], pw, rtol=1e-12, atol=1e-15)
            assert np.allclose(got[key][2], nw, rtol=1e-12, atol=1e-15)
        touching += len(ref)
    assert touching > 100  # the objects did land and touch


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_normal_forces_are_mj_contact_forces_with_mixed_cones(cone):
    """Contacts of four condims side by side (1: frictionless, 3, 4, 6): each contact's normal
    force from ``efc_force`` equals MuJoCo's ``mj_contactForce`` (the reference), with either friction cone."""
    from mov3d.scenes.simulate import import_mujoco, normal_forces

    mujoco = import_mujoco()
    xml = f"""<mujoco><option timestep="0.002" cone="{cone}"/><worldbody>
      <geom type="plane" size="1 1 0.1" condim="1"/>
      <body pos="-0.3 0 0.1"><freejoint/><geom type="box" size="0.05 0.05 0.05" condim="1"/></body>
      <body pos="0 0 0.1"><freejoint/><geom type="box" size="0.05 0.05 0.05" condim="3"/></body>
      <body pos="0.3 0 0.1"><freejoint/><geom type="sphere" size="0.05" condim="4"/></body>
      <body pos="0 0.3 0.1" euler="0.3 0.2 0"><freejoint/><geom type="box" size="0.05 0.04 0.03" condim="6"/></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    force, dims, mixed = np.zeros(6), set(), 0
    for _ in range(150):
        mujoco.mj_step(model, data)
        got = normal_forces(data, pyramidal=cone == "pyramidal")
        ref = []
        for c in range(data.ncon):
            mujoco.mj_contactForce(model, data, c, force)
            ref.append(force[0])
        step_dims = {int(data.contact[c].dim) for c in range(data.ncon)}
        dims |= step_dims
        mixed += len(step_dims) > 1
        assert np.allclose(got, ref, rtol=1e-10, atol=1e-12)
    assert dims == {1, 3, 4, 6} and mixed >= 50  # cones side by side (the mixed path; one cone: the test above)


def test_raw_segmentation_reads_what_the_renderer_gives(scene):
    """The segmentation read with mjr_readPixels and one lookup equals mujoco.Renderer.render()'s, per pass
    (every object, each object alone, two together), over the frames of a 3-object scene."""
    from mov3d.scenes.simulate import _FrameRenderer, import_mujoco

    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string(scene[1].xml)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, 64, 64)
    body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{k}") for k in range(3)]
    body_to_obj = {b: k for k, b in enumerate(body_ids)}
    geom_obj = np.array([body_to_obj.get(int(b), -1) for b in model.geom_bodyid])
    draw = _FrameRenderer(mujoco, model, renderer, geom_obj, 3)
    assert draw.raw
    seen = set()
    try:
        for _ in range(8):
            for _ in range(25):
                mujoco.mj_step(model, data)
            for option in (draw.segment_option, draw._option((0,)), draw._option((1,)), draw._option((0, 2))):
                raw = draw.segment(data, 0, option, raw=True)
                ref = draw.segment(data, 0, option, raw=False)
                assert raw.shape == ref.shape and np.array_equal(raw, ref), ((raw != ref).sum(), raw.shape)
                seen |= set(np.unique(raw).tolist())
    finally:
        renderer.close()
    assert -1 in seen and len(seen & {0, 1, 2}) >= 2  # background and objects appeared


def test_raw_segmentation_with_more_ids_than_a_byte():
    """A pass of more than 255 geoms (ids past the red byte: the three-byte decoding) reads what
    mujoco.Renderer.render() gives, as the one-byte path does for smaller passes (the test above)."""
    from mov3d.scenes.simulate import _FrameRenderer, import_mujoco

    mujoco = import_mujoco()
    boxes = {k: "".join(f'<geom type="box" size="0.012 0.012 0.012" pos="{-0.3 + 0.04 * (i % 16):.3f} 0 '
                        f'{0.02 + 0.04 * (i // 16) + 0.5 * k:.3f}" group="{1 + k}"/>' for i in range(150))
             for k in range(2)}
    xml = f"""<mujoco><visual><quality offsamples="0"/></visual><worldbody>
      <camera name="cam" pos="0 -1.6 0.5" xyaxes="1 0 0 0 0 1"/>
      <body name="obj0">{boxes[0]}</body><body name="obj1">{boxes[1]}</body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    obj = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{k}"): k for k in range(2)}
    geom_obj = np.array([obj.get(int(b), -1) for b in model.geom_bodyid])
    renderer = mujoco.Renderer(model, 96, 96)
    try:
        draw = _FrameRenderer(mujoco, model, renderer, geom_obj, 2)
        raw = draw.segment(data, 0, draw.segment_option, raw=True)
        ref = draw.segment(data, 0, draw.segment_option, raw=False)
        assert renderer.scene.ngeom == 300
    finally:
        renderer.close()
    assert np.array_equal(raw, ref), (raw != ref).sum()
    assert {-1, 0, 1} <= set(np.unique(raw).tolist())  # both objects and the background in view


def test_offscreen_renderer_draws_what_mujoco_renderer_draws(scene):
    """Scenes render on one kept GL context (simulate.OffscreenRenderer): the picture and the segmentation
    equal mujoco.Renderer's (its own new context) pixel for pixel, for two models rendered one after the
    other on the same context, the first one's render context freed before the second is drawn."""
    from mov3d.scenes.simulate import OffscreenRenderer, _FrameRenderer, import_mujoco, picture_option

    mujoco = import_mujoco()
    other = generate_scene(SceneConfig(objects=(2, 2), **SMALL), 5)
    contexts = []
    for xml in (scene[1].xml, other.xml):
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        ours = OffscreenRenderer(mujoco, model, 64, 64)
        contexts.append(ours._gl_context)
        geom_obj = np.where(model.geom_bodyid > 0, 0, -1)
        mine, ref = _FrameRenderer(mujoco, model, ours, geom_obj, 1), None
        try:
            for _ in range(4):
                for _ in range(40):
                    mujoco.mj_step(model, data)
                ours.update_scene(data, camera=0, scene_option=picture_option(mujoco))
                picture = ours.render()
                segmentation = mine.segment(data, 0, mine.segment_option)
                with mujoco.Renderer(model, 64, 64) as theirs:
                    theirs.update_scene(data, camera=0, scene_option=picture_option(mujoco))
                    assert np.array_equal(picture, theirs.render())
                    ref = _FrameRenderer(mujoco, model, theirs, geom_obj, 1).segment(data, 0, mine.segment_option,
                                                                                    raw=False)
                assert np.array_equal(segmentation, ref)
                assert picture.std() > 5  # a real picture, not a cleared buffer
        finally:
            ours.close()
        ours.close()  # twice: nothing more to free
    assert contexts[0] is contexts[1]


def test_offscreen_renderer_refuses_a_frame_larger_than_the_buffer(scene):
    from mov3d.scenes.simulate import OffscreenRenderer, import_mujoco

    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string(scene[1].xml)
    with pytest.raises(MovError, match="offscreen buffer"):
        OffscreenRenderer(mujoco, model, model.vis.global_.offheight + 1, 64)
