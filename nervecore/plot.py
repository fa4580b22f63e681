"""Pictures of a result: a matplotlib PNG, or a self-contained interactive HTML viewer.

Both show the input points, the PWL graph, and the parametric curves coloured by kind, with
junctions (PWL vertices of degree > 2) marked. Given ground truth (``gt``: polylines), they draw
it in its own colour (:data:`GT_COLOR`) and colour the curves by their distance to it instead
(:data:`DISTANCE_COLORS`: within 0.5%, 2% or beyond 2% of the part's diagonal). The HTML page
embeds its data and a small canvas renderer (drag to rotate, wheel to zoom, toggles for each
layer); it needs no network to view. :func:`plot_training` draws a training log.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .io import atomic_write
from .grid import PWL

__all__ = ["KIND_COLORS", "GT_COLOR", "DISTANCE_COLORS", "DISTANCE_STEPS", "save_plot", "plot_png",
           "plot_html", "plot_training", "distance_colors"]

KIND_COLORS = {
    "line": "#1f77b4",
    "circle": "#ff7f0e",
    "arc": "#2ca02c",
    "bspline": "#9467bd",
    "ellipse": "#8c564b",
}
_PWL_COLOR = "#555555"
_JUNCTION_COLOR = "#d62728"
_POINT_COLOR = "#8a8a8a"
#: Ground-truth curves.
GT_COLOR = "#00b8d4"
#: Curves by distance to the ground truth: near, off, far (see :data:`DISTANCE_STEPS`).
DISTANCE_COLORS = ("#1a9641", "#f29e00", "#c51b8a")
#: Distance steps of :data:`DISTANCE_COLORS`, as fractions of the part's bounding-box diagonal.
DISTANCE_STEPS = (0.005, 0.02)
_MAX_POINTS = 20000  # points drawn at most (a random subset beyond that, seeded)


def _diagonal(*arrays) -> float:
    parts = [np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in arrays if a is not None and len(a)]
    if not parts:
        return 1.0
    a = np.concatenate(parts)
    return float(np.linalg.norm(a.max(0) - a.min(0))) or 1.0


def _curve_samples(curve, size: float = 2.0) -> np.ndarray:
    """Samples 0.2% of the part's diagonal ``size`` apart (16 to 2000 per curve)."""
    n = int(np.clip(np.ceil(float(getattr(curve, "length", 1.0)) / (0.002 * size)), 16, 2000))
    return np.asarray(curve.sample(n), dtype=np.float64)


def _gt_polylines(gt) -> list:
    return [np.asarray(c, dtype=np.float64).reshape(-1, 3) for c in (gt or []) if len(c) >= 2]


def distance_colors(samples: Sequence[np.ndarray], gt: Sequence[np.ndarray], size: float) -> list:
    """Per curve, one colour index (0, 1, 2 of :data:`DISTANCE_COLORS`) per segment: the distance
    of the segment's midpoint to the ground-truth polylines against :data:`DISTANCE_STEPS` x ``size``."""
    from scipy.spatial import cKDTree

    from .metrics import resample

    dense = [resample(c, 0.002 * size) for c in _gt_polylines(gt)]
    if not dense:
        return [np.full(max(len(s) - 1, 0), 2, dtype=np.int64) for s in samples]
    tree = cKDTree(np.concatenate(dense))
    out = []
    for s in samples:
        mid = (s[1:] + s[:-1]) / 2.0
        d = tree.query(mid)[0] if len(mid) else np.zeros(0)
        out.append(np.searchsorted(np.asarray(DISTANCE_STEPS) * size, d).astype(np.int64))
    return out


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


def save_plot(path: str | os.PathLike, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "",
              gt=None) -> Path:
    """Write a picture chosen by extension: ``.png`` (matplotlib) or ``.html`` (interactive viewer);
    ``gt``: ground-truth polylines, drawn in :data:`GT_COLOR` (curves then coloured by distance)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".png":
        return plot_png(path, points, pwl, curves, title, gt=gt)
    if ext in (".html", ".htm"):
        return plot_html(path, points, pwl, curves, title, gt=gt)
    raise ValueError(f"cannot plot to {path}: use a .png or .html file name")


def plot_png(path, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "", gt=None) -> Path:
    """A 3D matplotlib figure: points, curves coloured by kind (by distance to ``gt`` when
    given, ``gt`` itself in :data:`GT_COLOR`), junctions marked."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.lines import Line2D
        from mpl_toolkits.mplot3d.art3d import Line3DCollection
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("PNG plots need matplotlib: pip install 'nervecore[plot]'") from exc
    path = Path(path)
    gt = _gt_polylines(gt)
    pts = _thin(points)
    size = _diagonal(pts, pwl.vertices if pwl is not None else None, *gt)
    fig = plt.figure(figsize=(8, 8), dpi=120)
    ax = fig.add_subplot(projection="3d")
    if len(pts):
        ax.scatter(*pts.T, s=2.0, c=_POINT_COLOR, alpha=0.45, linewidths=0, depthshade=False)
    if pwl is not None and pwl.num_edges and not curves:
        seg = pwl.vertices[pwl.edges]
        for a, b in seg:
            ax.plot(*np.stack([a, b]).T, color=_PWL_COLOR, lw=0.8)
    handles = []
    for g in gt:
        ax.plot(*g.T, color=GT_COLOR, lw=4.0, alpha=0.9, solid_capstyle="round")
    if gt:
        handles.append(Line2D([], [], color=GT_COLOR, lw=4, label="ground truth"))
    samples = [_curve_samples(c, size) for c in curves]
    if gt:
        codes = distance_colors(samples, gt, size)
        for s, code in zip(samples, codes):
            segs = np.stack([s[:-1], s[1:]], axis=1)
            ax.add_collection3d(Line3DCollection(segs, colors=[DISTANCE_COLORS[k] for k in code], linewidths=1.8))
        for k, (lo, hi) in enumerate(zip((0,) + DISTANCE_STEPS, DISTANCE_STEPS + (None,))):
            label = f"curves, < {hi:.1%} of diagonal from GT" if hi else f"curves, > {lo:.1%} from GT"
            handles.append(Line2D([], [], color=DISTANCE_COLORS[k], lw=2, label=label))
    else:
        seen = set()
        for c, s in zip(curves, samples):
            kind = getattr(c, "kind", "bspline")
            ax.plot(*s.T, color=KIND_COLORS.get(kind, "#000000"), lw=1.8, label=None if kind in seen else kind)
            seen.add(kind)
    j = _junctions(pwl)
    if len(j):
        ax.scatter(*j.T, s=18, c=_JUNCTION_COLOR, marker="o", depthshade=False, label="junction")
    allp = [p for p in [pts, j, pwl.vertices if pwl is not None else None, *gt] if p is not None and len(p)]
    if allp:
        cat = np.concatenate(allp)
        centre, half = (cat.max(0) + cat.min(0)) / 2, (cat.max(0) - cat.min(0)).max() / 2 or 1.0
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    labelled = ax.get_legend_handles_labels()[0]
    if labelled or handles:
        ax.legend(handles=labelled + handles, loc="upper right", fontsize=8)
    ax.set_title((title or f"{len(curves)} curves").replace("$", r"\$"))  # a file name, not math text
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def plot_html(path, points=None, pwl: Optional[PWL] = None, curves: Sequence = (), title: str = "", gt=None) -> Path:
    """A self-contained interactive viewer (no network needed): rotate, zoom, toggle layers;
    with ``gt``, the ground truth in :data:`GT_COLOR` and the curves coloured by distance to it."""
    r6 = lambda a: np.round(np.asarray(a, dtype=np.float64), 5).tolist()  # noqa: E731
    gt = _gt_polylines(gt)
    pts = _thin(points)
    size = _diagonal(pts, pwl.vertices if pwl is not None else None, *gt)
    samples = [_curve_samples(c, size) for c in curves]
    codes = distance_colors(samples, gt, size) if gt else [None] * len(samples)
    data = {
        "title": title or f"{len(curves)} curves",
        "points": r6(pts),
        "pwl": {"vertices": r6(pwl.vertices), "edges": pwl.edges.tolist()} if pwl is not None else None,
        "junctions": r6(_junctions(pwl)),
        "curves": [{"kind": getattr(c, "kind", "bspline"), "points": r6(s),
                    **({"distance": code.tolist()} if code is not None else {})}
                   for c, s, code in zip(curves, samples, codes)],
        "gt": [r6(g) for g in gt],
        "colors": {**KIND_COLORS, "pwl": _PWL_COLOR, "junction": _JUNCTION_COLOR, "gt": GT_COLOR,
                   "distance": list(DISTANCE_COLORS)},
        "steps": list(DISTANCE_STEPS),
    }
    # no "<", ">" or "&" inside the script (JSON escapes them), so no title or name can end it early,
    # open a comment or an entity
    payload = (json.dumps(data, separators=(",", ":"), ensure_ascii=True)
               .replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026"))
    fill = {"__TITLE__": _escape(data["title"]), "__DATA__": payload}
    html = re.sub("__TITLE__|__DATA__", lambda m: fill[m.group(0)], _HTML)  # one pass: nothing filled is re-read
    path = Path(path)
    with atomic_write(path, "w") as fh:
        fh.write(html)
    return path


def _escape(s: str) -> str:
    """Text for an HTML element or attribute."""
    return (str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;").replace("'", "&#39;"))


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
<label id="gtToggle"><input type="checkbox" id="showGt" checked> ground truth</label>
<div id="legend"></div><small>drag: rotate &middot; wheel: zoom &middot; double-click: reset</small></div>
<canvas id="view"></canvas>
<script>
"use strict";
const DATA = __DATA__;
const cv = document.getElementById("view"), ctx = cv.getContext("2d");
let yaw = 0.6, pitch = -0.5, zoom = 1, drag = null;
const all = [].concat(DATA.points, DATA.pwl ? DATA.pwl.vertices : [], ...DATA.curves.map(c => c.points), ...DATA.gt);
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
    ctx.fillStyle = "rgba(110,110,110,0.45)";
    for (const p of DATA.points) { const q = project(p); ctx.fillRect(q[0] - 1, q[1] - 1, 2, 2); }
  }
  if (DATA.pwl && document.getElementById("showPwl").checked)
    for (const e of DATA.pwl.edges) polyline([DATA.pwl.vertices[e[0]], DATA.pwl.vertices[e[1]]], DATA.colors.pwl, 1);
  if (DATA.gt.length && document.getElementById("showGt").checked)
    for (const g of DATA.gt) polyline(g, DATA.colors.gt, 5);
  if (document.getElementById("showCurves").checked)
    for (const c of DATA.curves) {
      if (!c.distance) { polyline(c.points, DATA.colors[c.kind] || "#000", 2.2); continue; }
      for (let i = 0; i + 1 < c.points.length; i++)
        polyline([c.points[i], c.points[i + 1]], DATA.colors.distance[c.distance[i]], 2.2);
    }
  if (document.getElementById("showJunctions").checked) {
    ctx.fillStyle = DATA.colors.junction;
    for (const p of DATA.junctions) { const q = project(p); ctx.beginPath(); ctx.arc(q[0], q[1], 3.5, 0, 7); ctx.fill(); }
  }
}
const kinds = [...new Set(DATA.curves.map(c => c.kind))];
const esc = s => String(s).replace(/[&<>"']/g, ch => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[ch]));
const pct = x => (100 * x).toFixed(1) + "%";
document.getElementById("legend").innerHTML = DATA.gt.length
  ? `<span><i style="background:${DATA.colors.gt}"></i>ground truth (${DATA.gt.length})</span>` +
    [`&lt; ${pct(DATA.steps[0])}`, `&lt; ${pct(DATA.steps[1])}`, `&gt; ${pct(DATA.steps[1])}`].map((t, k) =>
      `<span><i style="background:${DATA.colors.distance[k]}"></i>${t}</span>`).join("") + "<span>of the diagonal from GT</span>"
  : kinds.map(k => `<span><i style="background:${DATA.colors[k] || "#000"}"></i>${esc(k)} (${DATA.curves.filter(c => c.kind === k).length})</span>`).join("");
if (!DATA.gt.length) document.getElementById("gtToggle").style.display = "none";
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


def plot_training(log_path, path) -> Path:
    """``curves.png`` of a training run: the mean losses per epoch (log scale) and, when the
    log has them, the validation figures (R_o, P_o, C_e; CD and HD of the PWL graph, or of the
    pipeline with ``--val-pipeline``) per epoch. ``log_path`` is the run's ``log.jsonl``."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("training plots need matplotlib: pip install 'nervecore[plot]'") from exc
    rows = []
    for line in Path(log_path).read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill: the next epoch rewrites the picture
        if isinstance(row, dict) and "epoch" in row and not row.get("partial"):  # (a stretch's stop)
            rows.append(row)
    epochs = [r["epoch"] for r in rows]
    losses = sorted({k for r in rows for k, v in r.items() if k.startswith("loss") and isinstance(v, (int, float))})
    val = [r.get("val") or {} for r in rows]
    rates = [k for k in ("R_o", "P_o", "C_e", "inst_f1") if any(isinstance(v.get(k), (int, float)) for v in val)]
    dists = [k for k in ("CD", "HD", "pwl_cd", "pwl_hd", "param_cd", "param_hd")
             if any(isinstance(v.get(k), (int, float)) for v in val)]
    panels = 1 + bool(rates) + bool(dists)
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), dpi=110, squeeze=False)
    ax = axes[0][0]
    for k in losses:
        ys = [r.get(k) for r in rows]
        ax.plot(epochs, [y if isinstance(y, (int, float)) else np.nan for y in ys], marker="o", ms=3, label=k)
    ax.set(title="training losses (mean per epoch)", xlabel="epoch", yscale="log" if losses else "linear")
    at = 1
    for keys, title, log in ((rates, "validation", False), (dists, "validation distances", True)):
        if not keys:
            continue
        ax = axes[0][at]
        at += 1
        for k in keys:
            ys = [v.get(k) for v in val]
            ax.plot(epochs, [y if isinstance(y, (int, float)) else np.nan for y in ys], marker="o", ms=3, label=k)
        ax.set(title=title, xlabel="epoch", yscale="log" if log else "linear")
    for a in axes[0]:
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png")
    plt.close(fig)
    return path
