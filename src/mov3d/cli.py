"""The ``mov3d`` command line.

Every subcommand turns a :class:`~mov3d.errors.MovError` into one line on stderr and exit code 2;
anything else that escapes is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from mov3d import __version__
from mov3d.errors import MovError, ParameterError
from mov3d.models.presets import MODEL_NAMES


def _res(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer number of voxels, got {text!r}") from None


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


# -- shapes ---------------------------------------------------------------------------------------

def cmd_shapes_list(args) -> int:
    from mov3d.shapes.categories import CATEGORIES

    if args.json:
        print(json.dumps({n: {"hollow": c.hollow, "size_range_m": c.size_range_m, "description": c.description}
                          for n, c in CATEGORIES.items()}, indent=2))
        return 0
    width = max(len(n) for n in CATEGORIES)
    for name, cat in CATEGORIES.items():
        lo, hi = cat.size_range_m
        print(f"{name:<{width}}  {cat.hollow:<6}  {lo:.2f}-{hi:.2f} m  {cat.description}")
    return 0


def cmd_shapes_make(args) -> int:
    from mov3d.shapes.folder import write_shape_folder

    summary = write_shape_folder(Path(args.out), args.category, args.seed, args.res, size_m=args.size_m,
                                 mesh_res=args.mesh_res)
    print(f"wrote {args.out}/voxels.npz ({summary['occupied_voxels']} voxels at {summary['res']}³, "
          f"{summary['size_m']:.3f} m), mesh.ply ({summary['mesh_faces']} faces), preview.png, shape.json")
    return 0


def _group(sub, name: str, help: str, description: str | None = None):
    """A command with subcommands (``mov3d NAME SUBCOMMAND``): the subcommands' parser factory."""
    group = sub.add_parser(name, help=help, description=description or help)
    return group.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND", required=True)


def _listing(group, name: str, help: str, func) -> None:
    """A subcommand that prints a table, or JSON with ``--json``."""
    p = group.add_parser(name, help=help)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=func)


def _add_shapes(sub) -> None:
    shapes_sub = _group(sub, "shapes", "procedural shape categories", "List the procedural categories or make one "
                        "shape.")
    _listing(shapes_sub, "list", "name the categories", cmd_shapes_list)
    make = shapes_sub.add_parser("make", help="make one shape: voxels.npz, mesh.ply, preview.png",
                                 description="Draw a shape of CATEGORY from SEED and write DIR/voxels.npz, "
                                             "DIR/mesh.ply (metres), DIR/preview.png and DIR/shape.json.")
    make.add_argument("category", metavar="CATEGORY", help="a name from `mov3d shapes list`")
    make.add_argument("--seed", type=int, default=0, help="non-negative integer (default: %(default)s)")
    make.add_argument("--res", type=_res, default=32, help="voxels per side, 4-256 (default: %(default)s)")
    make.add_argument("--size-m", type=_positive_float, default=None,
                      help="edge of the grid cube in metres (default: the shape's natural size)")
    make.add_argument("--mesh-res", type=_res, default=None,
                      help="marching-cubes samples per side (default: max(64, 2*res))")
    make.add_argument("--out", required=True, help="output folder (created; its files replaced atomically)")
    make.set_defaults(func=cmd_shapes_make)


def cmd_voxelize(args) -> int:
    from mov3d.shapes.grid import VoxelGrid, check_res
    from mov3d.shapes.io import load_mesh, save_voxels
    from mov3d.shapes.voxelize import normalize_mesh, voxelize_mesh

    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".binvox"):
        raise ParameterError(f"--out must end in .npz or .binvox, got {out.name!r}")
    res = check_res(args.res)
    mesh = load_mesh(args.mesh, up=args.up)
    natural = float(mesh.extents.max())
    occ = voxelize_mesh(normalize_mesh(mesh), res, fill=args.fill)
    if not occ.any():
        raise MovError(f"{args.mesh}: no voxel is occupied at {res}³ (the mesh is thinner than a voxel)")
    grid = VoxelGrid(occ, args.size_m or natural)
    save_voxels(out, grid)
    print(f"wrote {out} ({grid.count} voxels at {res}³, grid edge {grid.size_m:.4g})")
    return 0


def _add_voxelize(sub) -> None:
    vox = sub.add_parser("voxelize", help="voxelize a mesh file (OFF/OBJ/PLY/STL) to .npz or .binvox",
                         description="Normalise a mesh as ShapeNetVox32 does (centred, longest side spanning "
                                     "the grid) and write its solid occupancy.")
    vox.add_argument("mesh", metavar="MESHFILE", help="an .off, .obj, .ply or .stl file")
    vox.add_argument("--res", type=_res, default=32, help="voxels per side, 4-256 (default: %(default)s)")
    vox.add_argument("--out", required=True, help="FILE.npz or FILE.binvox (binvox is written y-up, as "
                                                  "ShapeNetVox32)")
    vox.add_argument("--up", choices=["z", "y"], default="z",
                     help="the mesh's up axis: z (ModelNet, default) or y (ShapeNet); converted to z-up")
    vox.add_argument("--fill", choices=["auto", "parity", "flood"], default="auto",
                     help="auto (default): closed or open meshes — the interior by ray-parity votes along three "
                          "axes, plus the surface voxels of parts thinner than a voxel; parity: the interior of a "
                          "closed mesh only; flood: surface voxels and what they enclose (binvox's rule)")
    vox.add_argument("--size-m", type=_positive_float, default=None,
                     help="grid edge to record (default: the mesh's longest side, in its own units)")
    vox.set_defaults(func=cmd_voxelize)


# -- demo -----------------------------------------------------------------------------------------

# categories of the shipped model's training shapes (src/mov3d/weights/MODEL_CARD.md) that a 3 s demo shows well
DEMO_CATEGORIES = ("chair", "table", "mug", "bowl", "bottle", "hollow_box", "monitor", "night_stand", "toilet")


def cmd_demo(args) -> int:
    if args.shapes:
        return _demo_shapes(args)
    from mov3d.reconstruct import reconstruct
    from mov3d.scenes.sample import SceneConfig, generate_scene, write_scene

    out = Path(args.out)
    start = time.perf_counter()
    scene = out / "scene"
    made = _demo_scene_seed(scene)
    if made is not None and made != args.seed:  # a scene of another --seed in this --out: made again
        print(f"{scene} holds the scene of --seed {made}; making the one of --seed {args.seed} in its place")
    if made != args.seed:
        print("1/2 generating a 2 s scene with 3 objects (physics, rendering, modal sounds) ...", flush=True)
        # a random look (floor, lights, camera, colours), as the shipped detector and model were trained on;
        # the shapes are new ones, never seen in training (see MODEL_CARD.md)
        config = SceneConfig(objects=(3, 3), duration_s=2.0, categories=list(DEMO_CATEGORIES))
        write_scene(scene, generate_scene(config, args.seed))
    print(f"2/2 reconstructing {scene / 'video.mp4'} with the shipped model ...", flush=True)
    result = reconstruct(scene / "video.mp4", out / "reconstruction", progress=args.progress)
    for obj in result["objects"]:
        truth = obj.get("ground_truth")
        if truth is None:  # a track that matches no object of the scene
            print(f"  {obj['name']}: {obj.get('material', '?')} (no object of the scene there: a false track)")
            continue
        print(f"  {obj['name']}: {obj.get('material', '?')} (truth: {truth.get('category', '?')}, "
              f"{truth.get('material', '?')}), voxel IoU {truth.get('iou', float('nan')):.2f}")
    print(f"done in {time.perf_counter() - start:.0f} s; open {out / 'reconstruction' / 'report.html'}")
    return 0


def _demo_scene_seed(scene: Path) -> int | None:
    """The seed of the demo scene already in ``scene`` (None: none there, or not a whole one)."""
    try:
        seed = json.loads((scene / "meta.json").read_text()).get("seed")
    except (OSError, ValueError):
        return None
    return seed if isinstance(seed, int) and (scene / "video.mp4").is_file() else None


def _demo_shapes(args) -> int:
    from tqdm import tqdm

    from mov3d.shapes.categories import category_names

    out = Path(args.out)
    names = category_names()
    start = time.perf_counter()
    from mov3d.shapes.folder import write_shape_folder

    rows = []
    for name in tqdm(names, desc="shapes", unit="shape", disable=not sys.stderr.isatty() and not args.progress):
        rows.append(write_shape_folder(out / name, name, args.seed, args.res))
    sheet = out / "contact_sheet.png"
    _contact_sheet([out / n / "preview.png" for n in names], sheet)
    print(f"{len(rows)} shapes in {time.perf_counter() - start:.1f} s -> {out}/")
    print(f"look at {sheet} (one preview per category); each folder has voxels.npz, mesh.ply, preview.png")
    return 0


def _contact_sheet(pngs: list[Path], path: Path) -> None:
    from PIL import Image

    from mov3d.fileio import atomic_file

    tiles = [Image.open(p).convert("RGB") for p in pngs]
    cols = 5
    w, h = tiles[0].size
    rows = -(-len(tiles) // cols)
    sheet = Image.new("RGB", (cols * w // 2, rows * h // 2), "white")
    for i, tile in enumerate(tiles):
        sheet.paste(tile.resize((w // 2, h // 2)), ((i % cols) * w // 2, (i // cols) * h // 2))
    with atomic_file(path) as tmp:
        sheet.save(tmp, format="PNG")


def _add_demo(sub) -> None:
    demo = sub.add_parser("demo", help="the main job on a built-in default: a generated scene -> reconstruction "
                                       "report", description="Generate a short 3-object scene (video + sound), "
                                       "reconstruct every object with the shipped model and write "
                                       "OUT/reconstruction/report.html. --shapes instead makes one shape of every "
                                       "category with a contact sheet.")
    demo.add_argument("--out", default="mov3d-demo", help="output folder (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="scene / shape seed (default: %(default)s)")
    demo.add_argument("--shapes", action="store_true", help="the shape gallery instead of the video demo")
    demo.add_argument("--res", type=_res, default=32, help="voxels per side (default: %(default)s)")
    demo.add_argument("--progress", action="store_true", help="show the progress bar even when not a terminal")
    demo.set_defaults(func=cmd_demo)


# -- sound --------------------------------------------------------------------------------------

def _vector(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}")
    return values  # type: ignore[return-value]


def cmd_sound_materials(args) -> int:
    from mov3d.acoustics.materials import MATERIALS

    if args.json:
        print(json.dumps({n: m.to_dict() for n, m in MATERIALS.items()}, indent=2))
        return 0
    print(f"{'id':>2}  {'material':<14}{'rho kg/m3':>10}{'E GPa':>8}{'nu':>6}{'alpha 1/s':>10}{'beta s':>9}  source")
    for name, m in MATERIALS.items():
        print(f"{m.id:>2}  {name:<14}{m.density_kg_m3:>10.0f}{m.youngs_modulus_pa / 1e9:>8.1f}{m.poisson_ratio:>6.2f}"
              f"{m.alpha:>10.3g}{m.beta:>9.1e}  {m.source}")
    return 0


def cmd_sound_modes(args) -> int:
    from mov3d.acoustics.modal import modal_model
    from mov3d.shapes.io import load_voxels

    grid = load_voxels(args.voxels)
    start = time.perf_counter()
    model = modal_model(grid, args.material, size_m=args.size_m, max_modes=args.max_modes,
                        use_cache=not args.no_cache)
    model.save(args.out)
    f = model.frequencies_hz
    span = f"{f[0]:.1f}-{f[-1]:.1f} Hz" if len(f) else "none in the audible band"
    print(f"wrote {args.out}: {model.n_modes} modes ({span}), {model.material.name}, grid edge "
          f"{model.size_m:.3f} m, in {time.perf_counter() - start:.1f} s")
    return 0


def cmd_sound_hit(args) -> int:
    from mov3d.acoustics.modal import ModalModel
    from mov3d.acoustics.spectrogram import save_spectrogram_png
    from mov3d.acoustics.synthesis import Hit, synthesize
    from mov3d.acoustics.wav import write_wav

    out = Path(args.out)
    if out.suffix.lower() != ".wav":
        raise ParameterError(f"--out must end in .wav, got {out.name!r}")
    model = ModalModel.load(args.modes)
    if model.n_modes == 0:
        raise MovError(f"{args.modes} has no modes in the audible band: nothing would sound")
    hit = Hit(args.time, args.point, args.direction, args.impulse)
    y = synthesize(model, [hit], sr=args.sr, duration_s=args.duration, radiation=args.radiation,
                   normalize=args.normalize)
    if args.png:
        save_spectrogram_png(args.png, y, sr=args.sr, markers_s=[args.time],
                             title=f"{model.material.name}, impulse {args.impulse} N·s")
    write_wav(out, y, args.sr)
    print(f"wrote {out} ({len(y) / args.sr:.2f} s at {args.sr} Hz, peak {abs(y).max():.3g})"
          + (f" and {args.png}" if args.png else ""))
    return 0


def cmd_sound_match(args) -> int:
    from mov3d.acoustics.signature import KnownShapes, impact_peaks
    from mov3d.acoustics.wav import read_wav

    y, sr = read_wav(args.sound)
    known = KnownShapes.from_bank(args.known_shapes)
    found = known.match(impact_peaks(y, sr, args.onsets), top=args.top)
    if args.json:
        print(json.dumps({"sound": str(args.sound), **found}, indent=1))
        return 0
    print(f"{args.sound}: {found['peaks']} peaks over {found['impacts']} part(s); best {found['name']} "
          f"({found['category']}), margin {found['margin']:.2f} over the next: "
          + ("a clear match" if found["trusted"] else "too close to call"))
    for row in found["ranking"]:
        print(f"  {row['score']:>8.2f}  {row['name']}  ({row['category']})")
    return 0


def cmd_sound_material(args) -> int:
    from mov3d.acoustics.damping import material_of_sound
    from mov3d.acoustics.wav import read_wav

    y, sr = read_wav(args.sound)
    known = None
    if args.known_shapes:
        from mov3d.acoustics.signature import KnownShapes

        known = KnownShapes.from_bank(args.known_shapes)
    found = material_of_sound(y, sr, args.onsets, known=known)
    if args.json:
        print(json.dumps({"sound": str(args.sound), **found}, indent=1))
        return 0
    where = f"{found['modes']} ringing modes after up to {found['impacts']} onset(s)"
    if found.get("shape"):
        where += f", those of {found['shape']} ({'its modal comb' if found['comb'] else 'every mode: comb not used'})"
    if found["material"] is None:
        print(f"{args.sound}: no material: {found['why']} ({where})")
        return 0
    print(f"{args.sound}: {found['material']} ({where}); Rayleigh damping alpha "
          f"{found['rayleigh_alpha_per_s']:.3g} /s, beta {found['rayleigh_beta_s']:.3g} s")
    for name, misfit in list(found["misfit"].items())[:args.top]:
        print(f"  {misfit:>8.3f}  {name}")
    return 0


def _onset_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds separated by commas, got {text!r}") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative seconds separated by commas, got {text!r}")
    return values


def _add_sound(sub) -> None:
    sound_sub = _group(sub, "sound", "modal analysis and impact sounds", "Modes of a voxel object, impact sounds "
                       "from them, which known shape a sound is, its material, the material table.")
    _listing(sound_sub, "materials", "the material table with sources", cmd_sound_materials)
    modes = sound_sub.add_parser("modes", help="modal analysis of a voxel file -> MODES.npz",
                                 description="Hex8 FEM modal analysis (free-free) of VOXELS (.npz or .binvox); "
                                             "keeps the modes in 20 Hz-20 kHz. Solves are cached by content.")
    modes.add_argument("voxels", metavar="VOXELS", help="a .npz (mov3d) or .binvox file")
    modes.add_argument("--material", required=True, help="a name from `mov3d sound materials`")
    modes.add_argument("--size-m", type=_positive_float, default=None,
                       help="grid edge in metres (default: the file's size_m)")
    modes.add_argument("--max-modes", type=int, default=60, help="modes to compute (default: %(default)s)")
    modes.add_argument("--no-cache", action="store_true", help="neither read nor write the modal cache")
    modes.add_argument("--out", required=True, help="MODES.npz")
    modes.set_defaults(func=cmd_sound_modes)
    hit = sound_sub.add_parser("hit", help="the sound of one impact -> HIT.wav (+ spectrogram PNG)",
                               description="Synthesize an impact at POINT (metres, object frame: origin at the "
                                           "grid centre, z up) along DIRECTION with IMPULSE N·s. A point off the "
                                           "surface snaps to the nearest surface voxel within 2 voxels.")
    hit.add_argument("modes", metavar="MODES.npz", help="written by `mov3d sound modes`")
    hit.add_argument("--point", type=_vector, required=True, help="X,Y,Z in metres")
    hit.add_argument("--direction", type=_vector, required=True, help="X,Y,Z (normalised)")
    hit.add_argument("--impulse", type=float, default=0.01, help="N·s, > 0 (default: %(default)s)")
    hit.add_argument("--time", type=float, default=0.0, help="hit time in the clip, s (default: %(default)s)")
    hit.add_argument("--duration", type=_positive_float, default=None,
                     help="clip length in s (default: until the last mode dies out)")
    hit.add_argument("--sr", type=int, default=44100, help="sample rate (default: %(default)s)")
    hit.add_argument("--radiation", choices=["none", "acceleration"], default="none",
                     help="mode weighting: none (modal velocity, default) or acceleration")
    hit.add_argument("--normalize", action="store_true", help="scale the peak to 1")
    hit.add_argument("--png", default=None, help="also write a labelled spectrogram PNG here")
    hit.add_argument("--out", required=True, help="HIT.wav (32-bit float)")
    hit.set_defaults(func=cmd_sound_hit)
    match = sound_sub.add_parser("match", help="which known shape an impact sound is (modal frequency ratios)",
                                 description="Rank the shapes of BANK (mov3d synth bank, e.g. --meshes DIR of your "
                                             "objects) by how well their modal frequency ratios fit the spectral "
                                             "peaks of SOUND, whatever its material and size (no training). With "
                                             "--onsets, each impact's part is scored alone and the scores summed.")
    match.add_argument("sound", metavar="SOUND", help="an audio file (WAV, FLAC, ...), mono or averaged to mono")
    match.add_argument("--known-shapes", required=True, metavar="BANK", help="a shape bank")
    match.add_argument("--onsets", type=_onset_list, default=None, metavar="T1,T2,...",
                       help="impact times in seconds (default: the whole sound as one)")
    match.add_argument("--top", type=int, default=5, help="shapes to list (default: %(default)s)")
    match.add_argument("--json", action="store_true", help="print JSON")
    match.set_defaults(func=cmd_sound_match)
    material = sound_sub.add_parser("material", help="the material of an impact sound (how fast its modes ring down)",
                                    description="Name the material of SOUND's object from the decay rates of its "
                                                "modes after each impact against each material's Rayleigh damping "
                                                "(d = (alpha + beta w^2) / 2: shape and size move the frequencies, "
                                                "not this curve; no training). Onsets are detected unless given. "
                                                "With --known-shapes, only the modes of the shape the sound's modal "
                                                "comb names are read, where that match is clear (a sound holding "
                                                "another object's ring).")
    material.add_argument("sound", metavar="SOUND", help="an audio file (WAV, FLAC, ...), mono or averaged to mono")
    material.add_argument("--onsets", type=_onset_list, default=None, metavar="T1,T2,...",
                          help="impact times in seconds (default: detected in the sound)")
    material.add_argument("--known-shapes", default=None, metavar="BANK", help="a shape bank (optional)")
    material.add_argument("--top", type=int, default=7, help="materials to list with their misfit (default: all 7)")
    material.add_argument("--json", action="store_true", help="print JSON")
    material.set_defaults(func=cmd_sound_material)


# -- synth / view -------------------------------------------------------------------------------

def _range(text: str) -> tuple[int, int]:
    try:
        parts = [int(v) for v in text.split("-")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or LOW-HIGH, got {text!r}") from None
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected N or LOW-HIGH, got {text!r}")
    return parts[0], parts[1]


def cmd_synth(args) -> int:
    from mov3d.datasets.synth import _config_class, parse_shard, synth

    cls = _config_class(args.kind)
    data = {}
    if args.config:
        from mov3d.config import read_config

        data = read_config(cls, args.config).to_dict()  # checked field by field before anything runs
    if args.kind == "scenes":
        for key, value in (("objects", args.objects), ("duration_s", args.duration), ("fps", args.fps)):
            if value is not None:
                data[key] = value
        if args.size is not None:
            data["width"], data["height"] = args.size
    if args.categories:
        data["categories"] = args.categories.split(",")
    if args.materials:
        data["materials"] = args.materials.split(",")
    if args.meshes:
        from mov3d.datasets.bank import mesh_files

        data["meshes"] = mesh_files(args.meshes.split(","))  # files, and the mesh files of folders
    if args.res is not None:
        data["res"] = args.res
    if args.floor_images is not None:
        if args.kind != "scenes":
            raise ParameterError("--floor-images is for `synth scenes`")
        from mov3d.scenes.look import HELD_OUT_IMAGES, PATTERN_IMAGES, TRAIN_IMAGES

        named = {"train": list(TRAIN_IMAGES), "held-out": list(HELD_OUT_IMAGES), "none": [],
                 "train+patterns": list(TRAIN_IMAGES + PATTERN_IMAGES)}
        data["floor_images"] = named.get(args.floor_images, args.floor_images.split(","))
    if args.camera_motion is not None:
        if args.kind != "scenes":
            raise ParameterError("--camera-motion is for `synth scenes`")
        data["camera_motion"] = args.camera_motion
    if args.each_ratio:
        if args.kind != "bank":
            raise ParameterError("--each-ratio is for `synth bank`")
        data["ratios"] = "each"
    if args.kind != "bank":
        if args.bank:
            data["bank"] = str(Path(args.bank).resolve())
        if args.protocol:
            data["protocol"] = args.protocol
    elif args.bank or args.protocol:
        raise ParameterError("--bank and --protocol are for `synth scenes` and `synth single`")
    config = cls.from_dict(data) if data else cls().validate()
    shard = parse_shard(args.shard)
    summary = synth(args.kind, args.out, n=args.n, seed=args.seed, config=config, workers=args.workers,
                    shard=shard, progress=not args.quiet)
    stages = ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in summary["stage_seconds"].items() if k != "total_s")
    print(f"{summary['made']} samples made, {summary['already_there']} already there, in "
          f"{summary['seconds']:.1f} s -> {args.out}/ ({summary['modal_solves']} modal solves)")
    for path, reason in summary["skipped"].items():
        print(f"skipped {path}: {reason}")
    if summary["worker_deaths"]:
        print(f"a worker process died {summary['worker_deaths']} time(s); the samples it held were made again")
    if stages:
        print(f"per stage (summed over samples): {stages}")
    if summary.get("counts"):
        print("counts (summed over samples): " + ", ".join(f"{k} {v}" for k, v in summary["counts"].items()))
    return 0


def _add_synth(sub) -> None:
    synth = sub.add_parser("synth", help="generate a dataset: scenes (video), single (views + sounds) or a shape bank",
                           description="Generate, extend or resume a dataset folder (one folder per sample, "
                                       "manifest.json with the config and the split of every sample).")
    synth.add_argument("kind", choices=["scenes", "single", "bank"],
                       help="scenes (video), single (views + sounds), or bank (shapes made and modally solved "
                            "once, for scenes and single-view data to draw from)")
    synth.add_argument("--n", type=int, required=True,
                       help="number of samples in the dataset (bank: procedural shapes beside the --meshes; "
                            "0: the meshes alone)")
    synth.add_argument("--out", required=True, help="dataset folder (new, empty, or this dataset's own)")
    synth.add_argument("--seed", type=int, default=0, help="base seed (default: %(default)s)")
    synth.add_argument("--objects", type=_range, default=None, help="scenes: objects per scene, N or LOW-HIGH (1-3)")
    synth.add_argument("--duration", type=_positive_float, default=None, help="scenes: seconds (default 3)")
    synth.add_argument("--fps", type=int, default=None, help="scenes: frames per second (default 30)")
    synth.add_argument("--size", type=lambda t: tuple(int(v) for v in t.lower().split("x")), default=None,
                       help="scenes: WIDTHxHEIGHT (default 256x256)")
    synth.add_argument("--categories", default=None, help="comma-separated categories (default: all)")
    synth.add_argument("--materials", default=None, help="comma-separated materials")
    synth.add_argument("--meshes", default=None,
                       help="scenes, bank: comma-separated mesh files or folders of them (OFF/OBJ/PLY/STL) drawn "
                            "beside the categories; a bank skips (and lists) the files it cannot use")
    synth.add_argument("--res", type=_res, default=None, help="voxels per side (default 32)")
    synth.add_argument("--floor-images", default=None, metavar="SET",
                       help="scenes: the pictures (skimage.data) a random floor may show: train (default: brick, "
                            "grass, gravel, moon, camera), held-out (coffee, chelsea, rocket, astronaut, coins: "
                            "for a test set unlike the training data), train+patterns (train and 16 busy procedural "
                            "floors, pattern-0 ... pattern-15: for a detector that must not box a floor), none, or "
                            "comma-separated names")
    synth.add_argument("--each-ratio", action="store_true",
                       help="bank: solve each shape at every material's own Poisson ratio (exact) instead of once "
                            "at one reference ratio for all (default; frequencies within 0.5%% median, 5%% worst)")
    synth.add_argument("--bank", default=None, help="scenes, single: draw the shapes from this bank (no modal "
                                                    "solve when it is warm)")
    synth.add_argument("--protocol", choices=["unseen-shape", "seen-shape"], default=None,
                       help="with --bank: unseen-shape (default; no shape in two splits) or seen-shape "
                            "(Sound20K's: every split draws from all the bank's shapes; split by scene)")
    synth.add_argument("--camera-motion", choices=["static", "pan", "shake", "random"], default=None,
                       help="scenes: static (default), pan (a slow 15-60° swing), shake (hand-held, 3-12 mm) or "
                            "random (a third each); every frame's camera goes into meta.json")
    synth.add_argument("--config", default=None, help="a JSON file of config fields (flags override it)")
    synth.add_argument("--workers", type=int, default=1, help="processes (default: %(default)s)")
    synth.add_argument("--shard", default="0/1", help="make only samples with index %% N == i (default 0/1)")
    synth.add_argument("--quiet", action="store_true", help="no progress bar")
    synth.set_defaults(func=cmd_synth)


def cmd_view(args) -> int:
    from mov3d.scenes.view import contact_sheet, dataset_sheet

    if (Path(args.sample) / "manifest.json").is_file():  # a dataset: a grid of random scenes
        path = dataset_sheet(args.sample, args.out, n=args.n)
    else:
        path = contact_sheet(args.sample, args.out)
    print(f"wrote {path}")
    return 0


def _add_view(sub) -> None:
    view = sub.add_parser("view", help="contact sheet PNG of a sample (frames, boxes, spectrogram, voxels), or "
                                       "of a scene dataset (a grid of random scenes)")
    view.add_argument("sample", metavar="SAMPLE", help="a sample folder, or a scene dataset folder")
    view.add_argument("--out", default=None, help="PNG path (default: SAMPLE/contact_sheet.png, DATASET/scenes.png)")
    view.add_argument("--n", type=int, default=16, help="a dataset: how many random scenes (default: %(default)s)")
    view.set_defaults(func=cmd_view)


# -- model ----------------------------------------------------------------------------------------

def cmd_model_summary(args) -> int:
    from mov3d.models.presets import summary

    rows = summary(args.preset)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'model':<22}{'parameters':>12}{'GFLOP/seq':>11}  (preset {args.preset}, {rows[0]['frames']} frames)")
    for r in rows:
        print(f"{r['model']:<22}{r['parameters']:>12,}{r['gflops_per_sequence']:>11.3f}")
    return 0


def cmd_model_export_onnx(args) -> int:
    from mov3d.runtime import export_copy

    weights = Path(args.weights)
    out = export_copy(weights)
    print(f"{out}: reconstruct and track now run {weights.name} without torch")
    return 0


def _add_model(sub) -> None:
    model_sub = _group(sub, "model", "the networks: parameter counts and FLOPs; ONNX copies for inference")
    msum = model_sub.add_parser("summary", help="parameters and FLOPs of every model at a preset")
    msum.add_argument("preset", metavar="PRESET", help="3d-mov, mid, tiny or best")
    msum.add_argument("--json", action="store_true", help="print JSON")
    msum.set_defaults(func=cmd_model_summary)
    exp = model_sub.add_parser("export-onnx", help="write WEIGHTS.onnx beside a 3D-MOV checkpoint or detector .pt",
                               description="Write the ONNX copy beside a 3D-MOV checkpoint (checkpoints/last.pt of "
                                           "a run) or detector weights (detector.pt), which `mov3d reconstruct` and "
                                           "`mov3d track` then run through ONNX Runtime, without importing torch "
                                           "(mov3d.runtime). Needs the onnx package (the dev extras).")
    exp.add_argument("weights", metavar="WEIGHTS", help="a .pt file")
    exp.set_defaults(func=cmd_model_export_onnx)


# -- train ----------------------------------------------------------------------------------------

def cmd_train(args) -> int:
    from dataclasses import fields

    from mov3d.config import config_from_dict, key_value
    from mov3d.models.presets import get_preset, recipe
    from mov3d.train.trainer import TrainConfig, train

    preset = args.preset or TrainConfig.preset
    get_preset(preset)
    # the preset's recipe where a flag is not given, then the flags given (every flag's parser default is None)
    given = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if getattr(args, f.name, None) is not None}
    settings = recipe(preset)
    values = {**settings, **given, "preset": preset}
    values["data"] = str(args.data)
    values["extra_data"] = [str(d) for d in args.extra_data]
    values["epochs"] = args.epochs or settings.get("epochs") or ((2, 4, 2) if preset == "tiny" else (20, 40, 20))
    values["inputs"] = dict(key_value(item) for item in args.inputs)
    config = config_from_dict(TrainConfig, values)
    metrics = train(config, args.out, progress=not args.quiet)
    shown = ", ".join(f"{k} {v:.3f}" for k, v in metrics.items() if k.startswith("iou"))
    print(f"trained {config.model} ({config.variant}, {config.fusion}) in {metrics['seconds']:.0f} s -> {args.out}/; "
          f"validation {shown}")
    return 0


def _field_flag(parser, cls, name: str, help: str, **kw) -> None:
    """``--name-with-dashes`` for dataclass field ``name``: its type from the field, its default shown from
    the field; the parsed value is None when the flag is not given (so that a preset's recipe can fill it)."""
    from dataclasses import MISSING, fields

    field = next(f for f in fields(cls) if f.name == name)
    default = field.default if field.default is not MISSING else None
    kw.setdefault("type", type(default) if isinstance(default, int | float | str) else None)
    parser.add_argument(f"--{name.replace('_', '-')}", default=None,
                        help=f"{help} (default: {default})" if default not in (None, "") else help,
                        **{k: v for k, v in kw.items() if v is not None})


def _add_train(sub) -> None:
    from mov3d.train.trainer import TrainConfig

    tr = sub.add_parser("train", help="train 3D-MOV or a baseline (three stages, resumable)",
                        description="Train on a dataset made by `mov3d synth`. Rerunning the same command with the "
                                    "same --out resumes from the last checkpoint. Multi-process: torchrun "
                                    "--nproc_per_node N -m mov3d train ...")
    tr.add_argument("--data", required=True, help="dataset folder")
    tr.add_argument("--out", required=True, help="run folder")
    tr.add_argument("--epochs", type=int, nargs=3, metavar=("AE", "DEC", "JOINT"), default=None,
                    help="epochs per stage (default: 2 4 2 for tiny, 20 40 20 for 3d-mov, the recipe's for best)")
    for name, help_text, extra in (
            ("preset", "3d-mov (the paper's settings), tiny, mid (twice tiny's widths), or best (tiny's widths with "
                       "the best measured training recipe: its settings apply where their flags are not given)", {}),
            ("model", "the network", {"choices": MODEL_NAMES}),
            ("variant", "3D-MOV: audio-visual, audio or visual only", {"choices": ["av", "a", "v"]}),
            ("fusion", "3D-MOV AV: how the codes are fused", {"choices": ["add", "concat", "mfb"]}),
            ("batch_size", "items per batch", {}),
            ("lr", "Adam's learning rate", {}),
            ("seed", "seed of the model, the data order and augmentation", {}),
            ("device", "cpu or cuda", {}),
            ("views", "single-view data: views per item", {}),
            ("max_items", "use at most this many training items of each dataset, spread over it (0: all)", {}),
            ("max_samples", "train on only the first this many scenes (or shapes) of the training split, "
                            "e.g. for a learning curve (0: all)", {}),
            ("val_items", "validation items per evaluation, spread over the split (0: --max-items)", {}),
            ("window", "scene data: frames per window (0: the preset's)", {}),
            ("unimodal_weight", "AV: weight of the auxiliary BCE of each modality decoded alone", {}),
            ("modality_dropout", "AV: probability of zeroing one modality's code per sample in training", {}),
            ("category_weight", "3D-MOV: weight of an auxiliary shape-category head on the fused code (0: none)",
             {}),
            ("shape_weight", "3D-MOV: weight of a shape-library head (which training shape it sees; the output "
                             "blends the library's shapes with the decoder's; 0: none)", {}),
            ("material_weight", "weight of the material cross-entropy", {}),
            ("recon_weight", "weight of the reconstruction MSE in the joint stage", {}),
            ("augment", "training crops: none, shift (up to 4 px), strong (shift, zoom, gain, gamma, noise)",
             {"choices": ["none", "shift", "strong"]}),
            ("mix_audio", "scene data: the probability that a training window hears the scene's mix instead of its "
                          "object's own sound: the video's soundtrack, decoded as `mov3d reconstruct` decodes a user's "
                          "video", {})):
        _field_flag(tr, TrainConfig, name, help_text, **extra)
    tr.add_argument("--extra-data", nargs="+", default=[], metavar="DIR",
                    help="more datasets whose training splits join the training items (e.g. a single-view set "
                         "mixed into scene training: more distinct shapes); validation and test stay --data's")
    tr.add_argument("--inputs", nargs="+", default=[], metavar="KEY=VALUE",
                    help="input spec fields other than the defaults (mov3d.datasets.inputs.InputSpec), e.g. "
                         "n_mels=32 loudness_ref=frames; stored in every checkpoint")
    _field_flag(tr, TrainConfig, "init", "a checkpoint (.pt) whose weights start the model, to fine-tune it: "
                "every weight of the same name and shape is copied, a shape library of another size and its "
                "head start fresh (a resumed run continues from its own checkpoint instead)", metavar="CKPT")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=cmd_train)


# -- evaluate -------------------------------------------------------------------------------------

def cmd_eval(args) -> int:
    from mov3d.evaluate.report import checkpoint_of, evaluate_checkpoint, write_eval_report

    evaluation = evaluate_checkpoint(checkpoint_of(args.run), args.data, views=args.views, max_items=args.max_items)
    write_eval_report(args.out, evaluation)
    t = evaluation["threshold"]
    a = evaluation["results"]["all"]
    mat = f", material accuracy {a['material_accuracy']:.3f}" if "material_accuracy" in a else ""
    print(f"test IoU {a[f'iou@{t:g}']:.3f} at threshold {t:g} (chosen on validation; IoU@0.3 {a['iou@0.3']:.3f}, "
          f"IoU@0.4 {a['iou@0.4']:.3f}), BCE {a['bce']:.3f}{mat} over {a['n']} items -> {args.out}/results.md")
    return 0


def _add_eval(sub) -> None:
    ev = sub.add_parser("eval", help="evaluate a trained run on a dataset's test split -> REPORT/",
                        description="Choose the occupancy threshold on the validation split, then report test IoU "
                                    "(also at 0.3 and 0.4), BCE and material accuracy, per category and per case "
                                    "(hollow/concave, transparent, occluded): results.md/.csv/.json, "
                                    "categories.png, gallery.png.")
    ev.add_argument("--run", required=True, help="a run folder (or a checkpoint .pt)")
    ev.add_argument("--data", default=None, help="dataset folder (default: the run's own)")
    ev.add_argument("--out", required=True, help="report folder")
    ev.add_argument("--views", type=int, default=None, help="single-view data: views per item (default: the run's)")
    ev.add_argument("--max-items", type=int, default=0, help="at most this many windows (views) of the validation "
                    "and of the test split, spread evenly over each, the same ones for every run (0: all)")
    ev.set_defaults(func=cmd_eval)


def cmd_experiments(args) -> int:
    from mov3d.experiments import run_experiments

    result = run_experiments(args.out, single=args.single, scenes=args.scenes, scale=args.scale,
                             methods=args.methods.split(",") if args.methods else None,
                             settings=args.settings.split(",") if args.settings else None,
                             preset=args.preset, progress=not args.quiet, device=args.device,
                             extra_data=tuple(args.extra_data))
    print((Path(args.out) / "results.md").read_text())
    for note in result["notes"]:
        print(f"note: {note}")
    return 0


def _add_experiments(sub) -> None:
    ex = sub.add_parser("experiments", help="reproduce the paper's comparison: train + evaluate every method",
                        description="`mov3d experiments paper --out REPORT`: trains (or reuses) and evaluates the "
                                    "mean shape, 3D-MOV A/V/AV (add, concat, MFB), T-L + audio and 3D-R2N2 on "
                                    "single-view data at 1 and 5 views and scene data at 10 views, and writes the "
                                    "paper's table beside ours (results.md/.csv/.json, iou_vs_views.png).")
    ex.add_argument("which", choices=["paper"], help="the experiment set")
    ex.add_argument("--out", required=True, help="report folder (runs and generated data go inside)")
    ex.add_argument("--single", default=None, help="a single-view dataset (default: generate one)")
    ex.add_argument("--scenes", default=None, help="a scene dataset (default: generate one)")
    ex.add_argument("--scale", default="quick", choices=["quick", "paper"],
                    help="quick (minutes per run on a laptop CPU, default) or paper (epochs of the paper)")
    ex.add_argument("--preset", default="tiny")
    ex.add_argument("--device", default="cpu", help="cpu or cuda (training and evaluation)")
    ex.add_argument("--extra-data", nargs="+", default=[], metavar="DIR",
                    help="more datasets whose training splits join the training of the settings of their kind "
                         "(single-view or scenes); validation and test stay --single's/--scenes'")
    ex.add_argument("--methods", default=None, help="comma-separated subset of the methods")
    ex.add_argument("--settings", default=None, help="comma-separated subset of single-1,single-5,scenes-10")
    ex.add_argument("--quiet", action="store_true")
    ex.set_defaults(func=cmd_experiments)


# -- track ----------------------------------------------------------------------------------------

def cmd_track(args) -> int:
    from mov3d.tracking.run import track_to_folder

    tracks, summary = track_to_folder(args.video, args.out, tracker=args.tracker, weights=args.weights,
                                      use_audio=not args.no_audio, max_side=args.max_side,
                                      score_threshold=args.score, progress=not args.quiet,
                                      frame_step=args.frame_step)
    for note in tracks.notes:
        print(f"note: {note}")
    print(f"{len(tracks.tracks)} track(s) over {tracks.n_frames} frames -> {args.out}/ "
          "(tracks.txt MOTChallenge, tracks.json, tracks.png, summary.json)")
    if "vs_ground_truth" in summary:
        g = summary["vs_ground_truth"]
        print(f"against meta.json: MOTA {g['mota']:.3f}, IDF1 {g['idf1']:.3f}, ID switches "
              f"{int(g['num_switches'])}, box IoU {g['box_iou']:.3f}")
    return 0


def _frame_step(text: str):
    from mov3d.tracking.trackers import parse_frame_step

    try:
        return parse_frame_step(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _video_arguments(parser, video_help: str) -> None:
    """What every command that tracks a video takes: the video, --out, the tracker and its weights,
    the frame size, --quiet."""
    from mov3d.tracking.trackers import DEFAULT_TRACKER, TRACKERS

    parser.add_argument("video", metavar="VIDEO", help=video_help)
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--tracker", default=DEFAULT_TRACKER, choices=TRACKERS,
                        help="fused (default: the audio-visual detector, with tracks born only where something "
                             "moves; the best measured), avot (the detector + association alone), avot-noaudio, "
                             "opencv (CSRT), gt (a generated sample's own boxes), motion (background "
                             "subtraction alone: no learned part; still cameras)")
    parser.add_argument("--weights", default=None, help="detector weights (default: the shipped ones)")
    parser.add_argument("--frame-step", type=_frame_step, default=1, metavar="K",
                        help="fused tracker: detect and associate on every K-th frame only, boxes interpolated "
                             "in between (2: tracking ~1.7x faster; +0.01 MOTA on scenes like the training ones, -0.03 "
                             "with a moving camera; figures in MODEL_CARD.md); auto: 1 where background "
                             "subtraction sees most of the picture change in the first half second (a fast pan, "
                             "strong shake), else 2 (a slow orbit reads as still)")
    parser.add_argument("--max-side", type=int, default=1024, help="downscale frames to at most this many pixels")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_track(sub) -> None:
    trk = sub.add_parser("track", help="find and follow the objects of a video -> tracks (MOT text, JSON, PNG)",
                         description="Track every object of VIDEO. Writes OUT/tracks.txt (MOTChallenge), "
                                     "tracks.json, tracks.png (frames with boxes), summary.json (with the impact "
                                     "onsets assigned to tracks, and CLEAR-MOT figures when VIDEO is a generated "
                                     "sample with meta.json).")
    _video_arguments(trk, "any video PyAV reads (mp4, mkv, webm, mov, ...)")
    trk.add_argument("--no-audio", action="store_true", help="ignore the soundtrack")
    trk.add_argument("--score", type=float, default=0.5, help="detection score threshold (default 0.5)")
    trk.set_defaults(func=cmd_track)


def cmd_reconstruct(args) -> int:
    from mov3d.reconstruct import reconstruct

    result = reconstruct(args.video, args.out, model=args.model, tracker=args.tracker, weights=args.weights,
                         threshold=args.threshold, max_side=args.max_side, progress=not args.quiet,
                         frame_step=args.frame_step, known_shapes=args.known_shapes)
    for note in result["notes"]:
        print(f"note: {note}")
    for obj in result["objects"]:
        truth = obj.get("ground_truth")
        extra = (f" (truth: {truth.get('category', '?')}, {truth.get('material', '?')}, IoU "
                 f"{truth.get('iou', float('nan')):.3f})") if truth else ""
        if obj.get("shape_by") == "sound":
            extra = f", shape by sound: {obj['known_shape']['name']} ({obj['known_shape']['category']})" + extra
        print(f"  {obj['name']}: track {obj['track']}, {obj['frames']} frames, material "
              f"{obj.get('material', '?')}, {obj['occupied_voxels']} voxels{extra}")
    t = result["timings_s"]
    print(f"{len(result['objects'])} object(s) in {sum(t.values()):.1f} s (video {result['duration_s']:.1f} s, "
          f"real-time factor {result['real_time_factor']:.2f}) -> {Path(args.out) / 'report.html'}")
    return 0


def _add_reconstruct(sub) -> None:
    rec = sub.add_parser("reconstruct", help="video -> per-object voxels, mesh, material + report.html",
                         description="Track the objects of VIDEO, reconstruct each with 3D-MOV and write "
                                     "OUT/objK.npz (occupancy probabilities), objK.ply (mesh), result.json and "
                                     "report.html (opens offline in a browser).")
    _video_arguments(rec, "any video PyAV reads; its soundtrack is used when present")
    rec.add_argument("--model", default=None, help="a 3D-MOV checkpoint (default: the shipped AV model)")
    rec.add_argument("--threshold", type=float, default=None,
                     help="occupancy threshold for the mesh (default: the model's, chosen on validation data)")
    rec.add_argument("--known-shapes", default=None, metavar="BANK",
                     help="a shape bank of the objects the video may hold (mov3d synth bank, e.g. --meshes DIR of "
                          "your own objects' meshes): an object whose impact sound clearly fits one of their "
                          "modal frequency combs takes that shape (result.json: shape_by, known_shape)")
    rec.set_defaults(func=cmd_reconstruct)


def cmd_train_tracker(args) -> int:
    from mov3d.tracking.detector_training import DetectorConfig, train_detector

    config = DetectorConfig(data=str(args.data), use_audio=not args.no_audio, width=args.width, epochs=args.epochs,
                            batch_size=args.batch_size, lr=args.lr, seed=args.seed, frame_step=args.frame_step,
                            input_size=args.input_size, neck=args.neck, augment=args.augment,
                            init=str(args.init) if args.init else "")
    metrics = train_detector(config, args.out, progress=not args.quiet)
    shown = ", ".join(f"{k} {v:.3f}" for k, v in metrics.items())
    print(f"trained the detector -> {args.out}/detector.pt; validation {shown or '(no validation split)'}")
    return 0


def _add_train_tracker(sub) -> None:
    ttr = sub.add_parser("train-tracker", help="train the AVOT-style detector on a scene dataset",
                         description="Train the detector used by `mov3d track --tracker avot` on a dataset made by "
                                     "`mov3d synth scenes`; writes OUT/detector.pt, config.json, log.csv.")
    ttr.add_argument("--data", required=True, help="scene dataset folder")
    ttr.add_argument("--out", required=True, help="run folder")
    ttr.add_argument("--no-audio", action="store_true", help="the visual-only ablation")
    ttr.add_argument("--epochs", type=int, default=6)
    ttr.add_argument("--batch-size", type=int, default=32)
    ttr.add_argument("--lr", type=float, default=2e-3)
    ttr.add_argument("--width", type=int, default=16, help="channels of the first block")
    ttr.add_argument("--frame-step", type=int, default=2, help="train on every k-th frame (default 2)")
    ttr.add_argument("--input-size", type=int, default=128,
                     help="frames are resized to this square before detection, a multiple of 32 (default 128: "
                          "objects under ~48 px of a 256² frame are mostly missed there; "
                          "benchmarks/detector_misses.py)")
    ttr.add_argument("--neck", choices=("none", "fpn"), default="none",
                     help="fpn: merge the three detection maps top-down (a feature pyramid) so the finest, which "
                          "finds small objects, carries deep features too (default none: the paper's SSD)")
    ttr.add_argument("--augment", choices=("none", "flip", "strong", "small"), default="flip",
                     help="flip: random horizontal flips (default); strong: flips, zoom out/in (0.6-1.5x in half "
                     "the frames: more small objects) and colour jitter; small: the same zoomed 0.35-1.3x in 70%%")
    ttr.add_argument("--init", default=None, metavar="DETECTOR_PT",
                     help="start from these weights (fine-tuning: same --width, --input-size, --neck, audio), "
                     "e.g. src/mov3d/weights/detector.pt")
    ttr.add_argument("--seed", type=int, default=0)
    ttr.add_argument("--quiet", action="store_true")
    ttr.set_defaults(func=cmd_train_tracker)


# -- bench ----------------------------------------------------------------------------------------

def cmd_bench(args) -> int:
    try:
        import benchmarks
    except ImportError:
        raise MovError("the benchmarks live in the repository's benchmarks/ folder: run `mov3d bench` "
                       "from the repository root (or `python -m benchmarks`)") from None
    return benchmarks.main([args.name, *args.bench_args])


def _add_bench(sub) -> None:
    bench = sub.add_parser("bench", help="run a benchmark from benchmarks/ (prints JSON)",
                           description="Run benchmarks/NAME.py; `mov3d bench list` names them.")
    bench.add_argument("name", metavar="NAME")
    bench.add_argument("bench_args", nargs=argparse.REMAINDER, help="passed to the benchmark")
    bench.set_defaults(func=cmd_bench)


# -- parser ---------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mov3d",
        description="Reconstruct the 3D shape and material of sounding objects from video frames and "
                    "impact sounds (3D-MOV), and make the data to train it.",
        epilog="Run `mov3d COMMAND --help` for a command's options.")
    parser.add_argument("--version", action="version", version=f"mov3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    # each command's arguments stand next to the command (in --help order)
    for add in (_add_demo, _add_shapes, _add_voxelize, _add_sound, _add_synth, _add_view, _add_train, _add_eval,
                _add_experiments, _add_track, _add_reconstruct, _add_train_tracker, _add_model, _add_bench):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except MovError as exc:
        print(f"mov3d: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mov3d: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
