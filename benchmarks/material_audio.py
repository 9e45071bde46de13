"""How well can sound alone name an object's material? An upper-bound probe, against chance and the
majority class on the same split.

Part 1 needs no data: the physics of the material table. In a modal model every mode of an object of
material m decays at d(ω) = (α_m + β_m ω²) / 2 (Rayleigh damping), whatever the object's shape and
size; its frequencies scale with the wave speed sqrt(E/ρ) over the object's size. With sizes drawn at
random, frequencies do not name a material; the decay curve d(ω) does, as far as two materials' curves
differ. The table lists each material's decay in dB/s at 0.5-8 kHz and its wave speed, and for every
pair the largest difference of their decay curves over 0.25-8 kHz in dB per 0.25 s (the length of an
impact before the next one): pairs whose curves differ by a few dB there cannot be told apart from a
short ring.

Part 2 measures it on a scene dataset (``--data``, e.g. the seen-shape set of ``scripts/make_data.sh``):
for each object, its ``--impacts`` strongest impacts (times from the scene's ``meta.json``), the first
0.25 s after each as a log-mel spectrogram (64 bands), and two features per band: the decay slope
(dB/s, least squares over the segment) and the level at the onset relative to the loudest band (the
spectral shape); their median over the impacts. A small MLP trained on the training split's objects is
scored on the validation and test objects, from each object's own clean source (the truth's upper
bound) and from the mix (what a tracker-assigned onset hears). Chance is 1/7, the majority class is
beside it.

Part 3, on the same objects, needs no training: :mod:`mov3d.acoustics.damping` reads each mode's
decay rate after the object's 5 strongest impacts that leave time to hear a ring (each segment ending
at the next audible impact of any object in the scene, at most 0.5 s; audible: 2% of the scene's
strongest; the times are exact, so a peak is compared with the spectrum just before the impact) and
names the material whose Rayleigh curve fits them best. An object where fewer than 3
modes are found counts as wrong (its share is reported). ``--skip-scenes`` leaves out the first scenes
(those its settings were chosen on). ``physics_detected``: the same fit from the mix at the onsets
``mov3d reconstruct`` detects (``tracking.onsets.detect_onsets``, the default 25 ms allowance for a late
onset), each onset given to the object whose audible impact is nearest within 40 ms — the pipeline
with a perfect onset-to-track assignment, so that the loss of onset detection and that of assignment
are told apart. ``physics_detected_refined``: the same with each detected onset moved to the impact
(``tracking.onsets.refine_onsets``) and ``--refined-gap-s`` before it (default 0, as ``mov3d reconstruct``).
``physics_mix_own`` and ``physics_detected_refined_own`` (what ``mov3d reconstruct`` does since session 29): the
same two with each object's decays cut where a peak rises again (``damping.RISE_DB``) and only those that recur
more over its own impacts than over another object's (``damping.own_decays``).
``--known-shapes BANK``: ``physics_mix_comb`` and ``physics_detected_comb``, the fit of only the decays near
the modes of the shape the mix's modal comb names where that match is trusted (``signature.comb_modes``,
``damping.near_modes``), else the plain fit, with how often the comb was used.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

N_FFT, HOP, SEGMENT_S, N_MELS = 1024, 441, 0.25, 64
ASSIGN_S = 0.04  # a detected onset belongs to an impact this close
REFINED_GAP_S = 0.0  # physics_detected_refined: "before the onset" ends this long before a refined onset (as
# mov3d reconstruct: tracking.onsets.REFINED_GAP_S, chosen with this benchmark's --refined-gap-s)


def material_table(names: list[str]) -> dict:
    from mov3d.acoustics.materials import get_material

    freqs = (500.0, 1000.0, 2000.0, 4000.0, 8000.0)
    band = 2 * np.pi * np.geomspace(250.0, 8000.0, 64)
    db = 20 * np.log10(np.e)  # an amplitude decaying at d 1/s falls 8.69·d dB/s
    rows, curves = [], {}
    for name in names:
        m = get_material(name)
        curves[name] = db * m.decay_rate(band) * SEGMENT_S
        rows.append({"material": name, "wave_speed_m_s": round(m.wave_speed_m_s),
                     **{f"decay_db_per_s_{int(f)}hz": round(float(db * m.decay_rate(2 * np.pi * f)), 1)
                        for f in freqs}})
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pairs.append({"pair": f"{a}/{b}",
                          "max_decay_difference_db_per_segment": round(float(np.abs(curves[a] - curves[b]).max()), 1),
                          "wave_speed_ratio": round(get_material(a).wave_speed_m_s / get_material(b).wave_speed_m_s,
                                                    3)})
    pairs.sort(key=lambda p: p["max_decay_difference_db_per_segment"])
    return {"materials": rows, "pairs_closest_first": pairs}


def _log_mel(y: np.ndarray, filters: np.ndarray) -> np.ndarray | None:
    from mov3d.acoustics.spectrogram import hann

    n = 1 + (len(y) - N_FFT) // HOP
    if n < 3:
        return None
    idx = np.arange(N_FFT)[None] + HOP * np.arange(n)[:, None]
    power = np.abs(np.fft.rfft(y[idx] * hann(N_FFT), axis=1)) ** 2
    return 10 * np.log10(power @ filters.T + 1e-12)  # (frames, mels), dB


def impact_features(y: np.ndarray, sr: int, times_s: list[float], filters: np.ndarray) -> np.ndarray | None:
    """Median over the impacts of (per-band decay slope / 100 dB/s, per-band onset level / 10 dB
    relative to the loudest band), each clipped to a plausible range."""
    feats = []
    for t in times_s:
        start = int(t * sr)
        mel = _log_mel(y[start:start + int(SEGMENT_S * sr)], filters)
        if mel is None:
            continue
        frame_t = np.arange(len(mel)) * HOP / sr
        design = np.stack([frame_t, np.ones_like(frame_t)], 1)
        slope = np.linalg.lstsq(design, mel, rcond=None)[0][0]
        level = mel[:3].max(0)
        feats.append(np.concatenate([np.clip(slope, -2000, 500) / 100, np.clip(level - level.max(), -80, 0) / 10]))
    return np.median(feats, 0) if feats else None


def _comb_material(known, y, sr: int, onsets: list[float], every: list[float], decays, plain):
    """With known shapes: the damping fit of only those of ``decays`` (every decay after ``onsets``) near the
    modes of the shape the mix's comb names (trusted matches), else ``plain`` (the fit of them all); and
    whether the comb was used."""
    from mov3d.acoustics.damping import classify_material, named_shape_decays
    from mov3d.acoustics.signature import NEW_DB, impact_peaks
    from mov3d.scenes.sample import OBJECT_MATERIALS

    sets = impact_peaks(y, sr, onsets, every, new_db=NEW_DB) if onsets else []
    mine, _ = named_shape_decays(decays, known, sets, sr=sr)
    return (classify_material(mine, OBJECT_MATERIALS), True) if mine is not None else (plain, False)


def dataset_features(root: Path, n_impacts: int, max_scenes: int, skip_scenes: int = 0, known=None) -> dict:
    from tqdm import tqdm

    from mov3d.acoustics.damping import RISE_DB, classify_material, impact_decay_sets, impact_decays, own_decays
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.acoustics.spectrogram import mel_filters
    from mov3d.acoustics.wav import read_wav, source_file
    from mov3d.datasets.torch_data import _manifest, _samples, read_meta
    from mov3d.scenes.sample import OBJECT_MATERIALS
    from mov3d.tracking.onsets import detect_onsets, refine_onsets

    manifest = _manifest(root, "scenes")
    names = _samples(root, manifest, None)[: max_scenes or None][skip_scenes:]
    out = {"mix": [], "source": [], "material": [], "split": [], "physics_source": [], "physics_mix": [],
           "physics_detected": [], "physics_detected_refined": [], "physics_mix_comb": [],
           "physics_detected_comb": [], "comb_used_mix": [], "physics_mix_own": [], "physics_detected_refined_own": [],
           "comb_used_detected": []}
    filters = None
    for name in tqdm(names, desc="impact features", leave=False):
        meta = read_meta(root / name, kind="scenes")
        mix, sr = read_wav(root / name / "audio.wav")
        if filters is None:
            filters = mel_filters(sr, N_FFT, N_MELS, 50.0, min(16000.0, sr / 2))
        # the onsets a listener hears: impacts of any object of at least 2% of the scene's strongest
        impacts = [i for o in meta["objects"] for i in o.get("impacts", [])]
        loud = 0.02 * max((i["impulse_ns"] for i in impacts), default=0.0)
        every = sorted(i["time_s"] for i in impacts if i["impulse_ns"] >= loud)
        # the onsets mov3d reconstruct detects in the mix, each given to the object whose impact is nearest
        # (within ASSIGN_S; its strongest impact there first): the pipeline with a perfect onset-to-track step
        detected = detect_onsets(mix, sr)
        refined = refine_onsets(mix, sr, detected)
        given: dict[int, list[tuple[float, float]]] = {}
        given_refined: dict[int, list[tuple[float, float]]] = {}
        for t0, t1 in zip(detected, refined, strict=True):
            near = [(abs(i["time_s"] - t0), -i["impulse_ns"], k) for k, o in enumerate(meta["objects"])
                    for i in o.get("impacts", []) if abs(i["time_s"] - t0) <= ASSIGN_S and i["impulse_ns"] >= loud]
            if near:
                _, strength, k = min(near)
                given.setdefault(k, []).append((strength, float(t0)))
                given_refined.setdefault(k, []).append((strength, float(t1)))
        # every object's decays from the one mix, one list per impact, then each object's own
        # (damping.own_decays: without the peaks that recur more over another object's impacts)
        # each object's audible impacts, the strongest first, and its refined onsets, the strongest impact's first
        strongest_of = {k: [i["time_s"] for i in sorted((i for i in obj.get("impacts", []) if i["impulse_ns"] >= loud),
                                                        key=lambda i: -i["impulse_ns"])]
                        for k, obj in enumerate(meta["objects"])}
        refined_of = {k: [t for _, t in sorted(given_refined.get(k, []))] for k in range(len(meta["objects"]))}
        mix_sets, refined_sets = {}, {}
        for k in strongest_of:
            mix_sets[k] = impact_decay_sets(mix, sr, strongest_of[k], all_onsets_s=every, before_gap_s=0.0,
                                            rise_db=RISE_DB)
            refined_sets[k] = impact_decay_sets(mix, sr, refined_of[k], all_onsets_s=list(refined),
                                                before_gap_s=REFINED_GAP_S, rise_db=RISE_DB) if refined_of[k] else []
        own_mix, own_refined = own_decays(mix_sets, sr=sr), own_decays(refined_sets, sr=sr)
        for k, obj in enumerate(meta["objects"]):
            times = [i["time_s"] for i in sorted(obj.get("impacts", []), key=lambda i: -i["impulse_ns"])[:n_impacts]]
            source, _ = read_wav(source_file(root / name, f"obj{k}"))
            fm, fs = impact_features(mix, sr, times, filters), impact_features(source, sr, times, filters)
            if fm is None or fs is None:
                continue
            strongest = strongest_of[k]
            own = sorted(strongest)
            for key, y, onsets in (("physics_source", source, own), ("physics_mix", mix, every)):
                # exact impact times: compare with the spectrum just before them (no allowance for a late
                # detected onset, which mov3d reconstruct makes)
                decays = impact_decays(y, sr, strongest, all_onsets_s=onsets, before_gap_s=0.0)
                found = classify_material(decays, OBJECT_MATERIALS)
                out[key].append(MATERIAL_NAMES.index(found) if found else -1)
                if known is not None and key == "physics_mix":
                    found, used = _comb_material(known, mix, sr, strongest, every, decays, found)
                    out["physics_mix_comb"].append(MATERIAL_NAMES.index(found) if found else -1)
                    out["comb_used_mix"].append(used)
            mine_detected = [t for _, t in sorted(given.get(k, []))]
            detected_decays = impact_decays(mix, sr, mine_detected, all_onsets_s=list(detected)) \
                if mine_detected else []
            detected_found = classify_material(detected_decays, OBJECT_MATERIALS) if mine_detected else None
            out["physics_detected"].append(MATERIAL_NAMES.index(detected_found) if detected_found else -1)
            mine_refined = refined_of[k]
            decays = impact_decays(mix, sr, mine_refined, all_onsets_s=list(refined),
                                   before_gap_s=REFINED_GAP_S) if mine_refined else []
            found = classify_material(decays, OBJECT_MATERIALS) if mine_refined else None
            out["physics_detected_refined"].append(MATERIAL_NAMES.index(found) if found else -1)
            for key, own in (("physics_mix_own", own_mix[k]), ("physics_detected_refined_own", own_refined[k])):
                found = classify_material(own, OBJECT_MATERIALS)
                out[key].append(MATERIAL_NAMES.index(found) if found else -1)
            if known is not None:
                found, used = _comb_material(known, mix, sr, mine_detected, list(detected), detected_decays,
                                             detected_found)
                out["physics_detected_comb"].append(MATERIAL_NAMES.index(found) if found else -1)
                out["comb_used_detected"].append(used)
            out["mix"].append(fm)
            out["source"].append(fs)
            out["material"].append(int(obj["material_id"]))
            out["split"].append(manifest["splits"][name])
    return {k: np.asarray(v) for k, v in out.items()}


def mlp_accuracy(x: np.ndarray, y: np.ndarray, train: np.ndarray, seed: int, epochs: int = 400) -> np.ndarray:
    """Predictions on ``~train`` of a 2-layer MLP (128 hidden, dropout, weight decay) fitted on ``train``."""
    import torch

    torch.manual_seed(seed)
    mu, sd = x[train].mean(0), x[train].std(0) + 1e-6
    xt = torch.tensor((x - mu) / sd, dtype=torch.float32)
    classes = np.unique(y[train])
    yt = torch.tensor(np.searchsorted(classes, y), dtype=torch.long)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 128), torch.nn.ReLU(), torch.nn.Dropout(0.3),
                              torch.nn.Linear(128, len(classes)))
    opt = torch.optim.Adam(net.parameters(), 3e-3, weight_decay=1e-3)
    tr = torch.from_numpy(train)
    for _ in range(epochs):
        net.train()
        loss = torch.nn.functional.cross_entropy(net(xt[tr]), yt[tr])
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        return classes[net(xt[~tr]).argmax(1).numpy()]


def run(argv: list[str]) -> dict:
    global REFINED_GAP_S
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.scenes.sample import OBJECT_MATERIALS

    parser = argparse.ArgumentParser(prog="python -m benchmarks material_audio", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=None, help="a scene dataset (without it: the physics table only)")
    parser.add_argument("--impacts", type=int, default=5, help="strongest impacts per object")
    parser.add_argument("--max-scenes", type=int, default=0, help="first N finished scenes (0: all)")
    parser.add_argument("--skip-scenes", type=int, default=0, help="leave out the first N finished scenes")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--known-shapes", default=None, metavar="BANK",
                        help="a shape bank: also the damping fit of only the modes of the shape the mix's modal "
                             "comb names (mov3d.acoustics.signature), where the match is trusted")
    parser.add_argument("--refined-gap-s", type=float, default=REFINED_GAP_S,
                        help="physics_detected_refined's allowance before a refined onset (default: %(default)s)")
    args = parser.parse_args(argv)
    REFINED_GAP_S = args.refined_gap_s
    figures = {"benchmark": "material_audio", "physics": material_table(list(OBJECT_MATERIALS))}
    if not args.data:
        return figures
    known = None
    if args.known_shapes:
        from mov3d.acoustics.signature import KnownShapes

        known = KnownShapes.from_bank(args.known_shapes)
    f = dataset_features(Path(args.data), args.impacts, args.max_scenes, args.skip_scenes, known)
    train = f["split"] == "train"
    truth = f["material"][~train]
    counts = np.bincount(f["material"][train], minlength=len(MATERIAL_NAMES))
    figures["objects"] = {"train": int(train.sum()), "val_test": int((~train).sum())}
    figures["majority_class_accuracy"] = round(float((truth == counts.argmax()).mean()), 3)
    figures["chance"] = round(1 / len(OBJECT_MATERIALS), 3)
    for kind in ("source", "mix"):
        preds = [mlp_accuracy(f[kind], f["material"], train, seed) for seed in range(args.seeds)]
        accs = [float((pred == truth).mean()) for pred in preds]
        figures[kind] = {"accuracy_mean": round(float(np.mean(accs)), 3), "accuracy_seeds": [round(a, 3) for a in accs],
                         **_per_material(np.tile(truth, args.seeds), np.concatenate(preds))}
    combs = ("physics_mix_comb", "physics_detected_comb") if known is not None else ()
    for kind in ("physics_source", "physics_mix", "physics_mix_own", "physics_detected", "physics_detected_refined",
                 "physics_detected_refined_own", *combs):
        pred = f[kind][~train]
        figures[kind] = {"accuracy": round(float((pred == truth).mean()), 3),
                         "undecided_fraction": round(float((pred < 0).mean()), 3), **_per_material(truth, pred)}
    for kind, used in zip(combs, ("comb_used_mix", "comb_used_detected")[:len(combs)], strict=True):
        on = f[used][~train].astype(bool)
        plain = f[kind.replace("_comb", "")][~train]
        figures[kind].update(comb_used_fraction=round(float(on.mean()), 3),
                             accuracy_where_used=round(float((f[kind][~train][on] == truth[on]).mean()), 3)
                             if on.any() else None,
                             plain_fit_accuracy_where_used=round(float((plain[on] == truth[on]).mean()), 3)
                             if on.any() else None)
    return figures


def _per_material(truth: np.ndarray, pred: np.ndarray) -> dict:
    """Recall per object material (an undecided prediction, -1, counts as wrong) and the confusion
    matrix of the decided predictions."""
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.scenes.sample import OBJECT_MATERIALS

    used = [MATERIAL_NAMES.index(m) for m in OBJECT_MATERIALS]
    decided = pred >= 0
    confusion = np.zeros((len(MATERIAL_NAMES),) * 2, int)
    np.add.at(confusion, (truth[decided], pred[decided]), 1)
    return {"per_material": {MATERIAL_NAMES[i]: round(float(confusion[i, i] / max((truth == i).sum(), 1)), 2)
                             for i in used},
            "confusion_rows_true_cols_predicted": {MATERIAL_NAMES[i]: confusion[i, used].tolist() for i in used}}


if __name__ == "__main__":
    print(json.dumps(run(__import__("sys").argv[1:]), indent=2))
