"""The 3-D view as one self-contained HTML page: no network at view time, no library.

The scene (srlplan.view.scene) is embedded as JSON; a small renderer of our own draws it on
a 2-D canvas (perspective projection, painter's algorithm over triangles, leg segments and
points, flat Lambert shading), so the page needs no WebGL and no GPU and looks the same in
any browser, headless ones included. Drag to turn, wheel to zoom, shift-drag to pan.

What the page shows is also written into the DOM for people and tests alike: the legend
(class, colour, volume in litres, points shown), the placement and n selectors, the arm's
motor angles, the regions' coverage, and ``#status`` (``data-ready``, ``data-config``,
``data-errors``; script errors are listed in ``#errors``).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from srlplan.io import atomic_write_text


def _json_for_script(obj) -> str:
    """JSON safe inside <script>: no '<' can close the element early (names are user text)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c") \
        .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def render_page(scene: dict) -> str:
    """The page's HTML text for ``scene`` (see srlplan.view.scene)."""
    return (_TEMPLATE.replace("@TITLE@", html.escape(scene["title"]))
            .replace("@CSS@", _CSS).replace("@JS@", _JS)
            .replace("@SCENE@", _json_for_script(scene)))


def write_page(path: str | Path, scene: dict) -> Path:
    """Write the page atomically; returns its path."""
    path = Path(path)
    atomic_write_text(path, render_page(scene))
    return path


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:">
<title>@TITLE@</title>
<style>@CSS@</style>
</head>
<body>
<canvas id="view" aria-label="3-D view"></canvas>
<aside id="panel">
  <h1 id="title"></h1>
  <div id="pickers">
    <label>placement <select id="placement"></select></label>
    <label>n <select id="n"></select></label>
  </div>
  <p id="config-line"></p>
  <table id="legend"><thead><tr><th></th><th>class</th><th>volume</th><th>w</th><th>points shown</th></tr></thead><tbody></tbody></table>
  <p id="other-volumes"></p>
  <p id="arm-line"></p>
  <table id="regions" hidden><thead><tr><th></th><th>region</th><th>kind</th><th>needs</th><th>coverage</th><th>in A</th></tr></thead><tbody></tbody></table>
  <p id="plan-line" hidden></p>
  <p class="hint">drag: turn &middot; wheel: zoom &middot; shift-drag: pan &middot; body: wearer collision mesh</p>
  <pre id="errors" hidden></pre>
</aside>
<div id="status" data-ready="0" data-errors="0" data-config="" hidden></div>
<script type="application/json" id="scene-data">@SCENE@</script>
<script>@JS@</script>
</body>
</html>
"""

_CSS = """
html, body { margin: 0; height: 100%; overflow: hidden; background: #f4f3ef; font: 13px/1.35 system-ui, sans-serif; color: #222; }
canvas#view { position: absolute; inset: 0; width: 100%; height: 100%; cursor: grab; }
#panel { position: absolute; top: 10px; left: 10px; max-width: 430px; background: rgba(255,255,255,0.92);
  border: 1px solid #ccc; border-radius: 6px; padding: 8px 12px; box-shadow: 0 1px 4px rgba(0,0,0,0.15); }
#panel h1 { font-size: 15px; margin: 0 0 6px; }
#pickers label { margin-right: 12px; }
table { border-collapse: collapse; margin: 6px 0; }
td, th { padding: 1px 6px; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.swatch { display: inline-block; width: 12px; height: 12px; border-radius: 2px; vertical-align: middle; }
.hint { color: #666; font-size: 11px; margin: 4px 0 0; }
#errors { color: #b00; white-space: pre-wrap; }
"""

_JS = r"""
"use strict";
(function () {
const status = document.getElementById("status");
const errors = [];
function report(msg) {
  errors.push(String(msg));
  const e = document.getElementById("errors");
  e.textContent = errors.join("\n"); e.hidden = false;
  status.dataset.errors = String(errors.length);
}
window.addEventListener("error", (ev) => report(ev.message));
const consoleError = console.error.bind(console);
console.error = (...args) => { report(args.join(" ")); consoleError(...args); };

const S = JSON.parse(document.getElementById("scene-data").textContent);
function decode(b64, T) {
  const bin = atob(b64), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new T(bytes.buffer);
}
function el(tag, text, cls) { const e = document.createElement(tag); if (text !== undefined) e.textContent = text; if (cls) e.className = cls; return e; }
function rgb(hex) { return [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16)); }
function fmtL(v) { return v >= 100 ? v.toFixed(0) + " L" : v >= 1 ? v.toFixed(1) + " L" : v.toFixed(3) + " L"; }

// ---- geometry: the body once, each configuration when first shown
const BV = decode(S.body.vertices, Float32Array), BF = decode(S.body.faces, Uint32Array);
const nF = BF.length / 3, bodyN = new Float32Array(3 * nF);
for (let f = 0; f < nF; f++) {
  const a = 3 * BF[3 * f], b = 3 * BF[3 * f + 1], c = 3 * BF[3 * f + 2];
  const ux = BV[b] - BV[a], uy = BV[b + 1] - BV[a + 1], uz = BV[b + 2] - BV[a + 2];
  const vx = BV[c] - BV[a], vy = BV[c + 1] - BV[a + 1], vz = BV[c + 2] - BV[a + 2];
  let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
  const l = Math.hypot(nx, ny, nz) || 1; bodyN[3 * f] = nx / l; bodyN[3 * f + 1] = ny / l; bodyN[3 * f + 2] = nz / l;
}
const lo = S.box.lo, hi = S.box.hi, cache = {};
function config(key) {
  if (cache[key]) return cache[key];
  const c = S.configs.find((x) => x.key === key), clouds = {};
  for (const cls of S.classes) {
    const q = decode(c.points[cls.name], Uint16Array), p = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) { const k = i % 3; p[i] = lo[k] + (q[i] / 65535) * (hi[k] - lo[k]); }
    clouds[cls.name] = p;
  }
  const tris = [], segs = [];          // the arm: hexagonal plates as triangles, legs as segments
  c.arm.plates.forEach((mod, m) => {
    const kind = c.modules[m];
    for (const ring of mod) {
      const A = ring.slice(0, 6), B = ring.slice(6, 12);
      for (let i = 1; i < 5; i++) { tris.push([A[0], A[i], A[i + 1], kind]); tris.push([B[0], B[i], B[i + 1], kind]); }
      for (let i = 0; i < 6; i++) { const j = (i + 1) % 6; tris.push([A[i], A[j], B[j], kind]); tris.push([A[i], B[j], B[i], kind]); }
    }
  });
  for (const mod of c.arm.legs) for (const leg of mod) { segs.push([leg[0], leg[1]]); segs.push([leg[1], leg[2]]); }
  return (cache[key] = { c, clouds, tris, segs });
}
const regions = S.regions.map((r) => ({ r, p: decode(r.points, Float32Array), cov: decode(r.covered, Uint8Array) }));

// ---- camera: orbit about the body's centre, z up (the wearer frame W)
const bb = S.body.bounds;
const aim = (S.camera && S.camera.target) || [0.5 * (bb[0][0] + bb[1][0]), 0.5 * (bb[0][1] + bb[1][1]), 0.5 * (bb[0][2] + bb[1][2])];
const cam = { tx: aim[0], ty: aim[1], tz: aim[2], yaw: 0.55, pitch: 0.22,
              dist: (S.camera && S.camera.dist) || 3.6, fov: 40 * Math.PI / 180 };
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
let W = 0, H = 0, E, R, U, F, focal, CX = 0;
const panel = document.getElementById("panel");
function setupCamera() {
  const dpr = window.devicePixelRatio || 1;
  W = canvas.clientWidth; H = canvas.clientHeight;
  if (canvas.width !== Math.round(W * dpr)) { canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr); }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const cp = Math.cos(cam.pitch);
  E = [cam.tx + cam.dist * cp * Math.cos(cam.yaw), cam.ty + cam.dist * cp * Math.sin(cam.yaw), cam.tz + cam.dist * Math.sin(cam.pitch)];
  F = [cam.tx - E[0], cam.ty - E[1], cam.tz - E[2]]; const fl = Math.hypot(...F); F = F.map((v) => v / fl);
  R = [F[1], -F[0], 0]; const rl = Math.hypot(...R) || 1; R = R.map((v) => v / rl);
  U = [R[1] * F[2] - R[2] * F[1], R[2] * F[0] - R[0] * F[2], R[0] * F[1] - R[1] * F[0]];
  focal = 0.5 * H / Math.tan(0.5 * cam.fov);
  const right = panel.getBoundingClientRect().right;   // centre the scene in the free part
  CX = W > 2 * right ? 0.5 * (W + right) : 0.5 * W;
}
function proj(x, y, z, out, o) {     // world -> screen x, y and depth along the view axis
  const dx = x - E[0], dy = y - E[1], dz = z - E[2];
  const zc = dx * F[0] + dy * F[1] + dz * F[2];
  const s = focal / Math.max(zc, 1e-3);
  out[o] = CX + s * (dx * R[0] + dy * R[1] + dz * R[2]);
  out[o + 1] = 0.5 * H - s * (dx * U[0] + dy * U[1] + dz * U[2]);
  out[o + 2] = zc;
}

const shown = {};                    // class -> visible
for (const cls of S.classes) shown[cls.name] = true;
const palette = {};
function shade(base, s) { const k = Math.round(s * 24) / 24; const key = base + k; return palette[key] || (palette[key] = "rgb(" + rgb(base).map((v) => Math.round(v * k)).join(",") + ")"); }
const MODULE_COLOURS = { strong: "#3d5a80", lightweight: "#7aa6c2" };
let current = null, pending = false;
function draw() {
  pending = false;
  setupCamera();
  ctx.fillStyle = "#f4f3ef"; ctx.fillRect(0, 0, W, H);
  const g = new Float32Array(3 * 2);       // floor grid, behind everything
  ctx.strokeStyle = "#dedbd2"; ctx.lineWidth = 1;
  for (let i = -10; i <= 10; i++) {
    const v = i * 0.1 + 0.0;
    for (const [a, b] of [[[v, -1, 0], [v, 1, 0]], [[-1, v, 0], [1, v, 0]]]) {
      proj(a[0] + cam.tx, a[1] + cam.ty, 0, g, 0); proj(b[0] + cam.tx, b[1] + cam.ty, 0, g, 3);
      if (g[2] > 0.05 && g[5] > 0.05) { ctx.beginPath(); ctx.moveTo(g[0], g[1]); ctx.lineTo(g[3], g[4]); ctx.stroke(); }
    }
  }
  const cfg = config(current);
  const nBV = BV.length / 3, PB = new Float32Array(3 * nBV);
  for (let i = 0; i < nBV; i++) proj(BV[3 * i], BV[3 * i + 1], BV[3 * i + 2], PB, 3 * i);
  const items = [];                  // [depth, kind, index]
  for (let f = 0; f < nF; f++) {
    const a = BF[3 * f], b = BF[3 * f + 1], c = BF[3 * f + 2];
    if (PB[3 * a + 2] < 0.05 || PB[3 * b + 2] < 0.05 || PB[3 * c + 2] < 0.05) continue;
    items.push([(PB[3 * a + 2] + PB[3 * b + 2] + PB[3 * c + 2]) / 3, 0, f]);
  }
  const armT = cfg.tris.map((t) => { const p = new Float32Array(9); for (let k = 0; k < 3; k++) proj(t[k][0], t[k][1], t[k][2], p, 3 * k); return p; });
  armT.forEach((p, i) => { if (p[2] > 0.05 && p[5] > 0.05 && p[8] > 0.05) items.push([(p[2] + p[5] + p[8]) / 3, 1, i]); });
  const armS = cfg.segs.map((s) => { const p = new Float32Array(6); proj(s[0][0], s[0][1], s[0][2], p, 0); proj(s[1][0], s[1][1], s[1][2], p, 3); return p; });
  armS.forEach((p, i) => { if (p[2] > 0.05 && p[5] > 0.05) items.push([(p[2] + p[5]) / 2 - 0.002, 2, i]); });
  const cloudP = {}; let nPoints = 0;
  S.classes.forEach((cls, ci) => {
    if (!shown[cls.name]) return;
    const src = cfg.clouds[cls.name], p = new Float32Array(src.length);
    for (let i = 0; i < src.length / 3; i++) {
      proj(src[3 * i], src[3 * i + 1], src[3 * i + 2], p, 3 * i);
      if (p[3 * i + 2] > 0.05) { items.push([p[3 * i + 2], 3 + ci, i]); nPoints++; }
    }
    cloudP[cls.name] = p;
  });
  const regP = regions.map((rg, ri) => {
    const p = new Float32Array(rg.p.length);
    for (let i = 0; i < rg.p.length / 3; i++) { proj(rg.p[3 * i], rg.p[3 * i + 1], rg.p[3 * i + 2], p, 3 * i); if (p[3 * i + 2] > 0.05) items.push([p[3 * i + 2], 100 + ri, i]); }
    return p;
  });
  items.sort((x, y) => y[0] - x[0]);
  const ps = Math.max(1.5, Math.min(4, 6 / cam.dist));
  for (const [, kind, i] of items) {
    if (kind === 0) {
      const a = 3 * BF[3 * i], b = 3 * BF[3 * i + 1], c = 3 * BF[3 * i + 2];
      const s = 0.45 + 0.55 * Math.abs(bodyN[3 * i] * F[0] + bodyN[3 * i + 1] * F[1] + bodyN[3 * i + 2] * F[2]);
      ctx.fillStyle = ctx.strokeStyle = shade("#d8cfc4", s); ctx.lineWidth = 0.6;
      ctx.beginPath(); ctx.moveTo(PB[a], PB[a + 1]); ctx.lineTo(PB[b], PB[b + 1]); ctx.lineTo(PB[c], PB[c + 1]); ctx.closePath(); ctx.fill(); ctx.stroke();
    } else if (kind === 1) {
      const p = armT[i], t = cfg.tris[i];
      const ux = t[1][0] - t[0][0], uy = t[1][1] - t[0][1], uz = t[1][2] - t[0][2], vx = t[2][0] - t[0][0], vy = t[2][1] - t[0][1], vz = t[2][2] - t[0][2];
      let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx; const l = Math.hypot(nx, ny, nz) || 1;
      const s = 0.5 + 0.5 * Math.abs((nx * F[0] + ny * F[1] + nz * F[2]) / l);
      ctx.fillStyle = ctx.strokeStyle = shade(MODULE_COLOURS[t[3]] || "#555555", s); ctx.lineWidth = 0.8;
      ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(p[3], p[4]); ctx.lineTo(p[6], p[7]); ctx.closePath(); ctx.fill(); ctx.stroke();
    } else if (kind === 2) {
      const p = armS[i]; ctx.strokeStyle = "#1d2633"; ctx.lineWidth = 2.5;
      ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(p[3], p[4]); ctx.stroke();
    } else if (kind < 100) {
      const cls = S.classes[kind - 3], p = cloudP[cls.name];
      ctx.globalAlpha = 0.6; ctx.fillStyle = cls.colour; ctx.fillRect(p[3 * i] - ps / 2, p[3 * i + 1] - ps / 2, ps, ps); ctx.globalAlpha = 1;
    } else {
      const rg = regions[kind - 100], p = regP[kind - 100];
      ctx.fillStyle = rg.cov[i] ? rg.r.colour : "#c1121f";
      ctx.fillRect(p[3 * i] - 2, p[3 * i + 1] - 2, 4, 4);
    }
  }
  status.dataset.ready = "1"; status.dataset.config = current;
  status.dataset.points = String(nPoints); status.dataset.items = String(items.length);
}
function redraw() { if (!pending) { pending = true; requestAnimationFrame(draw); } }

// ---- panel: title, pickers, legend, regions
document.getElementById("title").textContent = S.title;
const selP = document.getElementById("placement"), selN = document.getElementById("n");
const placements = [...new Set(S.configs.map((c) => c.placement))];
for (const p of placements) selP.appendChild(new Option(p, p));
function fillN(placement, want) {
  selN.textContent = "";
  const ns = S.configs.filter((c) => c.placement === placement).map((c) => c.n).sort((a, b) => a - b);
  for (const n of ns) selN.appendChild(new Option(String(n), String(n)));
  const pick = ns.includes(want) ? want : ns.reduce((b, n) => (Math.abs(n - want) < Math.abs(b - want) ? n : b), ns[0]);
  selN.value = String(pick);
}
function show(key) {
  current = key;
  const c = S.configs.find((x) => x.key === key);
  selP.value = c.placement; fillN(c.placement, c.n);
  document.getElementById("config-line").textContent =
    "body " + S.body_name + ", arm on the " + c.placement + ", n = " + c.n + " (" + c.modules.join(", ") + ")";
  const tb = document.querySelector("#legend tbody"); tb.textContent = "";
  for (const cls of S.classes) {
    const tr = el("tr"); tr.dataset.class = cls.name; tr.dataset.volumeL = String(c.volumes_L[cls.name]);
    const td0 = el("td"), cb = el("input"); cb.type = "checkbox"; cb.checked = shown[cls.name];
    cb.addEventListener("change", () => { shown[cls.name] = cb.checked; redraw(); });
    const sw = el("span", "", "swatch"); sw.style.background = cls.colour; td0.append(cb, " ", sw);
    const w = c.ratios["w_" + (cls.name === "E_NV" ? "ENV" : cls.name === "E_V" ? "EV" : "C")];
    tr.append(td0, el("td", cls.label), el("td", fmtL(c.volumes_L[cls.name]), "num"),
              el("td", w === undefined ? "" : w.toFixed(2), "num"), el("td", String(c.counts[cls.name]), "num"));
    tb.appendChild(tr);
  }
  document.getElementById("other-volumes").textContent =
    "R (arm reach) " + fmtL(c.volumes_L.R) + ", H (hands) " + fmtL(c.volumes_L.H) + ", A = H \u222a R " + fmtL(c.volumes_L.A) +
    "; points are a random subsample of R's voxel centres";
  document.getElementById("arm-line").textContent = "arm drawn at motor angles [deg] " +
    c.arm.theta_deg.map((m) => "(" + m.join(", ") + ")").join(" ") +
    (c.arm.reaching ? ", reaching for " + c.arm.reaching : ", reaching out towards " + (c.counts.C ? "C" : c.counts.E_V ? "E_V" : "E_NV")) +
    " (the nearest of 4096 sampled poses)";
  redraw();
}
selP.addEventListener("change", () => { fillN(selP.value, Number(selN.value)); show(selP.value + "/" + selN.value); });
selN.addEventListener("change", () => show(selP.value + "/" + selN.value));
if (regions.length) {
  const t = document.getElementById("regions"); t.hidden = false;
  const tb = t.querySelector("tbody");
  for (const { r } of regions) {
    const tr = el("tr"); tr.dataset.region = r.name; tr.dataset.share = String(r.share);
    const sw = el("span", "", "swatch"); sw.style.background = r.colour; const td0 = el("td"); td0.append(sw);
    tr.append(td0, el("td", r.name), el("td", r.kind), el("td", r.needs),
              el("td", (100 * r.share).toFixed(1) + " %", "num"), el("td", (100 * r.share_A).toFixed(1) + " %", "num"));
    tb.appendChild(tr);
  }
}
if (S.plan) {
  const p = document.getElementById("plan-line"); p.hidden = false;
  p.textContent = "plan: " + S.plan.task + " \u2014 " + S.plan.placement + ", n = " + S.plan.n + ", " + S.plan.autonomy +
    " (" + S.plan.rule + "); region points: coloured where covered, red where not";
}

// ---- interaction
let drag = null;
canvas.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey }; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointerup", () => { drag = null; });
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y; drag.x = e.clientX; drag.y = e.clientY;
  if (drag.pan) { const k = cam.dist / focal; cam.tx -= k * (dx * R[0] - dy * U[0]); cam.ty -= k * (dx * R[1] - dy * U[1]); cam.tz -= k * (dx * R[2] - dy * U[2]); }
  else { cam.yaw -= dx * 0.008; cam.pitch = Math.max(-1.5, Math.min(1.5, cam.pitch + dy * 0.008)); }
  redraw();
});
canvas.addEventListener("wheel", (e) => { e.preventDefault(); cam.dist = Math.max(0.3, Math.min(20, cam.dist * Math.exp(e.deltaY * 0.001))); redraw(); }, { passive: false });
window.addEventListener("resize", redraw);
show(S.selected);
})();
"""
