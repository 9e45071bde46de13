"""``report.html``: one self-contained folder a person opens offline — the frames with their
tracks, and per object its crops, its spectrogram (impact onsets marked), its reconstruction from
three views, an interactive 3D view (``viewer.js``, shipped with the package, no network), the
material with its probabilities and, for generated samples, the ground truth."""

from __future__ import annotations

import html
import json
import shutil
from importlib import resources
from pathlib import Path


def _img(src: str | None, alt: str, width: int | None = None) -> str:
    if not src:
        return f"<p class='none'>({html.escape(alt)}: none)</p>"
    w = f" width='{width}'" if width else ""
    return f"<img src='{html.escape(src)}' alt='{html.escape(alt)}'{w}>"


def _probability_table(heading: str, probabilities: dict[str, float]) -> str:
    rows = "".join(f"<tr><td>{html.escape(name)}</td><td>{p:.3f}</td></tr>" for name, p in probabilities.items())
    return f"<table><tr><th>{html.escape(heading)}</th><th>p</th></tr>{rows}</table>"


def write_report(folder: str | Path, result: dict) -> Path:
    folder = Path(folder)
    shutil.copyfile(str(resources.files("mov3d") / "report" / "viewer.js"), folder / "viewer.js")
    parts = []
    for obj in result["objects"]:
        name = obj["name"]
        mesh_json = folder / f"{name}_mesh.json"
        viewer = ""
        if mesh_json.is_file():
            data = mesh_json.read_text()
            mesh_json.unlink()  # embedded below: the page needs no fetch (file:// forbids it)
            viewer = (f"<script type='application/json' id='mesh-{name}'>{data}</script>"
                      f"<canvas class='mov3d-mesh' data-mesh='mesh-{name}' width='320' height='320'></canvas>")
        material = "".join(_probability_table(heading, obj[f"{key}_probabilities"]) for key, heading in
                           (("material", "material (network)"), ("category", "category"))
                           if f"{key}_probabilities" in obj)
        sound = obj.get("material_from_sound") or {}
        ring = (f"{sound['modes']} modes, Rayleigh α {sound['rayleigh_alpha_per_s']:.3g} 1/s, "
                f"β {sound['rayleigh_beta_s']:.3g} s") if sound.get("material") else ""
        if obj.get("material_by", "ring" if sound.get("material") else "") == "ring":
            how = f" (from its ring: {ring}; the network says {obj.get('material_network', '-')})"
        elif "material_network" in obj:
            heard = (f"the ring of the mix says {sound['material']} ({ring})" if sound.get("material")
                     else f"from the ring: {sound.get('why', 'not measured')}")
            how = f" (network; {heard})"
        else:
            how = ""
        how = html.escape(how)
        category = f" · category: <b>{html.escape(obj['category'])}</b>" if "category" in obj else ""
        known = obj.get("known_shape")
        shape = ""
        if known is not None:  # reconstruct --known-shapes: named by the sound's modal comb, or not
            if obj.get("shape_by") == "sound":
                shape = (f"<p>shape: <b>{html.escape(known['name'])}</b> ({html.escape(known['category'])}), a known "
                         f"shape named by its sound ({html.escape(known['heard'])}): {known['matched_peaks']} of "
                         f"{known['peaks']} peaks on its modes, margin {known['margin']:.2f} over the next</p>")
            else:
                why = html.escape(known["why"]) if known.get("why") else (
                    f"best {html.escape(known['name'])}, margin {known['margin']:.2f}: too close to call")
                shape = f"<p>shape: the network's (no known shape fits its sound clearly: {why})</p>"
        truth = ""
        if "ground_truth" in obj:
            g = obj["ground_truth"]
            said = [html.escape(str(g[k])) for k in ("category", "material") if k in g]
            if "iou" in g:
                said.append(f"voxel IoU {g['iou']:.3f}")
            if not said:  # another generator's sample: its meta names the object and nothing of it
                said = [f"an object of the sample ({html.escape(str(obj.get('ground_truth_object', '?')))})"]
            truth = f"<p>ground truth: {', '.join(said)}</p>"
        parts.append(f"""
<section class='object'>
  <h2>{html.escape(name)} <small>track {obj['track']} · {obj['frames']} frames · audio: {html.escape(obj['audio'])}
  </small></h2>
  <p>material: <b>{html.escape(obj.get('material', 'not estimated'))}</b>{how}{category} · occupied voxels
  {obj['occupied_voxels']}</p>{shape}{truth}
  <div class='row'>{_img(obj.get('crops'), 'crops', 640)}</div>
  <div class='row'>{viewer}{_img(obj.get('views'), 'three views', 640)}</div>
  <div class='row'>{_img(obj.get('spectrogram'), 'spectrogram', 640)}{material}</div>
  <p class='files'>files: {name}.npz (probabilities){', ' + name + '.ply (mesh)' if obj.get('mesh') else ''}</p>
</section>""")
    timings = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.2f}</td></tr>" for k, v in result["timings_s"].items())
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in result["notes"])
    title = html.escape(Path(result["video"]).name)
    frame = f"shapes in the {html.escape(result.get('target_frame', 'canonical'))} frame"
    if result.get("target_frame") == "extents":  # say what a user sees: no shape stands up
        frame += " <small>(axes by descending extent: each shape lies longest along x, shortest along z)</small>"
    page = f"""<!doctype html>
<html lang='en'><head><meta charset='utf-8'><title>mov3d reconstruction: {title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em; color: #222; max-width: 1100px; }}
.row {{ display: flex; gap: 1em; align-items: flex-start; flex-wrap: wrap; margin: .5em 0; }}
canvas.mov3d-mesh {{ border: 1px solid #ccc; cursor: grab; }}
table {{ border-collapse: collapse; }} td, th {{ padding: 2px 8px; border-bottom: 1px solid #eee; text-align: left; }}
section.object {{ border-top: 2px solid #ddd; margin-top: 1.5em; }}
small {{ color: #666; font-weight: normal; }} .none {{ color: #999; }}
</style></head><body>
<h1>mov3d reconstruction</h1>
<p>{html.escape(result['video'])} · {result['frames']} frames · {result['duration_s']:.2f} s ·
tracker <b>{html.escape(result['tracker'])}</b> · {len(result['objects'])} object(s) ·
occupancy threshold {result['threshold']:.2f} · {frame} · real-time factor
{result['real_time_factor']:.2f}</p>
{f'<ul>{notes}</ul>' if notes else ''}
<h2>tracks</h2>{_img('tracks.png', 'frames with tracks', 1000)}
{''.join(parts)}
<h2>timings (s)</h2><table>{timings}</table>
<p><small>result.json holds every figure on this page. Drag a 3D view to turn it; scroll to zoom.</small></p>
<script src='viewer.js'></script>
<script type='application/json' id='result'>{json.dumps(result)}</script>
</body></html>
"""
    path = folder / "report.html"
    path.write_text(page)
    return path
