"""Do the point cloud's classical crease indicators tell the network's spurious curves from true ones?

The generalisation issue asks whether cheap geometric input channels (local covariance
eigenvalue ratios at radii l/2 and l) would carry what the network lacks, and whether a
confidence rule could drop unsure curves. This measures both from the points alone, on the
curves the packaged model (or ``--weights``) fits to held-out shapes (32768 points, the same
per-shape seeds as ``benchmarks/synthetic_split.py``):

* every fitted curve is sampled every l/2. Its class comes from its mean distance to the GT
  curves: *on* (< 0.5 l), *near* (0.5-2 l: parallel copies and misplaced pieces) or *far*
  (>= 2 l: spurious);
* indicators at each sample, snapped to the nearest cloud point, on the cloud the network sees
  (after the input policy's l/4 thinning): the surface variation l0 / (l0 + l1 + l2) of the
  covariance of the points within l/2 and within l (0 on a plane, about 0.06-0.09 on a
  90-degree crease at l/2); and, unless ``--no-dihedral``, the mean-normal dihedral of
  ``benchmarks/label_rule.py`` (PCA normals, the two sides 0.5-1.5 l from the curve);
* then the rule "drop a fitted curve whose median variation within l/2 is below T", scored at
  each ``--thresholds`` T with the dev protocol (parametric CD / HD, curve instances at CD <
  0.005): what such a rule would buy.

    python benchmarks/crease_indicators.py --data data/val330 [--weights W] [--limit N]
        [--thresholds 0.002 0.004 0.008] [--dev] [--no-dihedral]

``--dev`` also runs the rule on the ABC dev set (looked at, never tuned on). Prints Markdown
tables; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import nervecore  # noqa: E402
from nervecore.data import load_sample  # noqa: E402
from nervecore.evaluation import SPACING, curve_samples, perturb  # noqa: E402
from nervecore.grid import normalization_for  # noqa: E402
from nervecore.network import variation  # noqa: E402
from nervecore.input_policy import voxel_representatives  # noqa: E402
from nervecore.metrics import MATCH_CD, curve_distances, match_curves, resample  # noqa: E402

POINTS = 32768
CLASSES = (("on GT (< 0.5 l)", 0.0, 0.5), ("near (0.5-2 l)", 0.5, 2.0), ("far (>= 2 l, spurious)", 2.0, np.inf))
QUANTILES = (10, 25, 50, 75, 90)


def surface_variation(cloud: np.ndarray, tree: cKDTree, at: np.ndarray, radius: float) -> np.ndarray:
    """(m,) surface variation of the cloud points within ``radius`` of each of ``at`` (m, 3)
    (:func:`nervecore.network.variation.surface_variation`); NaN with fewer than 6 points."""
    v, counts = variation.surface_variation(cloud, radius, at=at, tree=tree)
    return np.where(counts >= 6, v, np.nan)


def measure(shape, index: int, model, l: float, dihedral: bool) -> dict:
    """Per fitted curve of one shape: class distance, indicators; and the shape's curves and GT."""
    pts = perturb(shape.points, model.resolution, 0.0, POINTS, index)
    result = nervecore.extract(pts, model=model)
    norm = normalization_for(pts, extent=model.config.extent)
    cloud = norm.to_grid(pts)
    cloud = cloud[voxel_representatives(cloud, model.config.input_voxel * l)] if model.config.input_voxel else cloud
    tree = cKDTree(cloud)
    gt_grid = cKDTree(np.concatenate([resample(norm.to_grid(c), l / 4) for c in shape.curves]))
    curves = []
    samples = [resample(norm.to_grid(c.sample(max(2, int(np.ceil(c.length / 0.002)) + 1))), l / 2) for c in result.curves]
    surf = None
    if dihedral and samples:
        import label_rule

        surf = label_rule.Surface(cloud, np.concatenate(samples), 16, 1.5 * l)  # excludes points near predicted curves
    for s in samples:
        snapped = cloud[tree.query(s)[1]]
        row = {"dist": float(gt_grid.query(s)[0].mean() / l),
               "v_half": float(np.nanmedian(surface_variation(cloud, tree, snapped, 0.5 * l))) if len(s) else np.nan,
               "v_one": float(np.nanmedian(surface_variation(cloud, tree, snapped, l))) if len(s) else np.nan,
               "dihedral": np.nan}
        if surf is not None and len(s) >= 3:
            import label_rule

            p, t = label_rule.samples_with_tangents(s, l)
            reads = [surf.dihedral(surf.snap(a), b)[0] for a, b in zip(p, t)]
            if reads and np.isfinite(reads).any():
                row["dihedral"] = float(np.nanmedian(reads))
        curves.append(row)
    return {"curves": curves, "fitted": result.curves, "gt": shape.curves}


def drop_rule(rec: dict, threshold: float):
    """(param CD, HD, P, R, F1, dropped) with the curves whose l/2 variation is below ``threshold`` dropped."""
    keep = [c for c, row in zip(rec["fitted"], rec["curves"]) if not row["v_half"] < threshold]
    gt_each = [resample(c, SPACING) for c in rec["gt"]]
    each = curve_samples(keep)
    if not each:
        return (np.nan, np.nan, 0.0, 0.0, 0.0, len(rec["fitted"]))
    cd, hd = curve_distances(np.concatenate(each), np.concatenate(gt_each))
    m = match_curves(each, gt_each, MATCH_CD)
    return (cd, hd, m.precision, m.recall, m.f1, len(rec["fitted"]) - len(keep))


def quantile_table(rows: list) -> str:
    lines = ["| class | curves | indicator | measured | " + " | ".join(f"p{q}" for q in QUANTILES) + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in QUANTILES) + " |"]
    for name, lo, hi in CLASSES:
        group = [r for r in rows if lo <= r["dist"] < hi]
        for key, label, fmt in (("v_half", "variation, l/2", "{:.4f}"), ("v_one", "variation, l", "{:.4f}"),
                                ("dihedral", "dihedral (deg)", "{:.1f}")):
            v = np.array([r[key] for r in group], float)
            ok = np.isfinite(v)
            if not ok.any():
                continue
            qs = " | ".join(fmt.format(x) for x in np.percentile(v[ok], QUANTILES))
            lines.append(f"| {name} | {len(group)} | {label} | {ok.mean():.0%} | {qs} |")
    return "\n".join(lines)


def rule_table(recs: list, thresholds) -> str:
    lines = ["| rule | curves dropped | param CD mean / median | param HD | curve P / R / F1 | parts > 0.01 | worst |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for t in (0.0, *thresholds):
        a = np.array([drop_rule(r, t) for r in recs], float)
        label = "none" if t == 0 else f"drop v(l/2) < {t:g}"
        lines.append(f"| {label} | {int(a[:, 5].sum())} of {sum(len(r['fitted']) for r in recs)} | "
                     f"{np.nanmean(a[:, 0]):.5f} / {np.nanmedian(a[:, 0]):.5f} | {np.nanmean(a[:, 1]):.4f} | "
                     f"{a[:, 2].mean():.3f} / {a[:, 3].mean():.3f} / {a[:, 4].mean():.3f} | "
                     f"{int((a[:, 0] > 0.01).sum())} | {np.nanmax(a[:, 0]):.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder of built held-out shapes")
    ap.add_argument("--weights", type=Path, help="weights file (default: the packaged model)")
    ap.add_argument("--limit", type=int, help="only the first N shapes (sorted by name)")
    ap.add_argument("--thresholds", type=float, nargs="*", default=[0.002, 0.004, 0.008])
    ap.add_argument("--dev", action="store_true", help="also score the rule on the ABC dev set")
    ap.add_argument("--no-dihedral", action="store_true", help="skip the (slower) dihedral reading")
    args = ap.parse_args(argv)
    files = sorted(args.data.glob("*.npz"))[: args.limit]
    if not files:
        sys.exit(f"crease_indicators: no .npz shapes in {args.data}")
    model = nervecore.load_model("torch", args.weights) if args.weights else nervecore.load_model("torch")
    l = 2.0 / model.resolution
    t0 = time.perf_counter()
    recs = []
    for i, f in enumerate(files):
        recs.append(measure(load_sample(f), i, model, l, not args.no_dihedral))
        if (i + 1) % 50 == 0:
            print(f"  {i + 1} / {len(files)} shapes, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    rows = [c for r in recs for c in r["curves"]]
    print(f"{len(files)} shapes from {args.data}, {len(rows)} fitted curves at {POINTS} points "
          f"({args.weights or 'packaged model'}); distances and radii in cube edges l\n")
    print(quantile_table(rows) + "\n")
    print(rule_table(recs, args.thresholds))
    if args.dev:
        from synthetic_split import DEFAULT_DEV

        dev_files = sorted(DEFAULT_DEV.glob("*.npz"))
        if dev_files:
            dev = [measure(load_sample(f), i, model, l, False) for i, f in enumerate(dev_files)]
            print(f"\nABC dev set ({len(dev)} parts):\n")
            print(rule_table(dev, args.thresholds))
        else:
            print(f"\n(no dev set at {DEFAULT_DEV})")
    print(f"\n({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
