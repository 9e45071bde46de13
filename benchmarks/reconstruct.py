"""``mov3d reconstruct`` on a 3 s, 30 fps, 256², 3-object video: wall time against the video's
duration (real-time factor), split into audio decoding, tracking (decode + detect + associate),
crops and spectrograms, the model and writing; a cold start (a fresh process: imports, model and
detector loading, first-call JIT) separately, as the ratio of the CLI's wall time to the warm run
in this process.

    python -m benchmarks reconstruct [--video V] [--tracker fused|avot|opencv|gt] [--frame-step K]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(argv: list[str]) -> dict:
    from mov3d.reconstruct import reconstruct
    from mov3d.scenes.sample import SceneConfig, generate_scene, write_scene
    from mov3d.tracking.trackers import parse_frame_step

    parser = argparse.ArgumentParser(prog="python -m benchmarks reconstruct", description=__doc__)
    parser.add_argument("--video", default=None)
    parser.add_argument("--tracker", default="fused")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--frame-step", type=parse_frame_step, default=1,
                        help="the fused tracker's frame step (reconstruct's): K or auto")
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="mov3d-bench-rec-"))
    video = Path(args.video) if args.video else None
    if video is None:
        write_scene(work / "scene", generate_scene(SceneConfig(objects=(3, 3), duration_s=3.0, fps=30), args.seed))
        video = work / "scene" / "video.mp4"
    clock = time.perf_counter()
    cold = subprocess.run([sys.executable, "-m", "mov3d", "reconstruct", str(video), "--out", str(work / "cold"),
                           "--tracker", args.tracker, "--frame-step", str(args.frame_step), "--quiet"],
                          capture_output=True, text=True)
    cold_s = time.perf_counter() - clock
    if cold.returncode:
        raise RuntimeError(cold.stderr)
    reconstruct(video, work / "warm0", tracker=args.tracker, progress=False,  # warm up (JIT, caches)
                frame_step=args.frame_step)
    clock = time.perf_counter()
    result = reconstruct(video, work / "warm", tracker=args.tracker, progress=False, frame_step=args.frame_step)
    warm_s = time.perf_counter() - clock
    t = result["timings_s"]
    return {"benchmark": "reconstruct", "video": str(video), "tracker": args.tracker, "frame_step": args.frame_step,
            "duration_s": result["duration_s"], "frames": result["frames"], "objects": len(result["objects"]),
            "warm_wall_s": round(warm_s, 2), "warm_real_time_factor": round(result["duration_s"] / warm_s, 3),
            "split_s": t, "split_fraction": {k: round(v / warm_s, 3) for k, v in t.items()},
            "cold_cli_wall_s": round(cold_s, 2), "cold_over_warm": round(cold_s / warm_s, 2)}
