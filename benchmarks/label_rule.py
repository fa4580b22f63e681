"""How sharp are the edges the real ground truth labels? Dihedral angles measured from the points.

Calibrates the synthetic label rule (:mod:`nervecore.data.brep`: a B-Rep edge is a feature
curve when its faces' normals turn by more than ``sharp_angle`` somewhere along it) against
the ABC dev set, whose ground truth comes from another rule. Everything is measured from the
point clouds alone, in the network's frame (bounding-box centre at the origin, longest side
to [-0.9, 0.9]; a cube edge is l = 2/32):

* per-point normals: PCA over the ``--k`` (16) nearest neighbours (unoriented), and the
  distance r_k to the k-th neighbour (how far the normal's support reaches; ~0.45 l here);
* at a sample c of a curve, with tangent t: the points within ``--radius`` (1.5 l) of c and
  within 0.5 l of the plane through c normal to t (a cross-section), whose normals are
  reliable (farther than max(0.5 l, r_k) from the measured curve and from every GT curve),
  their normals projected into the section, split into two sides by 2-means on their
  directions from the curve. Two readings: *mean*, the angle between the two sides' mean
  normals (what a network sees over the radius), and *at the curve*, each side's normal
  angle extrapolated to the curve by a straight-line fit against the distance (what the B-Rep
  rule tests: a tangent plane-to-cylinder junction reads ~0 there). Folded (turn > 90) when
  the sides' mean directions say so. Not measured: fewer than 4 reliable points on a side, or
  positions disagreeing with the normals by over 30 degrees (a face narrower than the
  excluded band, a thin wall's far side); the at-the-curve reading also needs each side's
  normals to follow one curvature (3 degrees RMS). Samples within 0.5 l of an open curve's
  ends are skipped (a third face there). Predicted curves are snapped to the nearest point.

Rows: the dev GT curves by type (length-weighted: samples every l/4 of arc length); the GT
length the packaged model (torch, default weights) misses (farther than 2 l from its PWL);
the model's PWL / curves, all and 2-3 l / over 3 l from any GT sample (spurious); random
surface points farther than 3 l from the GT (a random tangent direction; "planar" when a
plane fits the radius ball within 0.02 l RMS) as the estimator's noise floor; optionally
(``--synthetic DIR``) the GT curves of built synthetic parts, whose B-Rep dihedral is known
to exceed the build's ``sharp_angle``: the estimator's own false-low rate. Then a crease scan
of the unlabelled surface (is there a crease the GT leaves out?), the per-curve shares below
thresholds, and the radii of the dev GT circles and arcs (fitted, in l), which of them are
hole rims (the planar face lies outside the circle), and how much of each the model recovers.

    python benchmarks/label_rule.py [--dev DIR] [--k 16] [--radius 1.5] [--cache FILE.npz]
                                    [--synthetic DIR --synthetic-limit 40]

The dev set is only looked at (statistics), never trained on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nervecore.metrics import resample  # noqa: E402
from nervecore.grid import normalization_for  # noqa: E402

L = 2.0 / 32  # cube edge at the packaged model's resolution, in the normalised frame
STEP = L / 4  # arc-length spacing of the measured samples
MAX_MISFIT = 3.0  # degrees: a side's normals must follow one curvature for the at-the-curve reading
TYPE_NAMES = {1: "bspline", 2: "line", 3: "circle", 4: "arc"}
QS = (5, 10, 25, 50, 75, 90)
BELOW = (10, 15, 20, 30, 45)


def _shared() -> Path:
    env = os.environ.get("NERVECORE_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1] / ".." / "shared"


# ----------------------------------------------------------------------------- estimator


class Surface:
    """A normalised point cloud with PCA normals, their support radius, and the GT curves' distance."""

    def __init__(self, points: np.ndarray, gt_samples: np.ndarray, k: int, radius: float):
        self.points = np.asarray(points, dtype=np.float64)
        self.tree = cKDTree(self.points)
        self.radius = radius
        dist, nbr = self.tree.query(self.points, k=k)
        self.rk = dist[:, -1]
        nb = self.points[nbr] - self.points[nbr].mean(axis=1, keepdims=True)
        _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
        self.normals = vecs[:, :, 0]  # smallest eigenvalue's eigenvector
        self.gt_tree = cKDTree(gt_samples) if len(gt_samples) else None
        self.d_gt = self.gt_tree.query(self.points)[0] if self.gt_tree is not None else np.full(len(points), np.inf)
        self.clear = np.maximum(0.5 * L, self.rk)  # a reliable normal's distance from any curve

    def dihedral(self, c: np.ndarray, t: np.ndarray) -> Tuple[float, float, float, float]:
        """(mean, edge, spread, junction): the dihedral across a curve at ``c`` with unit tangent ``t``.

        Everything is measured in the cross-section (normals projected onto the plane normal
        to ``t``). mean: the angle in degrees between the two sides' mean normals, the turn a
        network sees at this radius; edge: the same with each side's normals extrapolated to
        the curve (a straight-line fit of the normal's angle against the distance from the
        curve), the dihedral *at* the curve that the B-Rep rule tests: a tangent junction of a
        plane and a cylinder reads about 0 there though its mean reading is not; spread: the
        larger of the two sides' RMS normal angles about their means, in degrees (about 0 on
        both sides of a crease between flat faces); junction: 1 where one side is flat (spread
        under 1 degree, curvature under 0.05 rad per l) and the other curved (over 0.2 rad per l),
        else 0 (with edge near 0: a tangent plane-to-curved junction, a fillet's boundary). edge
        is NaN where a side's normal angle is not a straight line of the distance within 3
        degrees RMS; all are NaN where not measurable, or where the points' positions disagree
        with the normals by more than 30 degrees (a face narrower than the excluded band, the
        far side of a thin wall).
        """
        nan = (np.nan, np.nan, np.nan, np.nan)
        idx = np.asarray(self.tree.query_ball_point(c, self.radius), dtype=np.int64)
        if len(idx) < 8:
            return nan
        q = self.points[idx] - c
        along = q @ t
        e1 = np.cross(t, _not_parallel(t))
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(t, e1)
        x = np.stack([q @ e1, q @ e2], axis=1)
        r = np.linalg.norm(x, axis=1)
        nrm = self.normals[idx]
        n2 = np.stack([nrm @ e1, nrm @ e2], axis=1)
        n2len = np.linalg.norm(n2, axis=1)
        clear = self.clear[idx]
        keep = (np.abs(along) < 0.5 * L) & (r > clear) & (self.d_gt[idx] > clear) & (n2len > 0.5)
        if keep.sum() < 8:
            return nan
        r, u, n2 = r[keep], x[keep] / r[keep, None], n2[keep] / n2len[keep, None]
        side = _two_means(u)
        if side is None or side.sum() < 4 or (~side).sum() < 4:
            return nan
        axes, edge_axes, spreads, bends, misfit = [], [], [], [], 0.0
        for m in (~side, side):
            ax = _axis(n2[m])
            nn = n2[m] * np.sign(n2[m] @ ax)[:, None]
            phi = np.arctan2(ax[0] * nn[:, 1] - ax[1] * nn[:, 0], nn @ ax)  # signed angle from the axis
            slope, icpt = _line_fit(r[m], phi)
            axes.append(ax)
            edge_axes.append(_rotate2(ax, icpt))
            spreads.append(float(np.degrees(np.sqrt(np.mean((phi - phi.mean()) ** 2)))))
            bends.append(abs(slope) * L)
            misfit = max(misfit, float(np.degrees(np.sqrt(np.mean((phi - icpt - slope * r[m]) ** 2)))))
        da, db = u[~side].mean(axis=0), u[side].mean(axis=0)
        da /= np.linalg.norm(da) or 1.0
        db /= np.linalg.norm(db) or 1.0
        # the section turns by 180 - angle(da, db); beyond 90 the folded reading holds
        turn = 180.0 - float(np.degrees(np.arccos(np.clip(da @ db, -1.0, 1.0))))
        mean, edge = (_unoriented(a, b, turn > 90.0) for a, b in (axes, edge_axes))
        if abs(turn - mean) > 30.0:
            return nan
        if misfit > MAX_MISFIT:
            edge = np.nan  # a side not of one curvature (a bump, a third face): no extrapolation
        flat = [sp < 1.0 and b < 0.05 for sp, b in zip(spreads, bends)]
        junction = float(any(flat) and max(bends) > 0.2)
        return mean, edge, max(spreads), junction

    def snap(self, c: np.ndarray) -> np.ndarray:
        """The nearest surface sample (predicted curves need not lie on the surface)."""
        return self.points[self.tree.query(c)[1]]

    def planar(self, c: np.ndarray, tol: float = 0.02 * L) -> bool:
        idx = self.tree.query_ball_point(c, self.radius)
        if len(idx) < 8:
            return False
        q = self.points[idx] - self.points[idx].mean(axis=0)
        return bool(np.sqrt(max(np.linalg.eigvalsh(q.T @ q)[0], 0.0) / len(idx)) < tol)


def _not_parallel(t: np.ndarray) -> np.ndarray:
    return np.eye(3)[int(np.argmin(np.abs(t)))]


def _line_fit(x: np.ndarray, y: np.ndarray) -> Tuple[float, float]:
    """Slope and intercept of the least-squares line (slope 0 when x hardly varies)."""
    xm, ym = x.mean(), y.mean()
    var = float(((x - xm) ** 2).sum())
    slope = float(((x - xm) * (y - ym)).sum() / var) if var > 1e-12 else 0.0
    return slope, float(ym - slope * xm)


def _rotate2(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _unoriented(a: np.ndarray, b: np.ndarray, folded: bool) -> float:
    theta = float(np.degrees(np.arccos(min(1.0, abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))))))
    return 180.0 - theta if folded else theta


def _axis(n: np.ndarray) -> np.ndarray:
    """The principal axis of unoriented unit vectors."""
    return np.linalg.eigh(n.T @ n)[1][:, -1]


def _two_means(u: np.ndarray, iters: int = 8) -> Optional[np.ndarray]:
    """2-means of unit directions (cosine), seeded with a far-apart pair; True = second cluster."""
    ca = u[0]
    cb = u[int(np.argmin(u @ ca))]
    ca = u[int(np.argmin(u @ cb))]
    side = None
    for _ in range(iters):
        new = (u @ cb) > (u @ ca)
        if side is not None and np.array_equal(new, side):
            break
        side = new
        if side.all() or not side.any():
            return None
        ca, cb = u[~side].mean(axis=0), u[side].mean(axis=0)
        ca /= np.linalg.norm(ca) or 1.0
        cb /= np.linalg.norm(cb) or 1.0
    return side


def samples_with_tangents(polyline: np.ndarray, step: float = STEP, trim: float = 0.5 * L):
    """Samples every ``step`` of arc length, their unit tangents; ``trim`` dropped at open ends."""
    p = resample(np.asarray(polyline, dtype=np.float64), step)
    if len(p) < 3:
        return np.zeros((0, 3)), np.zeros((0, 3))
    closed = np.linalg.norm(polyline[0] - polyline[-1]) < 1e-6
    if closed:
        ext = np.concatenate([p[-2:-1], p, p[1:2]])
        tang = ext[2:] - ext[:-2]
    else:
        tang = np.gradient(p, axis=0)
    norm = np.linalg.norm(tang, axis=1)
    ok = norm > 0
    if not closed:
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        ok &= (s >= trim) & (s <= s[-1] - trim)
    return p[ok], tang[ok] / norm[ok, None]


# ----------------------------------------------------------------------------- circles


def fit_circle(pts: np.ndarray):
    """Centre, unit normal and radius of the circle through 3D samples (plane by PCA, Kasa fit)."""
    c0 = pts.mean(axis=0)
    q = pts - c0
    _, vecs = np.linalg.eigh(q.T @ q)
    n, e1, e2 = vecs[:, 0], vecs[:, 2], vecs[:, 1]
    x, y = q @ e1, q @ e2
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    sol = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    cx, cy = sol[0] / 2, sol[1] / 2
    r = float(np.sqrt(max(sol[2] + cx * cx + cy * cy, 0.0)))
    return c0 + cx * e1 + cy * e2, n, r


def rim_side(surface: Surface, curve: np.ndarray, center, normal, radius) -> str:
    """Where the circle's planar face lies: 'outside' (a hole / pocket rim), 'inside' (a boss top
    or a hole bottom), or 'both' / 'none'."""
    near = cKDTree(resample(curve, STEP))
    idx = np.asarray(surface.tree.query_ball_point(center, radius + 1.2 * L), dtype=np.int64)
    if len(idx) == 0:
        return "none"
    q = surface.points[idx] - center
    h = q @ normal
    radial = np.linalg.norm(q - h[:, None] * normal, axis=1) - radius
    d = near.query(surface.points[idx])[0]
    band = (np.abs(h) < 0.15 * L) & (d > 0.25 * L) & (d < 1.0 * L)
    n_in, n_out = int((band & (radial < 0)).sum()), int((band & (radial > 0)).sum())
    if n_in + n_out < 6:
        return "none"
    frac = n_in / (n_in + n_out)
    return "inside" if frac > 0.8 else "outside" if frac < 0.2 else "both"


# ----------------------------------------------------------------------------- data


def load_dev(path: Path):
    with np.load(path) as d:
        pts, curves, types = d["points"].astype(np.float64), d["curves"].astype(np.float64), d["curve_type"]
    norm = normalization_for(pts, extent=0.9)
    return norm, norm.to_grid(pts), [norm.to_grid(c) for c in curves], [int(t) for t in types]


def predictions(dev_files: List[Path], cache: Optional[Path]) -> Dict[str, dict]:
    """The packaged model's PWL polylines and curve samples per dev shape (input frame)."""
    if cache is not None and cache.is_file():
        with np.load(cache, allow_pickle=False) as d:
            doc = json.loads(str(d["index"]))
            return {name: {"pwl": [d[k] for k in v["pwl"]], "curves": [d[k] for k in v["curves"]]}
                    for name, v in doc.items()}
    import nervecore

    model = nervecore.load_model("torch")
    out, arrays, index = {}, {}, {}
    for f in dev_files:
        with np.load(f) as d:
            pts = d["points"]
        res = nervecore.extract(pts, model=model)
        pwl = [p for p in res.pwl.polylines() if len(p) >= 2]
        curves = [c.sample(max(2, int(np.ceil(c.length / 0.002)) + 1)) for c in res.curves]
        out[f.stem] = {"pwl": pwl, "curves": curves}
        index[f.stem] = {"pwl": [], "curves": []}
        for key, items in (("pwl", pwl), ("curves", curves)):
            for i, a in enumerate(items):
                name = f"{f.stem}_{key}_{i}"
                arrays[name] = a
                index[f.stem][key].append(name)
    if cache is not None:
        np.savez_compressed(cache, index=np.array(json.dumps(index)), **arrays)
    return out


# ----------------------------------------------------------------------------- report

SCAN_EVERY = 3  # the crease scan looks at every third surface point
CREASE_SPREAD = 2.0  # degrees: both sides' normals this close to their means: a crease between flat faces


def _stats(triples, which: int, points: bool = False) -> dict:
    """Percentiles of reading ``which`` (0 mean, 1 edge), the shares below thresholds, crease-like."""
    arr = np.asarray(triples, dtype=float).reshape(-1, 4)
    ang, spread = arr[:, which], arr[:, 2]
    fin = np.isfinite(ang)
    out = {"n": len(arr), "measured": int(fin.sum()), "points": points}
    if fin.any():
        out["q"] = np.percentile(ang[fin], QS)
        out["below"] = {b: float((ang[fin] < b).mean()) for b in BELOW}
        out["crease"] = float((spread[fin] < CREASE_SPREAD).mean())
    return out


def _row(name: str, st: dict) -> str:
    n = f"{st['n']} pts" if st["points"] else f"{st['n'] * STEP / L:.0f} l"
    meas = f"{100 * st['measured'] / max(st['n'], 1):.0f}%"
    if "q" not in st:
        return f"| {name} | {n} | {meas} |" + " n/a |" * (len(QS) + len(BELOW) + 1)
    qs = " | ".join(f"{v:.1f}" for v in st["q"])
    below = " | ".join(f"{100 * st['below'][b]:.0f}%" for b in BELOW)
    return f"| {name} | {n} | {meas} | {qs} | {below} | {100 * st['crease']:.0f}% |"


def _header() -> List[str]:
    cols = (["samples on", "length", "measured"] + [f"p{q}" for q in QS] + [f"< {b} deg" for b in BELOW]
            + ["crease-like"])
    return ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]


MISSED = "GT missed by the model (> 2 l from its PWL)"
SURFACE = "surface > 3 l from GT, random direction"
PLANAR = "... planar there (plane fit < 0.02 l RMS)"
CURVED = "... curved there"


def measure_dev(dev_files, preds, k, radius, rng):
    acc: Dict[str, list] = {}
    per_curve = []  # (type, length, p90 of the edge reading)
    circles = []  # (type, radius in l, rim side, recovered share, length in l)
    scan = []  # (mean, edge, spread, junction, crease length in l it stands for)

    def add(key, pairs):
        acc.setdefault(key, []).extend(pairs)

    for f in dev_files:
        norm, pts, gt, types = load_dev(f)
        gt_dense = np.concatenate([resample(c, 0.05 * L) for c in gt])
        surf = Surface(pts, gt_dense, k, radius * L)
        pred = preds[f.stem]
        pwl = [norm.to_grid(p) for p in pred["pwl"]]
        pwl_dense = np.concatenate([resample(p, 0.05 * L) for p in pwl]) if pwl else np.zeros((0, 3))
        pwl_tree = cKDTree(pwl_dense) if len(pwl_dense) else None
        for c, ty in zip(gt, types):
            s, t = samples_with_tangents(c)
            triples = [surf.dihedral(p, d) for p, d in zip(s, t)]
            name = TYPE_NAMES.get(ty, str(ty))
            add(f"GT {name}", triples)
            add("GT all", triples)
            length = float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())
            ang = np.array([e for _, e, _, _ in triples], dtype=float)
            fin = ang[np.isfinite(ang)]
            per_curve.append((name, length, np.percentile(fin, 90) if len(fin) >= 3 else np.nan))
            recovered = np.nan
            if len(s):
                missed = pwl_tree.query(s)[0] > 2 * L if pwl_tree is not None else np.ones(len(s), bool)
                add(MISSED, [tr for tr, m in zip(triples, missed) if m])
                recovered = 1.0 - float(missed.mean())
            if ty in (3, 4):
                center, normal, r = fit_circle(c)
                circles.append((name, r / L, rim_side(surf, c, center, normal, r), recovered, length / L))
        for key, polys in (("PWL", pwl), ("curves", [norm.to_grid(p) for p in pred["curves"]])):
            for p in polys:
                s, t = samples_with_tangents(p, trim=0.0)
                if not len(s):
                    continue
                d = surf.gt_tree.query(s)[0]
                for label, sel in ((f"model {key}, all", np.ones(len(s), bool)),
                                   (f"model {key}, 2-3 l from GT", (d > 2 * L) & (d <= 3 * L)),
                                   (f"model {key}, > 3 l from GT (spurious)", d > 3 * L)):
                    add(label, [surf.dihedral(surf.snap(a), b) for a, b in zip(s[sel], t[sel])])
        # the noise floor: random surface points far from the GT, a random tangent in the local plane
        cand = np.flatnonzero(surf.d_gt > 3 * L)
        pick = rng.choice(cand, size=min(400, len(cand)), replace=False) if len(cand) else cand
        for i in pick:
            t = np.cross(surf.normals[i], rng.normal(size=3))
            t /= np.linalg.norm(t)
            triple = surf.dihedral(surf.points[i], t)
            add(SURFACE, [triple])
            add(PLANAR if surf.planar(surf.points[i]) else CURVED, [triple])
        # unlabelled creases: where the normals vary (not flat), cut across the direction they
        # do not vary in; a crease through c reads crease-like with its angle, and every point
        # within ~0.5 l of it does, so a hit stands for ~(area per point) / (1 l) of crease length
        area = np.pi * float(np.median(surf.rk)) ** 2 / k / (L * L)  # surface per point, in l^2
        for i in np.flatnonzero(surf.d_gt > radius * L + L)[::SCAN_EVERY]:
            nb = surf.tree.query_ball_point(surf.points[i], L)
            w, vecs = np.linalg.eigh(surf.normals[nb].T @ surf.normals[nb])
            if w[1] < 5e-4 * len(nb):  # the normals vary by under ~3 degrees (a flat region)
                continue
            scan.append(surf.dihedral(surf.points[i], vecs[:, 0]) + (SCAN_EVERY * area,))
        print(f"  {f.stem}: {len(gt)} GT curves, {len(pwl)} PWL paths", file=sys.stderr)
    return acc, per_curve, circles, scan


def measure_synthetic(root: Path, limit: int, k, radius):
    from nervecore.data import Dataset

    ds = Dataset(root, resolution=None)
    acc: Dict[str, list] = {}
    per_curve = []
    for i in range(min(limit, len(ds))):
        shape = ds.shape(i)
        norm = normalization_for(shape.points, extent=0.9)
        pts = norm.to_grid(shape.points.astype(np.float64))
        curves = [norm.to_grid(c) for c in shape.curves]
        surf = Surface(pts, np.concatenate([resample(c, 0.05 * L) for c in curves]), k, radius * L)
        for c, kind in zip(curves, shape.kinds):
            s, t = samples_with_tangents(c)
            triples = [surf.dihedral(p, d) for p, d in zip(s, t)]
            acc.setdefault(f"synthetic GT {kind}", []).extend(triples)
            acc.setdefault("synthetic GT all", []).extend(triples)
            edge = np.array([e for _, e, _, _ in triples], dtype=float)
            edge = edge[np.isfinite(edge)]
            per_curve.append((kind, float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()),
                              np.percentile(edge, 90) if len(edge) >= 3 else np.nan))
    return acc, per_curve


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dev", default=str(_shared() / "data" / "abc-dev"))
    ap.add_argument("--k", type=int, default=16, help="neighbours of the PCA normals (default 16)")
    ap.add_argument("--radius", type=float, default=1.5, help="cross-section radius in cube edges l (default 1.5)")
    ap.add_argument("--cache", default=None, help="an .npz to keep the model's predictions in (reused if present)")
    ap.add_argument("--synthetic", default=None, help="a built synthetic dataset: also measure its GT curves")
    ap.add_argument("--synthetic-limit", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    dev_files = sorted(Path(args.dev).glob("*.npz"))
    if not dev_files:
        print(f"no .npz files in {args.dev}", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    preds = predictions(dev_files, Path(args.cache) if args.cache else None)
    acc, per_curve, circles, scan = measure_dev(dev_files, preds, args.k, args.radius, np.random.default_rng(args.seed))
    syn_curves = []
    if args.synthetic:
        syn_acc, syn_curves = measure_synthetic(Path(args.synthetic), args.synthetic_limit, args.k, args.radius)
        acc.update(syn_acc)

    order = (["GT all"] + [f"GT {n}" for n in TYPE_NAMES.values()] + [MISSED]
             + [f"model {k}, {w}" for k in ("PWL", "curves")
                for w in ("all", "2-3 l from GT", "> 3 l from GT (spurious)")]
             + [SURFACE, PLANAR, CURVED] + sorted(k for k in acc if k.startswith("synthetic")))
    for which, title in ((1, "at the curve (each side's normals extrapolated to it): what the B-Rep rule tests"),
                         (0, f"between the sides' mean normals over {args.radius:g} l: the turn the network sees")):
        print(f"\nDihedral angle (degrees) {title}. Estimated from the points: k = {args.k} PCA normals, "
              f"cross-section radius {args.radius:g} l, l = 2/32; {len(dev_files)} dev shapes.\n")
        out = _header()
        for key in order:
            if key in acc:
                out.append(_row(key, _stats(acc[key], which, points=key in (SURFACE, PLANAR, CURVED))))
        print("\n".join(out))
    print(f"\n(length: arc length sampled, in l; surface rows: points. measured: samples with 4+ reliable points "
          f"on each side whose positions agree with the normals within 30 degrees. crease-like: both sides' normals "
          f"within {CREASE_SPREAD:g} degrees RMS of their mean across the section, i.e. flat faces (or the rulings "
          f"of a cylinder) meeting at the curve rather than a surface curved at this scale.)")

    bands = (0, 5, 15, 20, 30, 45, 181)
    gt_tr = np.asarray(acc["GT all"], dtype=float)
    sc = np.asarray(scan, dtype=float).reshape(-1, 5)
    print(f"\nLength (in l) by dihedral angle: the dev GT against unlabelled surface (the crease scan: every "
          f"{SCAN_EVERY}rd point > {args.radius + 1:g} l from the GT where the normals vary, cut across the direction "
          f"they do not vary in; a crease is seen from ~1 l of surface, so its length is approximate)")
    print("| dihedral | " + " | ".join(f"{a}-{b}" for a, b in zip(bands[:-1], bands[1:])) + " | not measured |")
    print("|" + " --- |" * (len(bands) + 1))
    gt_w = np.full(len(gt_tr), STEP / L)
    for label, ang, w in (("dev GT, at the curve", gt_tr[:, 1], gt_w),
                          ("dev GT, mean normals", gt_tr[:, 0], gt_w),
                          ("unlabelled, at the curve", sc[:, 1], sc[:, 4]),
                          ("unlabelled, mean normals", sc[:, 0], sc[:, 4])):
        cells = [f"{w[(ang >= a) & (ang < b)].sum():.0f}" for a, b in zip(bands[:-1], bands[1:])]
        print(f"| {label} | " + " | ".join(cells) + f" | {w[~np.isfinite(ang)].sum():.0f} |")
    for label, tr, w in (("dev GT", gt_tr, gt_w), ("unlabelled", sc[:, :4], sc[:, 4])):
        tangent = (tr[:, 3] == 1) & (tr[:, 1] < 5)
        print(f"\n{label}: tangent plane-to-curved junctions (one side flat, one curved, under 5 degrees at the "
              f"curve): {w[tangent].sum():.0f} l")

    sets = [("dev GT", per_curve)] + ([("synthetic GT (B-Rep dihedral > the build's sharp_angle)", syn_curves)]
                                      if syn_curves else [])
    print("\nPer GT curve: the share of curves and of GT length whose p90 dihedral at the curve (a robust "
          "maximum: the B-Rep rule tests the maximum) is below a threshold")
    print("| threshold | " + " | ".join(f"{name}: curves | length | circles + arcs" for name, _ in sets) + " |")
    print("|" + " --- |" * (1 + 3 * len(sets)))
    for b in (5, 10, 15, 20, 25, 30):
        cells = []
        for _, curves in sets:
            pc = [(n, ln, p90) for n, ln, p90 in curves if np.isfinite(p90)]
            total = sum(ln for _, ln, _ in pc) or 1.0
            sel = [(n, ln) for n, ln, p90 in pc if p90 < b]
            cells += [f"{len(sel)} of {len(pc)} ({100 * len(sel) / max(len(pc), 1):.1f}%)",
                      f"{100 * sum(ln for _, ln in sel) / total:.1f}%",
                      f"{sum(1 for n, _ in sel if n in ('circle', 'arc'))}"]
        print(f"| p90 < {b} deg | " + " | ".join(cells) + " |")

    print(f"\nGT circles and arcs: fitted radius in l ({len(circles)} curves). Hole rim: the planar face lies "
          f"outside the circle. Recovered: the length share within 2 l of the model's PWL (curves).")
    print("| set | count | radius p10 / p25 / p50 | r < 0.5 l | r < 1 l | r < 2 l "
          "| recovered, r < 1 l | 1-2 l | >= 2 l |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    sets = (("circles", lambda c: c[0] == "circle"),
            ("circles: hole rims", lambda c: c[0] == "circle" and c[2] == "outside"),
            ("circles: face inside (boss, hole bottom)", lambda c: c[0] == "circle" and c[2] == "inside"),
            ("arcs", lambda c: c[0] == "arc"),
            ("arcs: face outside (concave)", lambda c: c[0] == "arc" and c[2] == "outside"))
    for label, sel in sets:
        rows = [c for c in circles if sel(c)]
        if not rows:
            continue
        r = np.array([c[1] for c in rows])
        rec = np.array([c[3] for c in rows], dtype=float)
        lens = np.array([c[4] for c in rows])

        def recall(mask):
            m = mask & np.isfinite(rec)
            return f"{100 * np.average(rec[m], weights=lens[m]):.0f}% ({m.sum()})" if m.any() else "-"

        q = np.percentile(r, (10, 25, 50))
        print(f"| {label} | {len(rows)} | {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} | {(r < 0.5).sum()} | {(r < 1).sum()} "
              f"| {(r < 2).sum()} | {recall(r < 1)} | {recall((r >= 1) & (r < 2))} | {recall(r >= 2)} |")
    print(f"\n({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
