"""Pictures of a result: a matplotlib PNG, or a self-contained interactive HTML viewer.

Both show the input points faintly, the PWL graph, and the parametric curves coloured by
kind, with junctions (PWL vertices of degree > 2) marked. The HTML page embeds its data and
a small canvas renderer (drag to rotate, wheel to zoom, toggles for each layer); it needs no
network to view.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .io import atomic_write
from .pwl import PWL

__all__ = ["KIND_COLORS", "save_plot", "plot_png", "plot_html"]

KIND_COLORS = {
    "line": "#1f77b4",
    "circle": "#ff7f0e",
    "arc": "#2ca02c",
    "bspline": "#9467bd",
    "ellipse": "#8c564b",
}
_PWL_COLOR = "#555555"
_JUNCTION_COLOR = "#d62728"
_MAX_POINTS = 20000  # points drawn at most (a random subset beyond that, seeded)


def _curve_samples(curve) -> np.ndarray:
    n = int(np.clip(np.ceil(float(getattr(curve, "length", 1.0)) / 0.005), 16, 4000))
    return np.asarray(curve.sample(n), dtype=np.float64)


def _thin(points: Optional[np.ndarray]) -> np.ndarray:
    if points is None:
        return np.zeros((0, 3))
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) > _MAX_POINTS:
        pts = pts[np.random.default_rng(0).choice(len(pts), _MAX_POINTS, replace=False)]
    return pts


def _junctions(pwl: Optional[PWL]) -> np.ndarray:
    if pwl is None or pwl.num_vertices == 0:
        return np.zeros((0, 3))
    return pwl.vertices[pwl.degrees() > 2]


def save_plot(path: str | os.PathLike, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "") -> Path:
    """Write a picture chosen by extension: ``.png`` (matplotlib) or ``.html`` (interactive viewer)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".png":
        return plot_png(path, points, pwl, curves, title)
    if ext in (".html", ".htm"):
        return plot_html(path, points, pwl, curves, title)
    raise ValueError(f"cannot plot to {path}: use a .png or .html file name")


def plot_png(path, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "") -> Path:
    """A 3D matplotlib figure: points faint, curves coloured by kind, junctions marked."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("PNG plots need matplotlib: pip install 'nervecore[plot]'") from exc
    path = Path(path)
    fig = plt.figure(figsize=(8, 8), dpi=120)
    ax = fig.add_subplot(projection="3d")
    pts = _thin(points)
    if len(pts):
        ax.scatter(*pts.T, s=0.3, c="#999999", alpha=0.15, linewidths=0, depthshade=False)
    if pwl is not None and pwl.num_edges and not curves:
        seg = pwl.vertices[pwl.edges]
        for a, b in seg:
            ax.plot(*np.stack([a, b]).T, color=_PWL_COLOR, lw=0.8)
    seen = set()
    for c in curves:
        s = _curve_samples(c)
        kind = getattr(c, "kind", "bspline")
        ax.plot(*s.T, color=KIND_COLORS.get(kind, "#000000"), lw=1.8, label=None if kind in seen else kind)
        seen.add(kind)
    j = _junctions(pwl)
    if len(j):
        ax.scatter(*j.T, s=18, c=_JUNCTION_COLOR, marker="o", depthshade=False, label="junction")
    allp = [p for p in (pts, j, pwl.vertices if pwl is not None else None) if p is not None and len(p)]
    if allp:
        cat = np.concatenate(allp)
        centre, half = (cat.max(0) + cat.min(0)) / 2, (cat.max(0) - cat.min(0)).max() / 2 or 1.0
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    if seen or len(j):
        ax.legend(loc="upper right")
    ax.set_title(title or f"{len(curves)} curves")
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def plot_html(path, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "") -> Path:
    """A self-contained interactive viewer (no network needed): rotate, zoom, toggle layers."""
    r6 = lambda a: np.round(np.asarray(a, dtype=np.float64), 5).tolist()  # noqa: E731
    data = {
        "title": title or f"{len(curves)} curves",
        "points": r6(_thin(points)),
        "pwl": {"vertices": r6(pwl.vertices), "edges": pwl.edges.tolist()} if pwl is not None else None,
        "junctions": r6(_junctions(pwl)),
        "curves": [{"kind": getattr(c, "kind", "bspline"), "points": r6(_curve_samples(c))} for c in curves],
        "colors": {**KIND_COLORS, "pwl": _PWL_COLOR, "junction": _JUNCTION_COLOR},
    }
    html = _HTML.replace("__DATA__", json.dumps(data, separators=(",", ":"))).replace(
        "__TITLE__", _escape(data["title"])
    )
    path = Path(path)
    with atomic_write(path, "w") as fh:
        fh.write(html)
    return path


def _escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__ - nervecore</title>
<style>
 body{margin:0;font:13px system-ui,sans-serif;background:#fff;color:#222;overflow:hidden}
 #bar{position:absolute;top:8px;left:8px;background:rgba(255,255,255,.9);padding:6px 10px;border-radius:6px;box-shadow:0 1px 4px rgba(0,0,0,.2)}
 #bar label{margin-right:10px;cursor:pointer} #legend span{display:inline-block;margin-right:8px}
 #legend i{display:inline-block;width:12px;height:3px;margin-right:3px;vertical-align:middle}
 canvas{display:block}
</style></head><body>
<div id="bar"><b>__TITLE__</b><br>
<label><input type="checkbox" id="showPoints" checked> points</label>
<label><input type="checkbox" id="showPwl"> PWL</label>
<label><input type="checkbox" id="showCurves" checked> curves</label>
<label><input type="checkbox" id="showJunctions" checked> junctions</label>
<div id="legend"></div><small>drag: rotate &middot; wheel: zoom &middot; double-click: reset</small></div>
<canvas id="view"></canvas>
<script>
"use strict";
const DATA = __DATA__;
const cv = document.getElementById("view"), ctx = cv.getContext("2d");
let yaw = 0.6, pitch = -0.5, zoom = 1, drag = null;
const all = [].concat(DATA.points, DATA.pwl ? DATA.pwl.vertices : [], ...DATA.curves.map(c => c.points));
const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
for (const p of all) for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], p[a]); hi[a] = Math.max(hi[a], p[a]); }
if (!all.length) { lo.fill(-1); hi.fill(1); }
const ctr = [0,1,2].map(a => (lo[a] + hi[a]) / 2);
const ext = Math.max(...[0,1,2].map(a => hi[a] - lo[a]), 1e-9) / 2;
function project(p) {
  const x = p[0]-ctr[0], y = p[1]-ctr[1], z = p[2]-ctr[2];
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  const x1 = cy*x + sy*y, y1 = -sy*x + cy*y;
  const y2 = cp*y1 - sp*z, z2 = sp*y1 + cp*z;
  const s = Math.min(cv.width, cv.height) * 0.45 * zoom / ext;
  return [cv.width/2 + s*x1, cv.height/2 - s*z2, y2];
}
function polyline(pts, color, width) {
  if (pts.length < 2) return;
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
  pts.forEach((p, i) => { const q = project(p); i ? ctx.lineTo(q[0], q[1]) : ctx.moveTo(q[0], q[1]); });
  ctx.stroke();
}
function draw() {
  cv.width = window.innerWidth; cv.height = window.innerHeight;
  ctx.clearRect(0, 0, cv.width, cv.height);
  if (document.getElementById("showPoints").checked) {
    ctx.fillStyle = "rgba(120,120,120,0.25)";
    for (const p of DATA.points) { const q = project(p); ctx.fillRect(q[0], q[1], 1.5, 1.5); }
  }
  if (DATA.pwl && document.getElementById("showPwl").checked)
    for (const e of DATA.pwl.edges) polyline([DATA.pwl.vertices[e[0]], DATA.pwl.vertices[e[1]]], DATA.colors.pwl, 1);
  if (document.getElementById("showCurves").checked)
    for (const c of DATA.curves) polyline(c.points, DATA.colors[c.kind] || "#000", 2.2);
  if (document.getElementById("showJunctions").checked) {
    ctx.fillStyle = DATA.colors.junction;
    for (const p of DATA.junctions) { const q = project(p); ctx.beginPath(); ctx.arc(q[0], q[1], 3.5, 0, 7); ctx.fill(); }
  }
}
const kinds = [...new Set(DATA.curves.map(c => c.kind))];
document.getElementById("legend").innerHTML = kinds.map(k =>
  `<span><i style="background:${DATA.colors[k] || "#000"}"></i>${k} (${DATA.curves.filter(c => c.kind === k).length})</span>`).join("");
cv.addEventListener("mousedown", e => drag = [e.clientX, e.clientY]);
window.addEventListener("mouseup", () => drag = null);
window.addEventListener("mousemove", e => {
  if (!drag) return;
  yaw += (e.clientX - drag[0]) * 0.01; pitch += (e.clientY - drag[1]) * 0.01; drag = [e.clientX, e.clientY]; draw();
});
cv.addEventListener("wheel", e => { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); }, {passive: false});
cv.addEventListener("dblclick", () => { yaw = 0.6; pitch = -0.5; zoom = 1; draw(); });
document.querySelectorAll("input").forEach(i => i.addEventListener("change", draw));
window.addEventListener("resize", draw);
draw();
</script></body></html>
"""
