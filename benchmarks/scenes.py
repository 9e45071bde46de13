"""Seconds per Sound20K-style scene (3 s, 3 objects, 256², 30 fps), broken down by stage, against
MuJoCo's own bare step-and-render loop for the same scene in the same run (the overhead ratio).

Stages: shapes (program, voxels, mesh), simulate (physics + impact detection), render (RGB,
segmentation, one amodal mask per object), modal solves cold (empty cache) and cached (second run
of the same scene), synthesis, encoding (H.264 + AAC) and writing. The bare loop steps the same
MJCF and renders one RGB frame per video frame (the same picture: every object and distractor), nothing
else. Scenes per hour and the time of a
20,000-scene run follow from the mean cold time (every scene draws new shapes, so its solves are
cold).

``--bank BANK --decimation``: the same scenes drawn with every triangle and with at most 2,000
(``SceneConfig.render_faces``): render time, object-mask IoU and frame difference between the two.

``--threads worker`` (the default) times both loops as a ``mov3d synth`` worker runs: one llvmpipe (CPU
OpenGL) thread and one BLAS thread (``datasets.synth``'s workers get those, two workers on two cores);
``--threads default`` leaves the process's defaults (llvmpipe one thread a core; figures before session 27).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import best_of


def _bare_loop(xml: str, duration_s: float, fps: int, width: int, height: int) -> float:
    import mujoco

    from mov3d.scenes.simulate import picture_option

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height, width)
    picture = picture_option(mujoco)  # the same picture as the scene's (MuJoCo's default hides groups 3+)
    steps_per_frame = int(round(1 / fps / model.opt.timestep))
    start = time.perf_counter()
    for _ in range(int(round(duration_s * fps))):
        for _ in range(steps_per_frame):
            mujoco.mj_step(model, data)
        renderer.update_scene(data, camera="cam", scene_option=picture)
        renderer.render()
    seconds = time.perf_counter() - start
    renderer.close()
    return seconds


def _renderer_setup(xml: str, width: int, height: int, repeat: int = 3) -> dict:
    """Seconds to make a scene's renderer and draw its first frame: ``mujoco.Renderer`` (a new GL context each
    time, as scenes did before) against :class:`~mov3d.scenes.simulate.OffscreenRenderer` (this process's
    kept GL context, as scenes do now), best of ``repeat`` each."""
    import mujoco

    from mov3d.scenes.simulate import OffscreenRenderer, picture_option

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    picture = picture_option(mujoco)

    def first_frame(make):
        renderer = make()
        renderer.update_scene(data, camera=0, scene_option=picture)
        renderer.render()
        renderer.close()

    new, _ = best_of(lambda: first_frame(lambda: mujoco.Renderer(model, height, width)), repeat)
    kept, _ = best_of(lambda: first_frame(lambda: OffscreenRenderer(mujoco, model, height, width)), repeat)
    return {"new_gl_context_s": round(new, 3), "kept_gl_context_s": round(kept, 3),
            "saved_per_scene_s": round(new - kept, 3)}


def run(argv: list[str]) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from mov3d.scenes import sample as scene_sample

    parser = argparse.ArgumentParser(prog="python -m benchmarks scenes", description=__doc__)
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", default=None, help="a shape bank (mov3d synth bank): time scenes drawn from it "
                        "(warm: no modal solve, no shape making) against the bare loop")
    parser.add_argument("--warmup", type=int, default=1, help="with --bank: scenes drawn first and not counted "
                        "(a worker's first scene pays its imports and first reads once; default 1)")
    parser.add_argument("--decimation", action="store_true", help="with --bank: each scene drawn with every "
                        "triangle and with at most 2,000 (SceneConfig.render_faces), same physics: the render time "
                        "of each and how far their object masks and frames differ")
    parser.add_argument("--threads", choices=("worker", "default"), default="worker",
                        help="worker: one llvmpipe and one BLAS thread, as a synth worker has (default); "
                             "default: this process's own")
    args = parser.parse_args(argv)
    if args.threads == "worker":
        # read by Mesa when this process makes its first GL context (none made yet)
        os.environ.setdefault("LP_NUM_THREADS", "1")
        import cv2  # noqa: F401 - its own OpenBLAS, loaded now so that the limit below holds it too
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return {**_run(args, scene_sample), "threads": _threads()}
    return {**_run(args, scene_sample), "threads": _threads()}


def _threads() -> dict:
    """The thread settings the loops ran with."""
    from threadpoolctl import threadpool_info

    return {"LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "one a core"),
            "thread_pools": {Path(i["filepath"]).name: int(i["num_threads"]) for i in threadpool_info()}}


def _run(args, scene_sample) -> dict:
    if args.bank and args.decimation:
        return _decimation(args, scene_sample)
    if args.bank:
        return _from_bank(args, scene_sample)

    config = scene_sample.SceneConfig(objects=(3, 3))
    rows = []
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        os.environ["MOV3D_CACHE"] = cache
        for i in range(args.scenes):
            seed = scene_sample.sample_seed(args.seed, i)
            start = time.perf_counter()
            result = scene_sample.generate_scene(config, seed)
            write = scene_sample.write_scene(os.path.join(out, f"s{i}"), result)
            total = time.perf_counter() - start
            again = time.perf_counter()
            cached = scene_sample.generate_scene(config, seed)
            cached_total = time.perf_counter() - again
            bare = _bare_loop(result.xml, config.duration_s, config.fps, config.width, config.height)
            row = {k: round(v, 3) for k, v in result.timings.items()}
            stages = sum(v for k, v in result.timings.items() if k.endswith("_s"))  # not the counts
            row.update({"encode_and_write_s": round(total - stages, 3),
                        "encode_s": round(write["encode_s"], 3), "total_cold_s": round(total, 3),
                        "modal_cached_s": round(cached.timings["modal_s"], 3),
                        "total_cached_s": round(cached_total, 3), "bare_mujoco_step_render_s": round(bare, 3),
                        "overhead_ratio_cold": round(total / bare, 1),
                        "overhead_ratio_cached": round(cached_total / bare, 1),
                        "categories": [o["category"] for o in result.meta["objects"]],
                        "impacts": sum(len(o["impacts"]) for o in result.meta["objects"])})
            rows.append(row)
    mean_cold = float(np.mean([r["total_cold_s"] for r in rows]))
    mean_cached = float(np.mean([r["total_cached_s"] for r in rows]))
    return {"benchmark": "scenes", "config": {"objects": 3, "duration_s": config.duration_s, "fps": config.fps,
                                              "size": [config.width, config.height]},
            "scenes": rows, "mean_cold_s": round(mean_cold, 2), "mean_cached_s": round(mean_cached, 2),
            "scenes_per_hour_one_process": round(3600 / mean_cold),
            "sound20k_20000_scenes_hours_one_process": round(20000 * mean_cold / 3600, 1),
            "sound20k_20000_scenes_hours_if_shapes_repeat": round(20000 * mean_cached / 3600, 1)}


def _decimation(args, scene_sample) -> dict:
    """The same warm-bank scenes rendered from full and from decimated meshes (the physics uses the voxel
    grid either way, so the poses are the same): render seconds, per-object mask IoU, frame difference."""
    from dataclasses import replace

    from mov3d.datasets.bank import open_bank

    bank = open_bank(args.bank)
    base = scene_sample.SceneConfig(objects=(3, 3), bank=str(bank.root), res=bank.config.res, protocol="seen-shape")
    rows = []
    for i in range(args.scenes):
        seed = scene_sample.sample_seed(args.seed, i)
        full = scene_sample.generate_scene(replace(base, render_faces=0), seed)
        fewer = scene_sample.generate_scene(base, seed)
        ious = []
        for k in range(len(full.meta["objects"])):
            a, b = full.segmentation == k, fewer.segmentation == k
            union = (a | b).sum()
            ious.append(round(float((a & b).sum() / union), 4) if union else 1.0)
        diff = np.abs(full.frames.astype(np.int16) - fewer.frames.astype(np.int16))
        rows.append({"render_s_full": round(full.timings["render_s"], 3),
                     "render_s_decimated": round(fewer.timings["render_s"], 3), "mask_iou": ious,
                     "mean_abs_frame_difference": round(float(diff.mean()), 3),
                     "pixels_over_20_levels": round(float((diff.max(-1) > 20).mean()), 5)})
    return {"benchmark": "scene rendering, full against decimated meshes", "bank": str(bank.root),
            "render_faces": base.render_faces, "scenes": rows,
            "render_time_ratio": round(sum(r["render_s_decimated"] for r in rows)
                                       / max(sum(r["render_s_full"] for r in rows), 1e-9), 3),
            "worst_mask_iou": min(min(r["mask_iou"]) for r in rows)}


def _from_bank(args, scene_sample) -> dict:
    """Scenes from a warm bank, each against MuJoCo's bare step+render loop on the same MJCF."""
    from mov3d.datasets.bank import open_bank

    bank = open_bank(args.bank)
    config = scene_sample.SceneConfig(objects=(3, 3), bank=str(bank.root), res=bank.config.res,
                                      protocol="seen-shape")
    rows = []
    with tempfile.TemporaryDirectory() as out:
        warm = time.perf_counter()  # a worker's first scene pays its imports and first reads once: not counted
        for i in range(args.warmup):
            scene_sample.write_scene(os.path.join(out, f"warmup{i}"),
                                     scene_sample.generate_scene(config, scene_sample.sample_seed(args.seed + 1, i)))
        warmup_s = time.perf_counter() - warm
        for i in range(args.scenes):
            start = time.perf_counter()
            result = scene_sample.generate_scene(config, scene_sample.sample_seed(args.seed, i))
            write = scene_sample.write_scene(os.path.join(out, f"s{i}"), result)
            total = time.perf_counter() - start
            bare = _bare_loop(result.xml, config.duration_s, config.fps, config.width, config.height)
            row = {k: round(v, 3) for k, v in result.timings.items()}
            row.update(encode_s=round(write["encode_s"], 3), total_s=round(total, 3),
                       bare_mujoco_step_render_s=round(bare, 3), overhead_ratio=round(total / bare, 2),
                       renderer_setup=_renderer_setup(result.xml, config.width, config.height))
            rows.append(row)
    mean = float(np.mean([r["total_s"] for r in rows]))
    ratios = [r["overhead_ratio"] for r in rows]
    return {"benchmark": "scenes from a warm bank", "bank": str(bank.root), "warmup_scenes": args.warmup,
            "warmup_s": round(warmup_s, 2), "scenes": rows, "overhead_ratio_by_scene": ratios,
            "overhead_ratio_of_totals": round(sum(r["total_s"] for r in rows)
                                              / sum(r["bare_mujoco_step_render_s"] for r in rows), 2),
            "mean_s": round(mean, 2), "mean_overhead_ratio": round(float(np.mean(ratios)), 2),
            "modal_solves": int(sum(r["modal_solves"] for r in rows)),
            "scenes_per_hour_one_process": round(3600 / mean), "scenes_per_hour_two_processes": round(7200 / mean)}
