"""A copy of a generated scene set whose videos carry their mix at another AAC bit rate: each scene's H.264 stream
copied as it is, its audio track encoded again from the scene's ``audio.wav`` (the mix before any codec). For
measuring what the codec costs (docs/results.md, session 29): the generator writes ffmpeg's AAC at its default
rate (~47 kbps mono); phones record 128-256 kbps.

    .venv/bin/python scripts/reencode_audio.py SET OUT --bitrate 128000 [--splits val,test] [--max-scenes N]

Resumable: a scene already in OUT is kept; each is written beside and renamed whole.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path


def reencode(src: Path, dst: Path, bitrate: int) -> None:
    """``src/video.mp4`` with its video packets copied and the mix of ``src/audio.wav`` as AAC at ``bitrate``
    (0: the encoder's default), encoded as the generator encodes it (``mov3d.scenes.video.mux_audio``)."""
    import av

    from mov3d.acoustics.wav import read_wav
    from mov3d.scenes.video import add_audio_stream, mux_audio

    mix, sr = read_wav(src / "audio.wav")
    with av.open(str(src / "video.mp4")) as inp, av.open(str(dst), mode="w", format="mp4") as out:
        vin = inp.streams.video[0]
        vout = out.add_stream_from_template(vin)
        aout = add_audio_stream(out, sr, bitrate or None)
        for packet in inp.demux(vin):
            if packet.dts is None:
                continue
            packet.stream = vout
            out.mux(packet)
        mux_audio(out, aout, mix, sr)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("set", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--bitrate", type=int, required=True,
                        help="AAC bit rate, bits per second (e.g. 128000; 0: the encoder's default, as generated)")
    parser.add_argument("--splits", default=None, help="only these splits' scenes, e.g. val,test (default: all)")
    parser.add_argument("--max-scenes", type=int, default=0, help="only the first N scenes (0: all)")
    args = parser.parse_args(argv)
    if not (args.set / "manifest.json").is_file():
        parser.error(f"{args.set} is not a mov3d dataset (no manifest.json)")
    if args.bitrate and args.bitrate < 8000:
        parser.error(f"--bitrate is bits per second (e.g. 128000) or 0, got {args.bitrate}")
    manifest = json.loads((args.set / "manifest.json").read_text())
    keep = set(args.splits.split(",")) if args.splits else None
    names = sorted(p.name for p in args.set.glob("scene_*") if (p / "meta.json").is_file()
                   and (keep is None or manifest["splits"].get(p.name) in keep))
    names = names[: args.max_scenes or None]
    args.out.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(names):
        if (args.out / name / "meta.json").is_file():
            continue
        part = args.out / f".{name}.tmp"
        shutil.rmtree(part, ignore_errors=True)
        shutil.copytree(args.set / name, part, ignore=shutil.ignore_patterns("video.mp4"))
        reencode(args.set / name, part / "video.mp4", args.bitrate)
        part.rename(args.out / name)
        print(f"\r{i + 1}/{len(names)} scenes", end="", file=sys.stderr)
    manifest["audio_bitrate"] = args.bitrate
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"\n{len(names)} scenes -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
