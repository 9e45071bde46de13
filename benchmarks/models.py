"""Training and inference speed of every model at batch 32, T = 10 frames, 84² inputs, 32³ output,
with the achieved FLOP/s as a fraction of this machine's large float32 matrix multiply, measured in
the same run, and the peak resident memory of the process after each model.
"""

from __future__ import annotations

import argparse
import resource
import time


def _matmul_flops(torch, n: int = 2048, repeat: int = 5) -> float:
    a = torch.randn(n, n)
    b = torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(repeat):
        a @ b
    return 2 * n**3 * repeat / (time.perf_counter() - start)


def run(argv: list[str]) -> dict:
    import torch
    from torch.nn import functional as F

    from mov3d.models.mov3d_net import R2N2, ThreeDMOV, TLNetwork, count_parameters, estimate_flops
    from mov3d.models.presets import get_preset

    parser = argparse.ArgumentParser(prog="python -m benchmarks models", description=__doc__)
    parser.add_argument("--preset", default="3d-mov")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args(argv)
    p = get_preset(args.preset)
    peak = _matmul_flops(torch)
    frames = torch.rand(args.batch, args.frames, 1, 84, 84)
    audio = torch.rand(args.batch, args.frames, 1, 84, 84)
    voxels = (torch.rand(args.batch, 32, 32, 32) > 0.8).float()
    models = {
        "3d-mov-av-add": ThreeDMOV("av", "add", 32, channels=p["channels"], embed_dim=p["embed_dim"]),
        "3d-mov-av-mfb": ThreeDMOV("av", "mfb", 32, channels=p["channels"], embed_dim=p["embed_dim"]),
        "3d-mov-v": ThreeDMOV("v", "add", 32, channels=p["channels"], embed_dim=p["embed_dim"]),
        "tl+audio": TLNetwork(32),
        "r2n2": R2N2(32),
    }
    rows = []
    for name, model in models.items():
        flops = estimate_flops(model, frames[:1], audio[:1]) * args.batch
        opt = torch.optim.Adam(model.parameters(), 1e-4)
        model.train()

        def step(model=model, opt=opt):
            out = model(frames, audio)
            loss = F.binary_cross_entropy_with_logits(out["occupancy_logits"], voxels)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step()  # warm-up
        start = time.perf_counter()
        for _ in range(args.steps):
            step()
        train_s = (time.perf_counter() - start) / args.steps
        model.eval()
        with torch.no_grad():
            model(frames, audio)
            start = time.perf_counter()
            for _ in range(args.steps):
                model(frames, audio)
            infer_s = (time.perf_counter() - start) / args.steps
        rows.append({"model": name, "parameters": count_parameters(model),
                     "train_sequences_per_s": round(args.batch / train_s, 1),
                     "inference_sequences_per_s": round(args.batch / infer_s, 1),
                     "train_flops_fraction_of_matmul": round(3 * flops / train_s / peak, 3),
                     "inference_flops_fraction_of_matmul": round(flops / infer_s / peak, 3),
                     "peak_rss_mb_so_far": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)})
    return {"benchmark": "models", "preset": args.preset, "batch": args.batch, "frames": args.frames,
            "threads": torch.get_num_threads(), "matmul_gflops": round(peak / 1e9, 1), "results": rows,
            "voxel_decoder_layout": _decoder_layout(torch, args.batch, args.steps),
            "note": "training FLOPs taken as 3x the forward pass"}


def _decoder_layout(torch, batch: int, steps: int) -> dict:
    """The voxel decoder's forward + backward in channels-last 3D (what it uses) against the default
    layout, alternating in the same run; and the largest difference of their logits."""
    from mov3d.models.layers import VoxelDecoder

    torch.manual_seed(0)
    decoder = VoxelDecoder(64).eval()  # eval: batch norm from running statistics, the same in both layouts
    z = torch.randn(batch, 64)
    seconds = {"channels_last_3d": 0.0, "contiguous": 0.0}
    logits = {}
    for _ in range(steps + 1):
        for name, layout in (("channels_last_3d", torch.channels_last_3d), ("contiguous", torch.contiguous_format)):
            decoder.memory_format = layout
            decoder.zero_grad()
            start = time.perf_counter()
            out = decoder(z)
            out.mean().backward()
            seconds[name] += time.perf_counter() - start
            logits[name] = out.detach()
    return {"forward_backward_s": {k: round(v / (steps + 1), 3) for k, v in seconds.items()},
            "speedup": round(seconds["contiguous"] / seconds["channels_last_3d"], 2),
            "max_logit_difference": float((logits["channels_last_3d"] - logits["contiguous"]).abs().max())}
