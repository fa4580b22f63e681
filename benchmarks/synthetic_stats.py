"""Compare synthetic parts with the ABC dev set, and time their generation.

Builds (or resumes) ``--count`` synthetic parts with the dataset builder, or reads an already
built dataset (``--data DIR``: its manifest, else every .npz; ``--limit N`` of them), then
prints Markdown tables: curves per shape, kind mix, curve length distribution, points per
shape, thin-part share, and generation time per shape; then per family (``meta["family"]``)
against the dev set: count, curves per shape, kind mix, thin parts, B-spline shapes and
length, and the hard negatives (seam or tangent edges rejected by the label rule, curved
faces; ``meta["rejected_edges"]`` / ``meta["faces"]``, "n/a" for builds older than them). Both
sets are measured in one frame (bounding-box centre at the origin, largest |coordinate| 0.95
over points and curves).

    python benchmarks/synthetic_stats.py --count 200 --workers 1 [--out /tmp/synth200]
    python benchmarks/synthetic_stats.py --data data/synth --limit 200

The dev set is only looked at (statistics), never trained on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nervecore.data import Normalize, build, load_sample  # noqa: E402
from nervecore.data.shape import CURVE_KINDS  # noqa: E402


def _shared() -> Path:
    env = os.environ.get("NERVECORE_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1] / ".." / "shared"


def stats(shapes) -> dict:
    """Per-set statistics in the common frame."""
    norm = Normalize(0.95)
    curves, points, lengths, thin = [], [], [], 0
    kinds: Counter = Counter()
    for s in shapes:
        s = norm(s)
        curves.append(s.num_curves)
        points.append(s.num_points)
        kinds.update(s.kinds)
        lengths.extend(s.curve_lengths().tolist())
        ext = s.points.max(0) - s.points.min(0)
        thin += bool(ext.min() < 0.2 * ext.max())
    total = max(sum(kinds.values()), 1)
    return {
        "n": len(curves),
        "curves": np.array(curves),
        "points": np.array(points),
        "kinds": {k: kinds.get(k, 0) / total for k in CURVE_KINDS},
        "lengths": np.array(lengths),
        "thin": thin / max(len(curves), 1),
    }


def _q(a: np.ndarray, qs=(0.05, 0.25, 0.5, 0.75, 0.95)) -> str:
    return " / ".join(f"{v:.3f}" for v in np.quantile(a, qs))


def table(syn: dict, dev: dict | None, times: np.ndarray, build_times: np.ndarray, families: Counter) -> str:
    cols = [f"synthetic ({syn['n']})"] + ([f"ABC dev set ({dev['n']})"] if dev else [])
    rows = []

    def row(name, f, fmt=str):
        rows.append([name] + [fmt(f(s)) for s in ([syn, dev] if dev else [syn])])

    row("curves per shape: mean / median", lambda s: f"{s['curves'].mean():.1f} / {np.median(s['curves']):.0f}")
    row("curves per shape: min / max", lambda s: f"{s['curves'].min()} / {s['curves'].max()}")
    for k in CURVE_KINDS:
        row(f"kind mix: {k}", lambda s, k=k: f"{100 * s['kinds'][k]:.1f}%")
    row("curve length p5 / p25 / p50 / p75 / p95", lambda s: _q(s["lengths"]))
    row("curve length mean", lambda s: f"{s['lengths'].mean():.3f}")
    row("total curve length per shape (mean)", lambda s: f"{s['lengths'].sum() / s['n']:.1f}")
    row("points per shape", lambda s: f"{int(np.median(s['points']))}")
    row("thin parts (min side < 0.2 max side)", lambda s: f"{100 * s['thin']:.0f}%")
    out = ["| statistic | " + " | ".join(cols) + " |", "|" + " --- |" * (len(cols) + 1)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    pad = [""] * (len(cols) - 1)
    if len(times):
        out.append("| generation s/shape: median / mean | " + " | ".join(
            [f"{np.median(times):.3f} / {times.mean():.3f}"] + pad) + " |")
        out.append("| generation s/shape: p95 / max | " + " | ".join(
            [f"{np.quantile(times, 0.95):.3f} / {times.max():.3f}"] + pad) + " |")
    if len(build_times):
        out.append("| build s/shape incl. write (median) | " + " | ".join([f"{np.median(build_times):.3f}"] + pad) + " |")
    fam = ", ".join(f"{k} {v}" for k, v in families.most_common())
    out.append("| families drawn | " + " | ".join([fam] + pad) + " |")
    return "\n".join(out)


CURVED_FACES = ("cylinder", "cone", "sphere", "torus", "bspline", "revolution", "extrusion", "other")


def _thin(shape) -> bool:
    ext = shape.points.max(0) - shape.points.min(0)
    return bool(ext.min() < 0.2 * ext.max())


def _kind_lengths(shape) -> Counter:
    out: Counter = Counter()
    for k, ln in zip(shape.kinds, shape.curve_lengths()):
        out[k] += float(ln)
    return out


def group_stats(shapes) -> dict:
    """Per-group statistics (family or the dev set); hard negatives only over shapes that record them."""
    kinds: Counter = Counter()
    lengths: Counter = Counter()
    curves, thin, with_bspline = [], 0, 0
    recorded, with_neg, neg_edges, curved = 0, 0, [], []
    for s in shapes:
        curves.append(s.num_curves)
        kinds.update(s.kinds)
        lengths.update(_kind_lengths(s))
        thin += _thin(s)
        with_bspline += "bspline" in s.kinds
        rej, faces = s.meta.get("rejected_edges"), s.meta.get("faces")
        if isinstance(rej, dict) and isinstance(faces, dict):
            recorded += 1
            edges = int(rej.get("seam", 0)) + int(rej.get("tangent", 0))
            nc = sum(int(faces.get(k, 0)) for k in CURVED_FACES)
            with_neg += bool(edges or nc)
            neg_edges.append(edges)
            curved.append(nc)
    n = max(len(curves), 1)
    total_kinds = max(sum(kinds.values()), 1)
    total_len = sum(lengths.values()) or 1.0
    return {
        "n": len(curves),
        "curves": float(np.mean(curves)) if curves else float("nan"),
        "kinds": {k: kinds.get(k, 0) / total_kinds for k in CURVE_KINDS},
        "thin": thin / n,
        "bspline_shapes": with_bspline / n,
        "bspline_length": lengths.get("bspline", 0.0) / total_len,
        "recorded": recorded,
        "neg_shapes": with_neg / recorded if recorded else None,
        "neg_edges": float(np.mean(neg_edges)) if recorded else None,
        "curved_faces": float(np.mean(curved)) if recorded else None,
    }


def family_table(groups: dict, dev: dict | None) -> str:
    """One column per family (most shapes first), all synthetic shapes, and the dev set."""
    cols = list(groups.items()) + ([("ABC dev set", dev)] if dev else [])
    out = ["| per family | " + " | ".join(name for name, _ in cols) + " |", "|" + " --- |" * (len(cols) + 1)]

    def row(name, f):
        out.append(f"| {name} | " + " | ".join(f(g) for _, g in cols) + " |")

    def pct(v):
        return f"{100 * v:.0f}%"

    def recorded(f):
        def cell(g):
            if g.get("recorded") is None or not g["recorded"]:
                return "n/a"
            note = "" if g["recorded"] == g["n"] else f" ({g['recorded']} of {g['n']})"
            return f(g) + note
        return cell

    row("shapes", lambda g: str(g["n"]))
    row("curves per shape (mean)", lambda g: f"{g['curves']:.1f}")
    row("kind mix: line / circle / arc / bspline / ellipse %",
        lambda g: " / ".join(f"{100 * g['kinds'][k]:.0f}" for k in CURVE_KINDS))
    row("thin parts (min side < 0.2 max side)", lambda g: pct(g["thin"]))
    row("shapes with B-spline curves", lambda g: pct(g["bspline_shapes"]))
    row("B-spline share of curve length", lambda g: f"{100 * g['bspline_length']:.1f}%")
    row("shapes with hard negatives (seam / tangent edges or curved faces)", recorded(lambda g: pct(g["neg_shapes"])))
    row("hard-negative edges per shape (seam + tangent, mean)", recorded(lambda g: f"{g['neg_edges']:.1f}"))
    row("curved faces per shape (mean)", recorded(lambda g: f"{g['curved_faces']:.1f}"))
    return "\n".join(out)


def _read_built(root: Path, limit: int | None):
    """Shapes and manifest build times of a built dataset (manifest order, else sorted files)."""
    manifest = root / "manifest.json"
    records = []
    if manifest.is_file():
        records = [r for r in json.loads(manifest.read_text()).get("samples", []) if "file" in r]
    if not records:
        records = [{"file": p.name} for p in sorted(root.glob("*.npz"))]
    if limit is not None:
        records = records[:limit]
    shapes = [load_sample(root / r["file"]) for r in records if (root / r["file"]).is_file()]
    return shapes, np.array([r["seconds"] for r in records if "seconds" in r])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--out", default=None, help="build directory (kept, resumable); default a temporary one")
    ap.add_argument("--dev", default=str(_shared() / "data" / "abc-dev"))
    ap.add_argument("--data", default=None, help="read this built dataset instead of generating parts")
    ap.add_argument("--limit", type=int, default=None, help="with --data: only the first N samples")
    args = ap.parse_args(argv)

    tmp = None
    if args.data is not None:
        root = Path(args.data)
        if not root.is_dir():
            print(f"{root}: no such dataset directory", file=sys.stderr)
            return 1
        shapes, build_times = _read_built(root, args.limit)
    else:
        if args.out is None:
            tmp = tempfile.TemporaryDirectory(prefix="nervecore-synth-")
            out = Path(tmp.name)
        else:
            out = Path(args.out)
        build("synthetic", out, count=args.count, seed=args.seed, workers=args.workers, n_points=args.points)
        names = [f"synth_{s:07d}.npz" for s in range(args.seed, args.seed + args.count)]
        shapes = [load_sample(out / n) for n in names if (out / n).is_file()]
        manifest = json.loads((out / "manifest.json").read_text())
        build_times = np.array([r["seconds"] for r in manifest["samples"] if "seconds" in r])
    if not shapes:
        print("no shapes to measure", file=sys.stderr)
        return 1
    times = np.array([s.meta["seconds"] for s in shapes if "seconds" in s.meta])
    families = Counter(s.meta.get("family") for s in shapes)
    retried = sum(1 for s in shapes if s.meta.get("variation", 0) != 0)
    syn = stats(shapes)
    dev_dir = Path(args.dev)
    dev_shapes = [load_sample(p) for p in sorted(dev_dir.glob("*.npz"))] if dev_dir.is_dir() else []
    dev = stats(dev_shapes) if dev_shapes else None
    print(table(syn, dev, times, build_times, families))
    groups = {str(f): group_stats([s for s in shapes if s.meta.get("family") == f])
              for f, _ in families.most_common()}
    groups[f"all ({len(shapes)})"] = group_stats(shapes)
    dev_group = group_stats(dev_shapes) if dev_shapes else None
    if dev_group is not None:
        dev_group["recorded"] = None  # the dev files hold no B-Rep: its hard negatives are unknown
    print()
    print(family_table(groups, dev_group))
    source = f"{len(shapes)} synthetic parts" + (f" read from {args.data}" if args.data else "")
    print(f"\n{source}, {retried} needed a retried variation; "
          f"generation time measured inside the worker (tessellation, GT, sampling), "
          f"the first shape of each process includes OpenCascade's warm-up.")
    if dev is None:
        print(f"(dev set not found at {dev_dir}: synthetic column only)")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
