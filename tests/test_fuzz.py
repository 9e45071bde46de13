"""Every file reader under seeded mutation: only a valid result or one clear MovError (the fast slice of
``python -m benchmarks fuzz``), plus the specific bad inputs that once escaped, each pinned."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mov3d.errors import MovError
from mov3d.testing.fuzz import Reader, classify, fuzz
from mov3d.testing.readers import READERS, reader

SLOW = {"checkpoint": 12, "detector": 20}  # each read builds a network


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_survives_mutations(name):
    report = fuzz(reader(name), SLOW.get(name, 40), seed=1)
    assert not report.bad, f"{report.summary()}; first: {report.bad[:3]}"
    assert report.counts["error"] > 0, "no mutation was refused: the harness did not reach the reader"


def test_harness_catches_what_it_must(tmp_path):
    """The classifier itself: an escaping exception, silent nonsense, a hang and an absurd allocation
    are each told apart from a clean MovError (a harness that cannot fail would prove nothing)."""
    f = tmp_path / "f"
    f.write_bytes(b"x")

    def hangs(path):
        import time
        time.sleep(5)

    cases = {"escaped": lambda p: {}["k"], "error": lambda p: (_ for _ in ()).throw(MovError("bad")),
             "hang": hangs, "memory": lambda p: np.ones(2**40, np.uint8),
             "nonsense": lambda p: -1}
    for expected, read in cases.items():
        r = Reader(expected, "f", lambda p: None, read, check=lambda v: (_ for _ in ()).throw(
            __import__("mov3d.testing.fuzz", fromlist=["Nonsense"]).Nonsense("negative")))
        assert classify(r, f, timeout_s=0.5, memory_gb=1.0)[0] == expected


# -- the cases the reliability issue listed, each pinned --------------------------------------------

def test_binvox_bad_scale_and_huge_dims(tmp_path):
    from mov3d.shapes.io import read_binvox

    for header in (b"#binvox 1\ndim 8 8 8\nscale -1\ndata\n", b"#binvox 1\ndim 8 8 8\nscale nan\ndata\n",
                   b"#binvox 1\ndim 8 8 8\nscale 0\ndata\n", b"#binvox 1\ndim 4194304 4194304 4194304\ndata\n"):
        path = tmp_path / "a.binvox"
        path.write_bytes(header + bytes([0, 255, 0, 255, 0, 2]))
        with pytest.raises(MovError):
            read_binvox(path)


def test_off_face_index_beyond_int64(tmp_path):
    from mov3d.shapes.io import load_mesh

    path = tmp_path / "m.off"
    path.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9223372036854775808\n")
    with pytest.raises(MovError, match="vertex that does not exist"):
        load_mesh(path)


def test_fifo_never_blocks_a_reader(tmp_path):
    from mov3d.acoustics.wav import read_wav
    from mov3d.config import read_config
    from mov3d.scenes.sample import SceneConfig

    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    for read in (read_wav, lambda p: read_config(SceneConfig, p)):
        assert classify(Reader("fifo", "x", None, read), fifo, timeout_s=5)[0] == "error"


def test_config_values_are_typed(tmp_path):
    from mov3d.config import read_config
    from mov3d.scenes.sample import SceneConfig

    for bad in ({"duration_s": float("inf")}, {"views": True}, {"sr": float("nan")}, {"fps": None},
                {"objects": "3"}, {"categories": [1, 2]}, [], {"width": 2.5}):
        path = tmp_path / "c.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(MovError):
            read_config(SceneConfig, path)
    path.write_text(json.dumps({"duration_s": 1, "objects": [1, 2]}))  # an int is a fine float; lists -> tuples
    config = read_config(SceneConfig, path)
    assert config.duration_s == 1.0 and config.objects == (1, 2)


def test_tracks_json_checked(tmp_path):
    from mov3d.tracking.tracks import TrackSet

    good = {"tracker": "gt", "size": [64, 48], "times": [0.0, 0.1], "notes": [],
            "tracks": [{"id": 1, "frames": [0, 1], "boxes": [[0, 0, 4, 4], [1, 1, 5, 5]], "scores": [1, 1]}]}
    path = tmp_path / "tracks.json"
    path.write_text(json.dumps(good))
    assert len(TrackSet.read_json(path).tracks[0]) == 2
    for key, value in (("frames", [0]), ("boxes", [[0, 0, 4], [1, 1, 5, 5]]), ("frames", [1, 0]),
                       ("boxes", [[4, 0, 0, 4], [1, 1, 5, 5]]), ("frames", [0, 7])):
        bad = json.loads(json.dumps(good))
        bad["tracks"][0][key] = value
        path.write_text(json.dumps(bad))
        with pytest.raises(MovError):
            TrackSet.read_json(path)
    path.write_text(json.dumps({**good, "times": [0.0, float("nan")]}))
    with pytest.raises(MovError):
        TrackSet.read_json(path)


def test_checkpoint_absurd_size_refused_before_allocation(tmp_path):
    import torch

    src = tmp_path / "src" / "last.pt"
    src.parent.mkdir()
    reader("checkpoint").make(src)
    ck = torch.load(src, weights_only=True)
    ck["model_args"]["res"] = 10**6
    torch.save(ck, tmp_path / "big.pt")
    from mov3d.models.checkpoint import load_checkpoint

    outcome = classify(Reader("big", "big.pt", None, load_checkpoint), tmp_path / "big.pt", memory_gb=1.0)
    assert outcome[0] == "error", outcome
    ck = torch.load(src, weights_only=True)
    name = next(k for k, v in ck["state_dict"].items() if v.is_floating_point())
    ck["state_dict"][name][...] = float("nan")
    torch.save(ck, tmp_path / "nan.pt")
    with pytest.raises(MovError, match="NaN"):
        load_checkpoint(tmp_path / "nan.pt")


def test_cli_errors_are_one_line(tmp_path):
    """Damaged inputs on the CLI: exit code 2 and one ``mov3d: error:`` line, never a traceback."""
    off = tmp_path / "m.off"
    off.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9223372036854775808\n")
    video = tmp_path / "v.mp4"
    reader("video").make(video)
    data = bytearray(video.read_bytes())
    data[8:12] = b"\xff\xfe\xfd\xfc"  # the ftyp brand
    data = data[:len(data) // 3]
    video.write_bytes(bytes(data))
    for argv in (["voxelize", str(off), "--out", str(tmp_path / "v.npz")],
                 ["track", str(video), "--tracker", "motion", "--quiet", "--out", str(tmp_path / "t")]):
        p = subprocess.run([sys.executable, "-m", "mov3d", *argv], capture_output=True, text=True, timeout=300)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("mov3d: error:"), (p.returncode,
                                                                                             p.stderr[-500:])
