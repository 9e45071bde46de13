"""scripts/foreign_scenes.py: test videos from another engine and renderer (pybullet), in mov3d's scene layout.

The boxes are held to an independent projection of each object's position through pybullet's camera matrices
(OpenGL's conventions, done here in numpy), the soundtrack's onsets to the impacts Bullet reported, and the
files to mov3d's own readers, so that `python -m benchmarks tracking` scores what the script writes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

pybullet = pytest.importorskip("pybullet")  # the dev extra installs it (scripts/setup.sh --dev)

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "foreign_scenes.py"


def _module():
    spec = importlib.util.spec_from_file_location("foreign_scenes", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    fs = _module()
    root = tmp_path_factory.mktemp("foreign")
    assert fs.main(["--out", str(root), "--n", "3", "--seed", "4", "--size", "96"]) == 0
    return fs, root


def _project(meta: dict, frame: int, point) -> tuple[float, float]:
    cam = meta["camera"]
    yaw, *target = cam["path"][frame]
    view = np.array(pybullet.computeViewMatrixFromYawPitchRoll(target, cam["distance"], yaw, cam["pitch"], 0, 2))
    proj = np.array(pybullet.computeProjectionMatrixFOV(cam["fov_deg"], 1.0, 0.02, 20.0))
    clip = proj.reshape(4, 4).T @ view.reshape(4, 4).T @ np.array([*point, 1.0])  # column-major, as OpenGL's
    x, y = clip[:2] / clip[3]
    w, h = meta["config"]["width"], meta["config"]["height"]
    return (x + 1) / 2 * w, (1 - y) / 2 * h


def test_boxes_hold_each_object_where_the_camera_sees_it(scenes):
    _, root = scenes
    checked = 0
    for d in sorted(root.glob("scene_*")):
        meta = json.loads((d / "meta.json").read_text())
        w, h = meta["config"]["width"], meta["config"]["height"]
        for obj in meta["objects"]:
            assert len(obj["boxes"]) == len(obj["positions"]) == meta["n_frames"]
            inside = []
            for f, (box, pos) in enumerate(zip(obj["boxes"], obj["positions"], strict=True)):
                x0, y0, x1, y1 = box
                if x1 <= x0:  # not in view
                    continue
                assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
                u, v = _project(meta, f, pos)
                inside.append(x0 - 2 <= u <= x1 + 2 and y0 - 2 <= v <= y1 + 2)
            if inside:
                # the body's origin lies inside its visible box (a concave or hidden body may put it outside)
                assert np.mean(inside) >= 0.8, (d.name, obj["source"])
                checked += 1
    assert checked >= 3


def test_the_soundtrack_rings_at_the_impacts(scenes):
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.onsets import detect_onsets

    _, root = scenes
    for d in sorted(root.glob("scene_*")):
        meta = json.loads((d / "meta.json").read_text())
        reader = VideoReader(d / "video.mp4")
        frames = list(reader.frames())
        assert len(frames) == meta["n_frames"] and frames[0][1].shape == (96, 96, 3)
        assert abs(reader.nominal_fps - meta["fps"]) < 1e-6
        impacts = sorted((i for o in meta["objects"] for i in o["impacts"]), key=lambda i: -i["delta_v_m_s"])
        assert impacts, d.name  # everything falls onto the floor
        onsets = detect_onsets(reader.audio(44100), 44100)
        assert np.abs(onsets - impacts[0]["time_s"]).min() <= 0.05  # the hardest impact is heard where it is
        assert all(0 < i["time_s"] <= meta["duration_s"] for i in impacts)


def test_a_seed_gives_the_same_scene_and_a_rerun_keeps_what_is_there(scenes, tmp_path):
    fs, root = scenes
    again = fs.make_scene(tmp_path / "s", 4, 1, 96)
    assert again == json.loads((root / "scene_00001" / "meta.json").read_text())
    stamp = (root / "scene_00000" / "video.mp4").stat().st_mtime_ns
    assert fs.main(["--out", str(root), "--n", "3", "--seed", "4", "--size", "96"]) == 0
    assert (root / "scene_00000" / "video.mp4").stat().st_mtime_ns == stamp
    assert fs.main(["--out", str(root), "--n", "3", "--seed", "5", "--size", "96"]) == 2  # another set: refused
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "manifest.json").write_text("{not json")
    assert fs.main(["--out", str(tmp_path / "bad"), "--n", "1"]) == 2  # refused, nothing made
    assert sorted(p.name for p in (tmp_path / "bad").iterdir()) == ["manifest.json"]
    assert fs.main(["--out", str(tmp_path / "odd"), "--n", "1", "--size", "15"]) == 2


def test_the_tracking_benchmark_reads_the_set_and_counts_objects(scenes):
    from benchmarks.tracking import run

    _, root = scenes
    out = run(["--data", str(root), "--splits", "test", "--trackers", "gt"])
    assert out["scenes"] == 3
    assert out["object_count"]["gt"]["right_share"] == 1.0
    assert [r["mota"] for r in out["table"] if r["scenes"] == "all"] == [1.0]
