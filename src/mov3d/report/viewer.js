// mov3d offline mesh viewer: every <canvas class="mov3d-mesh" data-mesh="ID"> shows the mesh held in
// <script type="application/json" id="ID">{"v": [x, y, z, ...], "f": [i, j, k, ...], "color": [r, g, b]}</script>
// (vertices in grid units, z up). Drag to rotate, wheel to zoom. No network, no dependencies: a
// painter's-algorithm renderer with Lambert shading on a 2D canvas.
(function () {
  "use strict";

  function draw(view) {
    const { canvas, v, f, color } = view;
    const ctx = canvas.getContext("2d");
    const w = canvas.width, h = canvas.height;
    ctx.fillStyle = "#f4f5f7";
    ctx.fillRect(0, 0, w, h);
    const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw);
    const cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    const n = v.length / 3;
    const px = new Float32Array(n), py = new Float32Array(n), pz = new Float32Array(n);
    const scale = view.zoom * Math.min(w, h);
    for (let i = 0; i < n; i++) {
      const x = v[3 * i], y = v[3 * i + 1], z = v[3 * i + 2];
      const x1 = cy * x - sy * y, y1 = sy * x + cy * y;  // yaw about z (up)
      const y2 = cp * y1 - sp * z, z2 = sp * y1 + cp * z;  // pitch about the screen's x axis
      px[i] = w / 2 + scale * x1;
      py[i] = h / 2 - scale * z2;
      pz[i] = scale * y2;  // depth in pixels: larger is farther
    }
    const m = f.length / 3;
    const order = new Uint32Array(m), depth = new Float32Array(m);
    for (let t = 0; t < m; t++) {
      order[t] = t;
      depth[t] = pz[f[3 * t]] + pz[f[3 * t + 1]] + pz[f[3 * t + 2]];
    }
    order.sort((a, b) => depth[b] - depth[a]);  // far to near
    const light = [-0.4, -0.7, 0.6];  // view space: x right, y depth (negative: toward the viewer), z up
    const ll = Math.hypot(light[0], light[1], light[2]);
    for (let k = 0; k < m; k++) {
      const t = order[k];
      const a = f[3 * t], b = f[3 * t + 1], c = f[3 * t + 2];
      const ux = px[b] - px[a], uy = pz[b] - pz[a], uz = py[a] - py[b];
      const wx = px[c] - px[a], wy = pz[c] - pz[a], wz = py[a] - py[c];
      const nx = uy * wz - uz * wy, ny = uz * wx - ux * wz, nz = ux * wy - uy * wx;
      const len = (Math.hypot(nx, ny, nz) || 1) * ll;
      const shade = 0.3 + 0.7 * Math.abs((nx * light[0] + ny * light[1] + nz * light[2]) / len);
      ctx.fillStyle = "rgb(" + Math.round(color[0] * shade) + "," + Math.round(color[1] * shade) + "," +
        Math.round(color[2] * shade) + ")";
      ctx.beginPath();
      ctx.moveTo(px[a], py[a]);
      ctx.lineTo(px[b], py[b]);
      ctx.lineTo(px[c], py[c]);
      ctx.closePath();
      ctx.fill();
    }
    canvas.dataset.rendered = String(m);
  }

  function init(canvas) {
    const source = document.getElementById(canvas.dataset.mesh);
    if (!source) { canvas.dataset.rendered = "missing"; return; }
    const data = JSON.parse(source.textContent);
    const view = { canvas: canvas, v: data.v, f: data.f, color: data.color || [170, 178, 200],
                   yaw: -0.9, pitch: 0.45, zoom: 0.6 };
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => { drag = null; });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      view.yaw += (e.clientX - drag[0]) * 0.01;
      view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      draw(view);
    });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      view.zoom = Math.max(0.2, Math.min(4, view.zoom * Math.exp(-e.deltaY * 0.001)));
      draw(view);
    }, { passive: false });
    draw(view);
  }

  function start() { document.querySelectorAll("canvas.mov3d-mesh").forEach(init); }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start); else start();
})();
