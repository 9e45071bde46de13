import subprocess
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

from mov3d import __version__
from mov3d.cli import main
from mov3d.shapes.grid import VoxelGrid
from mov3d.shapes.io import read_binvox, save_mesh


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["shapes", "make", "--help"])
    assert "--res" in capsys.readouterr().out


def test_shapes_list(capsys):
    code, out, _ = run(capsys, "shapes", "list")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert len(names) >= 14 and "night_stand" in names and "hollow_box" in names


def test_shapes_make_writes_what_it_says(capsys, tmp_path):
    out_dir = tmp_path / "chair"
    code, out, _ = run(capsys, "shapes", "make", "chair", "--seed", "3", "--res", "24", "--out", str(out_dir))
    assert code == 0, out
    assert sorted(p.name for p in out_dir.iterdir()) == ["mesh.ply", "preview.png", "shape.json", "voxels.npz"]
    grid = VoxelGrid.load(out_dir / "voxels.npz")
    assert grid.res == 24 and grid.count > 0
    mesh = trimesh.load(out_dir / "mesh.ply")
    assert mesh.is_watertight
    # the mesh is in metres, like the grid: its longest side is the grid's edge (within a sample)
    assert abs(mesh.extents.max() - grid.size_m) < 0.05 * grid.size_m
    img = np.asarray(Image.open(out_dir / "preview.png").convert("L"))
    assert img.shape[0] >= 256 and img.std() > 10  # a picture, not a blank


def test_voxelize_off_and_binvox(capsys, tmp_path):
    mesh = trimesh.creation.box((2.0, 1.0, 1.0))
    save_mesh(tmp_path / "box.off", mesh)
    code, _, err = run(capsys, "voxelize", str(tmp_path / "box.off"), "--res", "16", "--out",
                       str(tmp_path / "box.binvox"))
    assert code == 0, err
    grid = read_binvox(tmp_path / "box.binvox")
    assert grid.count == 16 * 8 * 8
    code, _, _ = run(capsys, "voxelize", str(tmp_path / "box.off"), "--res", "16", "--out", str(tmp_path / "b.npz"))
    assert code == 0 and VoxelGrid.load(tmp_path / "b.npz") == grid


def _assert_clean_error(code, err, match):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mov3d: error:"), err
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("args,match", [
    (["shapes", "make", "chiar", "--out", "{tmp}/o"], "unknown shape category"),
    (["shapes", "make", "chair", "--res", "3", "--out", "{tmp}/o"], "between 4 and 256"),
    (["shapes", "make", "chair", "--res", "100000", "--out", "{tmp}/o"], "between 4 and 256"),
    (["shapes", "make", "chair", "--seed", "-2", "--out", "{tmp}/o"], "non-negative"),
    (["voxelize", "{tmp}/missing.off", "--out", "{tmp}/o.npz"], "not found"),
    (["voxelize", "{tmp}/trunc.off", "--out", "{tmp}/o.npz"], "truncated"),
    (["voxelize", "{tmp}/empty.off", "--out", "{tmp}/o.npz"], "empty"),
    (["voxelize", "{tmp}/holes.off", "--fill", "parity", "--out", "{tmp}/o.npz"], "not closed"),
    (["voxelize", "{tmp}/cube.off", "--out", "{tmp}/o.vox"], ".npz or .binvox"),
])
def test_bad_input_is_one_line_and_writes_nothing(capsys, tmp_path, args, match):
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    save_mesh(tmp_path / "cube.off", cube)
    text = (tmp_path / "cube.off").read_text()
    (tmp_path / "trunc.off").write_text(text[: len(text) // 2])
    (tmp_path / "empty.off").write_text("OFF\n0 0 0\n")
    holed = trimesh.Trimesh(cube.vertices, cube.faces[:-2])
    save_mesh(tmp_path / "holes.off", holed)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in args])
    _assert_clean_error(code, err, match)
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "something was written"


def test_flood_fill_accepts_a_mesh_with_a_small_hole(capsys, tmp_path):
    ball = trimesh.creation.icosphere(3)
    save_mesh(tmp_path / "holed.off", trimesh.Trimesh(ball.vertices, ball.faces[1:]))  # one small face gone
    code, _, err = run(capsys, "voxelize", str(tmp_path / "holed.off"), "--res", "16", "--fill", "parity",
                       "--out", str(tmp_path / "p.npz"))
    _assert_clean_error(code, err, "not closed")
    code, _, err = run(capsys, "voxelize", str(tmp_path / "holed.off"), "--res", "16", "--fill", "flood",
                       "--out", str(tmp_path / "h.npz"))
    assert code == 0, err
    assert run(capsys, "voxelize", str(tmp_path / "holed.off"), "--res", "16", "--out", str(tmp_path / "a.npz"))[0] == 0
    save_mesh(tmp_path / "ball.off", ball)
    assert run(capsys, "voxelize", str(tmp_path / "ball.off"), "--res", "16", "--fill", "parity",
               "--out", str(tmp_path / "b.npz"))[0] == 0
    flooded, exact = VoxelGrid.load(tmp_path / "h.npz").occupancy, VoxelGrid.load(tmp_path / "b.npz").occupancy
    # flood keeps every voxel the exact interior has, plus the voxels the surface touches
    assert not (exact & ~flooded).any()
    assert (flooded & exact).sum() / (flooded | exact).sum() > 0.8
    # auto (the default) outvotes the few rays through the hole: the closed ball's own voxels
    auto = VoxelGrid.load(tmp_path / "a.npz").occupancy
    assert (auto & exact).sum() / (auto | exact).sum() > 0.98


def test_existing_output_survives_a_failed_run(capsys, tmp_path):
    out_dir = tmp_path / "o"
    out_dir.mkdir()
    (out_dir / "keep.txt").write_text("mine")
    code, _, err = run(capsys, "shapes", "make", "nope", "--out", str(out_dir))
    assert code == 2
    assert [p.name for p in out_dir.iterdir()] == ["keep.txt"]
    code, _, _ = run(capsys, "shapes", "make", "mug", "--res", "8", "--out", str(out_dir))
    assert code == 0 and (out_dir / "keep.txt").read_text() == "mine" and (out_dir / "voxels.npz").exists()


def test_console_entry_point_exits_nonzero_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mov3d", "shapes", "make", "sofaa", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("mov3d: error: unknown shape category 'sofaa'")
    assert "Traceback" not in proc.stderr


def test_bench_list(capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(__import__("pathlib").Path(__file__).parents[1]))
    code, out, _ = run(capsys, "bench", "list")
    assert code == 0 and "voxelize" in out


def test_benchmark_bad_input_is_one_line_without_traceback(tmp_path):
    root = __import__("pathlib").Path(__file__).parents[1]
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "box_oracles", "--model", str(tmp_path / "nope.pt"),
                           "--sets", "real"], capture_output=True, text=True, timeout=120, cwd=root)
    assert proc.returncode == 2
    assert proc.stderr.startswith("benchmarks box_oracles: error: ") and "nope.pt" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


# -- sound ----------------------------------------------------------------------------------------

def _slab_file(tmp_path):
    occ = np.zeros((12, 12, 12), bool)
    occ[1:11, 3:9, 4:8] = True
    VoxelGrid(occ, 0.3).save(tmp_path / "slab.npz")
    return tmp_path / "slab.npz"


def test_sound_modes_and_hit(capsys, tmp_path, monkeypatch):
    import soundfile as sf

    monkeypatch.setenv("MOV3D_CACHE", str(tmp_path / "cache"))
    voxels = _slab_file(tmp_path)
    code, out, err = run(capsys, "sound", "modes", str(voxels), "--material", "glass", "--out", str(tmp_path / "m.npz"))
    assert code == 0, err
    with np.load(tmp_path / "m.npz") as d:
        assert {"frequencies_hz", "damping", "mode_shapes"} <= set(d.files)
        assert np.all(np.diff(d["frequencies_hz"]) >= 0) and d["mode_shapes"].shape[1] == 3
    code, out, err = run(capsys, "sound", "hit", str(tmp_path / "m.npz"), "--point", "0,0,0.05", "--direction",
                         "0,0,-1", "--impulse", "0.02", "--duration", "1.5", "--out", str(tmp_path / "h.wav"),
                         "--png", str(tmp_path / "h.png"))
    assert code == 0, err
    y, sr = sf.read(tmp_path / "h.wav")
    assert sr == 44100 and len(y) == int(1.5 * 44100) and np.abs(y).max() > 0
    assert (tmp_path / "h.png").stat().st_size > 10_000


def test_sound_materials(capsys):
    code, out, _ = run(capsys, "sound", "materials")
    assert code == 0 and "polycarbonate" in out and "granite" in out


@pytest.mark.parametrize("args,match", [
    (["sound", "modes", "{tmp}/slab.npz", "--material", "mithril", "--out", "{tmp}/m.npz"], "unknown material"),
    (["sound", "modes", "{tmp}/empty.npz", "--material", "steel", "--out", "{tmp}/m.npz"], "empty"),
    (["sound", "modes", "{tmp}/missing.npz", "--material", "steel", "--out", "{tmp}/m.npz"], "not found"),
    (["sound", "hit", "{tmp}/slab.npz", "--point", "0,0,0", "--direction", "0,0,1", "--out", "{tmp}/h.wav"],
     "not a modes file"),
])
def test_sound_bad_input(capsys, tmp_path, args, match):
    _slab_file(tmp_path)
    VoxelGrid(np.zeros((8, 8, 8), bool)).save(tmp_path / "empty.npz")
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in args])
    _assert_clean_error(code, err, match)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("point,impulse,match", [("nan,0,0", "0.01", "finite"), ("0,0,0.05", "0", "impulse"),
                                                 ("0,0,3", "0.01", "voxel edges from")])
def test_sound_hit_bad_hits(capsys, tmp_path, monkeypatch, point, impulse, match):
    monkeypatch.setenv("MOV3D_CACHE", str(tmp_path / "cache"))
    voxels = _slab_file(tmp_path)
    assert run(capsys, "sound", "modes", str(voxels), "--material", "steel", "--out", str(tmp_path / "m.npz"))[0] == 0
    code, _, err = run(capsys, "sound", "hit", str(tmp_path / "m.npz"), "--point", point, "--direction", "0,0,1",
                       "--impulse", impulse, "--out", str(tmp_path / "h.wav"))
    _assert_clean_error(code, err, match)
    assert not (tmp_path / "h.wav").exists()


# -- synth / view ---------------------------------------------------------------------------------

def test_synth_and_view(capsys, tmp_path):
    out = tmp_path / "ds"
    code, text, err = run(capsys, "synth", "scenes", "--n", "1", "--out", str(out), "--size", "64x64", "--duration",
                          "0.4", "--fps", "10", "--objects", "1", "--categories", "table", "--quiet")
    assert code == 0, err
    assert "1 samples made" in text and "per stage" in text
    code, text, err = run(capsys, "view", str(out / "scene_000000"), "--out", str(tmp_path / "sheet.png"))
    assert code == 0, err
    assert (tmp_path / "sheet.png").stat().st_size > 20_000


@pytest.mark.parametrize("args,match", [
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--objects", "0"], "objects must be"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--objects", "1-5"], "objects must be"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--materials", "cheese"], "unknown material"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--categories", "spaceship"], "unknown shape category"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--meshes", "{tmp}/none.obj"], "not found"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--size", "65x64"], "even"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--config", "{tmp}/bad.json"], "not JSON"),
    (["synth", "scenes", "--n", "1", "--out", "{tmp}/x", "--shard", "3/2"], "--shard"),
    (["view", "{tmp}"], "not a mov3d sample"),
])
def test_synth_bad_input(capsys, tmp_path, args, match):
    (tmp_path / "bad.json").write_text("{not json")
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in args])
    _assert_clean_error(code, err, match)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_model_summary(capsys):
    code, out, _ = run(capsys, "model", "summary", "tiny", "--json")
    rows = __import__("json").loads(out)
    assert code == 0 and {r["model"] for r in rows} >= {"3d-mov-av (mfb)", "tl+audio", "r2n2", "mean-shape"}
    assert all(r["parameters"] > 0 for r in rows if r["model"] != "mean-shape")
    code, _, err = run(capsys, "model", "summary", "huge")
    _assert_clean_error(code, err, "unknown preset")


def test_train_bad_input(capsys, tmp_path):
    code, _, err = run(capsys, "train", "--preset", "gigantic", "--data", str(tmp_path), "--out", str(tmp_path / "r"))
    _assert_clean_error(code, err, "unknown preset")
    code, _, err = run(capsys, "train", "--data", str(tmp_path), "--out", str(tmp_path / "r"))
    _assert_clean_error(code, err, "not a mov3d dataset")
    assert not (tmp_path / "r").exists()


def test_key_value_reads_json_values_and_refuses_a_bare_word():
    from mov3d.config import key_value
    from mov3d.errors import ParameterError

    assert key_value("n_mels=32") == ("n_mels", 32)
    assert key_value("stitch=false") == ("stitch", False)
    assert key_value("loudness_ref=frames") == ("loudness_ref", "frames")
    assert key_value("size=[1, 2]") == ("size", [1, 2])
    for bad in ("n_mels", "=3"):
        with pytest.raises(ParameterError, match="KEY=VALUE"):
            key_value(bad)


def test_train_preset_recipe_fills_only_flags_not_given(monkeypatch, tmp_path):
    import mov3d.train.trainer as trainer
    from mov3d.models.presets import RECIPES

    seen = []

    def fake_train(config, out, progress=True):
        seen.append(config)
        return {"seconds": 0.0}

    monkeypatch.setattr(trainer, "train", fake_train)
    data = str(tmp_path / "data")
    assert main(["train", "--data", data, "--out", str(tmp_path / "a"), "--preset", "best", "--quiet"]) == 0
    assert main(["train", "--data", data, "--out", str(tmp_path / "b"), "--preset", "best", "--augment", "none",
                 "--epochs", "0", "0", "2", "--quiet"]) == 0
    assert main(["train", "--data", data, "--out", str(tmp_path / "c"), "--quiet"]) == 0
    best, overridden, plain = seen
    for key, value in RECIPES["best"].items():
        assert getattr(best, key) == (tuple(value) if isinstance(value, list) else value)
    assert best.preset == "best" and best.window == 0  # the preset's window (10)
    assert overridden.augment == "none" and tuple(overridden.epochs) == (0, 0, 2)
    assert overridden.max_items == RECIPES["best"]["max_items"]  # the flags not given still follow the recipe
    assert plain.preset == "tiny" and plain.augment == "shift" and plain.max_items == 0  # no recipe: the defaults


def test_demo_reconstructs_its_scene_and_makes_it_again_for_another_seed(capsys, tmp_path):
    # the README's main job: a scene made, every object reconstructed, a report; the same --out with another
    # --seed makes that seed's scene in its place (it used to reconstruct the old one again, silently)
    import json

    code, out, _ = run(capsys, "demo", "--out", str(tmp_path), "--seed", "1")
    assert code == 0 and "1/2 generating" in out and (tmp_path / "reconstruction" / "report.html").is_file()
    assert json.loads((tmp_path / "scene" / "meta.json").read_text())["seed"] == 1
    assert "voxel IoU" in out
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path), "--seed", "4")
    assert code == 0 and "holds the scene of --seed 1" in out and "1/2 generating" in out
    assert json.loads((tmp_path / "scene" / "meta.json").read_text())["seed"] == 4
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path), "--seed", "4")
    assert code == 0 and "generating" not in out  # the same seed: its scene is reused
