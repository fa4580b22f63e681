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
* then drop rules (``--rules``, see :func:`parse_rule`: thresholds on that variation, on its
  ratio to the variation within l, on the network's mean occupancy probability along the
  curve), each scored with the dev protocol (parametric CD / HD, curve instances at CD <
  0.005): what such a rule would buy.

    python benchmarks/crease_indicators.py --data data/val330 [--weights W] [--limit N]
        [--rules v0.008 r0.2 "r0.2&p0.7"] [--dev] [--no-dihedral] [--dump F | --load F]

``--dev`` also runs the rules on the ABC dev set (looked at, never tuned on). Prints Markdown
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
from nervecore.grid import cube_index, normalization_for  # noqa: E402
from nervecore.fitting import crease_readings  # noqa: E402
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


def measure(shape, index: int, model, l: float, dihedral: bool, points: int = POINTS, noise: float = 0.0) -> dict:
    """Per fitted curve of one shape: class distance, indicators; and the shape's curves and GT
    (the cloud resampled to ``points`` with ``noise`` cube edges, seeded per shape)."""
    pts = perturb(shape.points, model.resolution, noise, points, index)
    result = nervecore.extract(pts, model=model, check_options={"enabled": False})  # the rules act on every curve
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
    occ = np.asarray(result.grid.occupancy_prob, dtype=np.float64)
    # the pipeline's own readings (nervecore.fitting.cloud_check), for every curve
    readings = crease_readings([c.transformed(norm.to_grid, norm.scale) for c in result.curves], cloud,
                               model.resolution, flat=np.inf)
    for s, c, (here, near, concentration) in zip(samples, result.curves, readings):
        snapped = cloud[tree.query(s)[1]]
        cubes = cube_index(s, model.resolution)
        row = {"dist": float(gt_grid.query(s)[0].mean() / l),
               "conf": float(occ[cubes[:, 0], cubes[:, 1], cubes[:, 2]].mean()) if len(s) else np.nan,
               "here": here, "near": near, "concentration": concentration,
               "length": float(c.length * norm.scale / l),
               "radius": float(c.params["radius"] * norm.scale / l) if c.kind in ("circle", "arc") else np.inf,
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


def parse_rule(text: str):
    """A drop rule: terms joined by ``|`` (any), each conditions joined by ``&`` (all), each
    ``vT`` (median variation within l/2 below T), ``rA`` (that variation below A times the one
    within l: a blend reads flat at l/2 but creased at l, a true crease the same at both) or
    ``pP`` (mean occupancy probability along the curve below P), ``hH``, ``nN`` and ``cC`` (the
    pipeline's three readings, :func:`nervecore.fitting.crease_readings`: the variation where the
    curve lies, the largest within 2 l, and its concentration, below H, N and C) or ``gG`` (the
    curve at least G l long) and ``bB`` (a circle's or an arc's radius at least B l; other kinds
    always); ``h0.016&n0.0067|g3&b2&h0.03&n0.08&c0.8`` is the pipeline's default check. Unknown readings (NaN) never drop. ``"v0.008"`` = the old rule."""
    keys = {"v": "v_half", "r": "ratio", "p": "conf", "n": "near", "h": "here", "c": "concentration", "g": "length", "b": "radius"}
    terms = []
    for term in text.split("|"):
        conds = []
        for cond in term.split("&"):
            cond = cond.strip()
            if not cond or cond[0] not in keys:
                raise SystemExit(f"crease_indicators: bad rule {text!r} (terms like v0.008, r0.2&p0.7)")
            conds.append((keys[cond[0]], float(cond[1:])))
        terms.append(conds)
    return terms


def _drops(row: dict, rule) -> bool:
    vals = {"v_half": row["v_half"], "conf": row["conf"], "near": row.get("near", np.nan),
            "here": row.get("here", np.nan), "concentration": row.get("concentration", np.nan),
            "length": -row.get("length", np.nan),  # "at least G long": -length < -G
            "radius": -row.get("radius", np.inf),
            "ratio": row["v_half"] / row["v_one"] if row["v_one"] > 0 else np.inf}
    return any(all(vals[k] < (-t if k in ("length", "radius") else t) for k, t in conds) for conds in rule)


def drop_rule(rec: dict, rule):
    """(param CD, HD, P, R, F1, dropped) with the curves the :func:`parse_rule` ``rule`` drops."""
    keep = [c for c, row in zip(rec["fitted"], rec["curves"]) if not _drops(row, rule)]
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
                                ("conf", "occupancy probability", "{:.3f}"),
                                ("here", "check: variation where it lies", "{:.4f}"),
                                ("near", "check: largest variation within 2 l", "{:.4f}"),
                                ("dihedral", "dihedral (deg)", "{:.1f}")):
            v = np.array([r[key] for r in group], float)
            ok = np.isfinite(v)
            if not ok.any():
                continue
            qs = " | ".join(fmt.format(x) for x in np.percentile(v[ok], QUANTILES))
            lines.append(f"| {name} | {len(group)} | {label} | {ok.mean():.0%} | {qs} |")
    return "\n".join(lines)


def rule_table(recs: list, rules) -> str:
    lines = ["| rule | curves dropped | param CD mean / median | param HD | curve P / R / F1 | parts > 0.01 | worst |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for text in ["none", *rules]:
        a = np.array([drop_rule(r, [] if text == "none" else parse_rule(text)) for r in recs], float)
        lines.append(f"| {text} | {int(a[:, 5].sum())} of {sum(len(r['fitted']) for r in recs)} | "
                     f"{np.nanmean(a[:, 0]):.5f} / {np.nanmedian(a[:, 0]):.5f} | {np.nanmean(a[:, 1]):.4f} | "
                     f"{a[:, 2].mean():.3f} / {a[:, 3].mean():.3f} / {a[:, 4].mean():.3f} | "
                     f"{int((a[:, 0] > 0.01).sum())} | {np.nanmax(a[:, 0]):.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder of built held-out shapes")
    ap.add_argument("--weights", type=Path, help="weights file (default: the packaged model)")
    ap.add_argument("--limit", type=int, help="only the first N shapes (sorted by name)")
    ap.add_argument("--points", type=int, default=POINTS, help=f"resample every cloud to this many points (default {POINTS})")
    ap.add_argument("--noise", type=float, default=0.0, help="Gaussian noise in cube edges (default 0)")
    ap.add_argument("--rules", nargs="*", default=["v0.002", "v0.004", "v0.008"], metavar="RULE",
                    help="drop rules to score (see parse_rule): v0.008 = median variation within l/2 below "
                         "0.008; r0.2 = below 0.2 x the one within l; p0.7 = mean occupancy probability below "
                         "0.7; & = and, | = or")
    ap.add_argument("--dev", action="store_true", help="also score the rule on the ABC dev set")
    ap.add_argument("--no-dihedral", action="store_true", help="skip the (slower) dihedral reading")
    ap.add_argument("--dump", type=Path, help="also pickle the per-curve records here")
    ap.add_argument("--load", type=Path, help="score the rules on records pickled by --dump instead of measuring")
    args = ap.parse_args(argv)
    for text in args.rules:
        parse_rule(text)  # a bad rule fails before the long measurement
    t0 = time.perf_counter()
    if args.load:
        import pickle

        with open(args.load, "rb") as fh:
            saved = pickle.load(fh)
        recs, dev, head = saved["split"], saved["dev"], saved["head"]
    else:
        recs, dev, head = _measure_all(args)
        if args.dump:
            import pickle

            with open(args.dump, "wb") as fh:
                pickle.dump({"split": recs, "dev": dev, "head": head}, fh)
    rows = [c for r in recs for c in r["curves"]]
    print(head + "\n")
    print(quantile_table(rows) + "\n")
    print(rule_table(recs, args.rules))
    if dev is not None:
        print(f"\nABC dev set ({len(dev)} parts):\n")
        print(rule_table(dev, args.rules))
    elif args.dev:
        print("\n(no dev set found)")
    print(f"\n({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


def _measure_all(args):
    """(split records, dev records or None, the table heading) of ``args``."""
    files = sorted(args.data.glob("*.npz"))[: args.limit]
    if not files:
        sys.exit(f"crease_indicators: no .npz shapes in {args.data}")
    model = nervecore.load_model("torch", args.weights) if args.weights else nervecore.load_model("torch")
    l = 2.0 / model.resolution
    t0 = time.perf_counter()
    recs = []
    for i, f in enumerate(files):
        recs.append(measure(load_sample(f), i, model, l, not args.no_dihedral, args.points, args.noise))
        if (i + 1) % 50 == 0:
            print(f"  {i + 1} / {len(files)} shapes, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    head = (f"{len(files)} shapes from {args.data}, {sum(len(r['curves']) for r in recs)} fitted curves at {args.points} "
            f"points, noise {args.noise:g} l ({args.weights or 'packaged model'}); distances and radii in cube edges l")
    dev = None
    if args.dev:
        from synthetic_split import DEFAULT_DEV

        dev_files = sorted(DEFAULT_DEV.glob("*.npz"))
        if dev_files:
            dev = [measure(load_sample(f), i, model, l, False, args.points, args.noise) for i, f in enumerate(dev_files)]
    return recs, dev, head


if __name__ == "__main__":
    raise SystemExit(main())
