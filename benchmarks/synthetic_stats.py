"""Compare synthetic parts with the ABC dev set, and time their generation.

Builds (or resumes) ``--count`` synthetic parts with the dataset builder, then prints a
Markdown table: curves per shape, kind mix, curve length distribution, points per shape,
thin-part share, and generation time per shape. Both sets are measured in one frame
(bounding-box centre at the origin, largest |coordinate| 0.95 over points and curves).

    python benchmarks/synthetic_stats.py --count 200 --workers 1 [--out /tmp/synth200]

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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--out", default=None, help="build directory (kept, resumable); default a temporary one")
    ap.add_argument("--dev", default=str(_shared() / "data" / "abc-dev"))
    args = ap.parse_args(argv)

    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="nervecore-synth-")
        out = Path(tmp.name)
    else:
        out = Path(args.out)
    build("synthetic", out, count=args.count, seed=args.seed, workers=args.workers, n_points=args.points)
    names = [f"synth_{s:07d}.npz" for s in range(args.seed, args.seed + args.count)]
    shapes = [load_sample(out / n) for n in names if (out / n).is_file()]
    times = np.array([s.meta["seconds"] for s in shapes if "seconds" in s.meta])
    manifest = json.loads((out / "manifest.json").read_text())
    build_times = np.array([r["seconds"] for r in manifest["samples"] if "seconds" in r])
    families = Counter(s.meta.get("family") for s in shapes)
    retried = sum(1 for s in shapes if s.meta.get("variation", 0) != 0)
    syn = stats(shapes)
    dev_dir = Path(args.dev)
    dev = stats([load_sample(p) for p in sorted(dev_dir.glob("*.npz"))]) if dev_dir.is_dir() else None
    print(table(syn, dev, times, build_times, families))
    print(f"\n{len(shapes)} synthetic parts, {retried} needed a retried variation; "
          f"generation time measured inside the worker (tessellation, GT, sampling), "
          f"the first shape of each process includes OpenCascade's warm-up.")
    if dev is None:
        print(f"(dev set not found at {dev_dir}: synthetic column only)")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
