"""The shape bank: made once, drawn from by scenes and single-view samples with no modal solve, the
two protocols, determinism, resume, and bad input."""

import json
import shutil

import numpy as np
import pytest

from mov3d.datasets.bank import BankConfig, open_bank
from mov3d.datasets.synth import synth
from mov3d.errors import MovError, ParameterError
from mov3d.scenes.sample import SceneConfig, split_of_shape
from mov3d.scenes.single import SingleConfig

BANK = dict(res=16, mesh_res=24, categories=["mug", "table", "bowl"], materials=["wood", "steel"],
            split_fractions=(0.5, 0.25, 0.25))
SCENE = dict(objects=(1, 2), width=64, height=64, duration_s=0.6, fps=15, res=16, materials=["wood", "steel"],
             split_fractions=(0.5, 0.25, 0.25))


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    root = tmp_path_factory.mktemp("bank") / "bank"
    summary = synth("bank", root, n=8, seed=0, config=BankConfig(**BANK), progress=False)
    # 8 shapes at one reference Poisson ratio, and the floor plate at wood's
    assert summary["made"] == 8 and summary["modal_solves"] == 8 + 1
    return root


def test_bank_entries_are_split_by_shape_and_resume_for_free(bank):
    manifest = json.loads((bank / "manifest.json").read_text())
    assert manifest["kind"] == "bank" and len(manifest["splits"]) == 8
    assert set(manifest["splits"].values()) == {"train", "val", "test"}
    for name, split in manifest["splits"].items():
        info = json.loads((bank / name / "shape.json").read_text())
        assert info["split"] == split == split_of_shape(info["category"], info["shape_seed"], BANK["split_fractions"])
    again = synth("bank", bank, n=8, seed=0, config=BankConfig(**BANK), progress=False)
    assert again["made"] == 0 and again["already_there"] == 8 and again["modal_solves"] == 0


def test_a_bank_is_deterministic(bank, tmp_path):
    other = tmp_path / "again"
    synth("bank", other, n=3, seed=0, config=BankConfig(**BANK), progress=False)
    for name in ("shape_000000", "shape_000001", "shape_000002"):
        for file in ("voxels.npz", "shape.json"):
            assert (other / name / file).read_bytes() == (bank / name / file).read_bytes(), (name, file)
    assert {p.name for p in (other / "modes").iterdir()} <= {p.name for p in (bank / "modes").iterdir()}


def test_scenes_from_a_warm_bank_solve_nothing_and_keep_shapes_in_their_split(bank, tmp_path):
    out = tmp_path / "scenes"
    summary = synth("scenes", out, n=4, seed=2, config=SceneConfig(**SCENE, bank=str(bank)), progress=False)
    assert summary["made"] == 4 and summary["modal_solves"] == 0  # counted per object and floor
    splits = json.loads((bank / "manifest.json").read_text())["splits"]
    for scene in sorted(out.glob("scene_*")):
        meta = json.loads((scene / "meta.json").read_text())
        assert meta["config"]["protocol"] == "unseen-shape"
        for obj in meta["objects"]:
            entry = obj["shape_params"]["bank_entry"]
            assert splits[entry] == meta["split"]  # unseen-shape: no shape in two splits
            truth = np.load(scene / "voxels" / f"{obj['name']}.npz")["occupancy"]
            assert np.array_equal(truth, np.load(bank / entry / "voxels.npz")["occupancy"])
    # `mov3d view DATASET`: a grid of the scenes' middle frames, 4 to a row
    from PIL import Image

    from mov3d.cli import main

    assert main(["view", str(out), "--n", "3", "--out", str(tmp_path / "grid.png")]) == 0
    assert Image.open(tmp_path / "grid.png").size == (4 * 64, 64)
    assert main(["view", str(bank)]) == 2  # a bank is no scene dataset: one clear error


def test_seen_shape_draws_every_split_from_the_whole_bank(bank, tmp_path):
    b = open_bank(bank)
    everything = {e["name"] for e in b.entries}
    for split in ("train", "val", "test"):
        assert {e["name"] for e in b.candidates(split=split, protocol="seen-shape")} == everything
        assert {e["split"] for e in b.candidates(split=split, protocol="unseen-shape")} == {split}
    out = tmp_path / "seen"
    synth("scenes", out, n=3, seed=5, config=SceneConfig(**SCENE, bank=str(bank), protocol="seen-shape"),
          progress=False)
    assert json.loads((out / "manifest.json").read_text())["config"]["protocol"] == "seen-shape"


def test_single_view_from_a_bank(bank, tmp_path):
    config = SingleConfig(views=2, hits=1, image_size=48, res=16, mesh_res=24, materials=["wood"], bank=str(bank),
                          split_fractions=(0.5, 0.25, 0.25), hit_duration_s=0.5)
    summary = synth("single", tmp_path / "sv", n=2, seed=1, config=config, progress=False)
    assert summary["made"] == 2 and summary["modal_solves"] == 0


def test_bad_input(bank, tmp_path):
    with pytest.raises(MovError, match="another dataset"):  # a bank made with another config
        synth("bank", bank, n=8, seed=0, config=BankConfig(**{**BANK, "materials": ["glass"]}), progress=False)
    with pytest.raises(ParameterError, match="give a --bank"):
        SceneConfig(**SCENE, protocol="seen-shape").validate()
    with pytest.raises(ParameterError, match="protocol must be one of"):
        SceneConfig(**SCENE, bank=str(bank), protocol="seen").validate()
    with pytest.raises(ParameterError, match="16³ shapes"):
        SceneConfig(**{**SCENE, "res": 32}, bank=str(bank)).validate()
    not_a_bank = tmp_path / "scenes"
    synth("scenes", not_a_bank, n=1, seed=0, config=SceneConfig(**SCENE), progress=False)
    with pytest.raises(MovError, match="not a shape bank"):
        SceneConfig(**SCENE, bank=str(not_a_bank)).validate()
    # the bank's tables are all in val (its draws): test scenes of tables cannot be made, which is
    # found when the config is checked, before anything is written
    assert {e["split"] for e in open_bank(bank).entries if e["category"] == "table"} == {"val"}
    with pytest.raises(MovError, match="no train shape"):
        synth("scenes", tmp_path / "tables", n=2, seed=0, config=SceneConfig(**{**SCENE, "categories": ["table"]},
                                                                            bank=str(bank)), progress=False)
    assert not (tmp_path / "tables").exists()


def test_a_mesh_folder_with_broken_files(tmp_path):
    from mov3d.datasets.bank import mesh_files
    from mov3d.shapes.categories import make_shape

    folder = tmp_path / "meshes"
    folder.mkdir()
    make_shape("mug", 1).mesh(24).export(folder / "mug.ply")
    (folder / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n")  # truncated
    (folder / "notes.txt").write_text("not a mesh")
    files = mesh_files([folder])
    assert [p.split("/")[-1] for p in files] == ["broken.off", "mug.ply"]
    # --n 0: the mesh files alone, no procedural shape
    summary = synth("bank", tmp_path / "bank", n=0, seed=0, config=BankConfig(**{**BANK, "meshes": files}),
                    progress=False)
    assert list(summary["skipped"]) == [files[0]] and "broken.off" in files[0]
    manifest = json.loads((tmp_path / "bank" / "manifest.json").read_text())
    assert list(manifest["skipped"]) == [files[0]] and manifest["skipped"][files[0]]
    assert (tmp_path / "bank" / "mesh_000001" / "voxels.npz").is_file()  # the good mesh is in
    assert not (tmp_path / "bank" / "mesh_000000").exists()
    assert sorted(manifest["splits"]) == ["mesh_000000", "mesh_000001"]
    with pytest.raises(ParameterError, match="at least 1"):  # nothing at all to make
        synth("bank", tmp_path / "nothing", n=0, seed=0, config=BankConfig(**BANK), progress=False)
    assert not (tmp_path / "nothing").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(MovError, match="holds no mesh file"):
        mesh_files([empty])
    shutil.rmtree(empty)
    with pytest.raises(MovError, match="not found"):
        mesh_files([empty])


def test_each_ratio_banks_solve_every_material_exactly(tmp_path):
    from mov3d.acoustics.modal import modal_model
    from mov3d.shapes.grid import VoxelGrid

    config = BankConfig(**{**BANK, "ratios": "each"})
    summary = synth("bank", tmp_path / "bank", n=2, seed=0, config=config, progress=False)
    assert summary["modal_solves"] == 2 * 2 + 1  # wood's and steel's ratios, and the floor
    scenes = SceneConfig(**{**SCENE, "split_fractions": (1.0, 0.0, 0.0)}, bank=str(tmp_path / "bank"),
                         protocol="seen-shape")
    assert synth("scenes", tmp_path / "s", n=2, seed=0, config=scenes, progress=False)["modal_solves"] == 0
    glass = SceneConfig(**{**SCENE, "split_fractions": (1.0, 0.0, 0.0), "materials": ["glass"]},
                        bank=str(tmp_path / "bank"), protocol="seen-shape")
    assert synth("scenes", tmp_path / "g", n=1, seed=0, config=glass, progress=False)["modal_solves"] >= 1
    # a one-ratio bank's sounds come from its reference solve, whatever the material
    occ = np.load(tmp_path / "bank" / "shape_000000" / "voxels.npz")["occupancy"]
    one = modal_model(VoxelGrid(occ, 0.2), "steel", poisson_ratio=0.28, use_cache=False)
    exact = modal_model(VoxelGrid(occ, 0.2), "steel", use_cache=False)  # steel's own ν = 0.29
    k = min(one.n_modes, exact.n_modes)
    assert 0 < np.median(np.abs(one.frequencies_hz[:k] / exact.frequencies_hz[:k] - 1)) < 0.01


def test_a_dataset_follows_its_bank_to_another_folder(bank, tmp_path):
    """A scene set extended with its bank copied elsewhere continues (the bank's content, not its path,
    names it); another bank at that path is refused, and the old path's bank still counts for a set
    made before banks were fingerprinted."""
    from mov3d.datasets.synth import bank_identity

    out = tmp_path / "scenes"
    synth("scenes", out, n=1, seed=2, config=SceneConfig(**SCENE, bank=str(bank)), progress=False)
    moved = tmp_path / "moved" / "bank"
    shutil.copytree(bank, moved)
    assert bank_identity(moved) == bank_identity(bank)
    summary = synth("scenes", out, n=2, seed=2, config=SceneConfig(**SCENE, bank=str(moved)), progress=False)
    assert summary["made"] == 1
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["bank"] == str(moved) and manifest["bank_id"] == bank_identity(bank)
    other = tmp_path / "other"
    synth("bank", other, n=8, seed=1, config=BankConfig(**BANK), progress=False)
    with pytest.raises(MovError, match="another dataset"):
        synth("scenes", out, n=3, seed=2, config=SceneConfig(**SCENE, bank=str(other)), progress=False)
    # a manifest without the fingerprint (made before): the bank at its recorded path is compared
    del manifest["bank_id"]
    manifest["config"]["bank"] = str(bank)
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert synth("scenes", out, n=2, seed=2, config=SceneConfig(**SCENE, bank=str(moved)),
                 progress=False)["made"] == 0


def test_reconstruct_names_known_shapes_by_their_sound(bank, tmp_path, capsys):
    """`mov3d reconstruct --known-shapes BANK`: an object heard clearly takes its bank shape (whatever the
    network says: here an untrained one), named by its modal comb; the others keep the network's voxels."""
    import torch

    from mov3d.acoustics.signature import KnownShapes
    from mov3d.datasets.inputs import InputSpec
    from mov3d.models.checkpoint import save_checkpoint
    from mov3d.models.mov3d_net import build_model
    from mov3d.reconstruct import reconstruct

    config = SceneConfig(**{**SCENE, "materials": ["steel"], "duration_s": 1.5, "objects": (1, 1)}, bank=str(bank),
                         protocol="seen-shape")
    synth("scenes", tmp_path / "ds", n=2, seed=3, config=config, progress=False)
    torch.manual_seed(0)
    args = {"variant": "av", "res": 16, "image_size": 84, "channels": (4, 8, 8), "embed_dim": 16}
    model = build_model("3d-mov", **args).eval()
    save_checkpoint(tmp_path / "m.pt", model, model_name="3d-mov", model_args=args, input_spec=InputSpec(),
                    config={"preset": "tiny", "window": 4}, threshold=0.5)
    known = KnownShapes.from_bank(bank)
    assert len(known.names) == 8 and known.grids.shape == (8, 16, 16, 16)
    by_sound = 0
    for scene in sorted((tmp_path / "ds").glob("scene_*")):
        meta = json.loads((scene / "meta.json").read_text())
        result = reconstruct(scene / "video.mp4", tmp_path / scene.name, model=tmp_path / "m.pt", tracker="gt",
                             progress=False, known_shapes=bank)
        assert result["known_shapes"] == str(bank.resolve())
        for obj in result["objects"]:
            truth = next(o for o in meta["objects"] if o["name"] == obj["ground_truth_object"])
            found = obj["known_shape"]
            p = np.load(tmp_path / scene.name / f"{obj['name']}.npz")["probability"]
            if obj["shape_by"] == "sound":
                by_sound += 1
                assert found["trusted"] and found["heard"] == "source" and found["margin"] >= 1.0
                assert found["name"] == truth["shape_params"]["bank_entry"]  # named right
                assert np.array_equal(p > 0.5, known.grids[known.names.index(found["name"])])
                assert obj["ground_truth"]["iou"] == 1.0
                page = (tmp_path / scene.name / "report.html").read_text()
                assert f"<b>{found['name']}</b>" in page and "a known shape named by its sound" in page
            else:
                assert not found["trusted"]
    assert by_sound >= 1  # steel rings clearly: at least one of the two objects is named by its sound
    # `mov3d sound match SOUND --known-shapes BANK`: the same vote from a sound file and its impact times
    from mov3d.cli import main

    meta = json.loads((scene / "meta.json").read_text())
    times = ",".join(str(i["time_s"]) for i in meta["objects"][0]["impacts"])
    capsys.readouterr()
    assert main(["sound", "match", str(scene / "sources" / "obj0.flac"), "--known-shapes", str(bank), "--onsets",
                 times, "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert said["name"] == found["name"] and said["margin"] >= 0 and len(said["ranking"]) == 5
    assert said["ranking"][0]["name"] == said["name"]
    with pytest.raises(SystemExit) as exit_:  # argparse's own usage error
        main(["sound", "match", str(scene / "sources" / "obj0.flac"), "--known-shapes", str(bank), "--onsets=-1"])
    assert exit_.value.code == 2 and "non-negative seconds" in capsys.readouterr().err
    assert main(["sound", "match", str(tmp_path / "none.wav"), "--known-shapes", str(bank)]) == 2  # one clear line
    with pytest.raises(ParameterError, match="--res 32"):
        other = {**args, "res": 32}
        save_checkpoint(tmp_path / "m32.pt", build_model("3d-mov", **other), model_name="3d-mov", model_args=other,
                        input_spec=InputSpec(), config={"preset": "tiny", "window": 4}, threshold=0.5)
        reconstruct(scene / "video.mp4", tmp_path / "bad", model=tmp_path / "m32.pt", tracker="gt", progress=False,
                    known_shapes=bank)
    assert not (tmp_path / "bad").exists()  # refused before anything is written
