"""Post-processing on the ABC dev set: refine + extract_curves on clean and corrupted GT grids.

Ground-truth grids at 64^3 (``nervecore.encode``), decoded with ``to_pwl``, then either the
plain path search (no refinement, one curve per path: the baseline) or ``refine`` +
``extract_curves``. Corrupted grids fail the way learned grids do
(``nervecore.grid.corruption.corrupt``: seeded, always valid): drop 3% of the occupied cubes;
add one-cube spurs into empty face neighbours at 2% of the occupied cubes; flip 2% of the
face flags between occupied neighbours; jitter every point by an isotropic Gaussian of RMS
length 0.15 l, clipped into its cube.

Scores use the dev set's protocol (outputs mapped back to its frame, everything resampled every
0.01): PWL and parametric CD / HD, and the curve-instance F1 (``nervecore.metrics.match_curves``:
predicted curves matched one-to-one to GT curves, a match needing the CD of their samples below
0.002, here stricter than the library's default 0.005).

    python benchmarks/postprocess.py [--data DIR] [--resolution 64] [--seeds 1] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import List

import numpy as np

import nervecore
from nervecore.curves import Curve
from nervecore.fitting import extract_curves, fit_path
from nervecore.grid import PWL, to_pwl
from nervecore.grid.corruption import corrupt
from nervecore.metrics import curve_distances, match_curves, resample, resample_curves
from nervecore.refine import refine

DEFAULT_DATA = (
    Path(os.environ.get("NERVECORE_SHARED", Path(__file__).resolve().parents[1] / ".." / "shared"))
    / "data"
    / "abc-dev"
)
MATCH_CD = 0.002  # the curve-instance match threshold
SPACING = 0.01  # the protocol's resampling step


# ---------------------------------------------------------------------- scoring
def curve_samples(curves: List[Curve]) -> List[np.ndarray]:
    """Each curve densely sampled (<= 0.005 apart) then resampled every 0.01 (the protocol)."""
    return [resample(c.sample_spacing(0.005), SPACING) for c in curves]


def instance_f1(pred: List[np.ndarray], gt: List[np.ndarray]) -> tuple[float, float, float]:
    """Precision, recall, F1 of the one-to-one matching with CD < MATCH_CD."""
    m = match_curves(pred, gt, MATCH_CD)
    return m.precision, m.recall, m.f1


def baseline(pwl: PWL, r: int) -> List[Curve]:
    """The plain path search: every path of the raw graph fitted as one curve."""
    deg = pwl.degrees()
    out: List[Curve] = []
    for path in pwl.paths():
        closed = len(path) > 2 and path[0] == path[-1] and deg[path[0]] == 2
        out.extend(fit_path(pwl.vertices[path], closed, r, split=False))
    return out


def run(shapes, r: int, seeds: List[int], repeats: int):
    rows = {}
    for setting in ("clean", "corrupted"):
        for method in ("baseline", "refined"):
            rows[(setting, method)] = {"pwl_cd": [], "pwl_hd": [], "cd": [], "hd": [], "p": [], "r": [], "f1": [],
                                       "ms": [], "cpu": [], "cpu_refine": [], "fail": 0}
    for si, (name, points, curves) in enumerate(shapes):
        norm = nervecore.normalization_for(points)
        gt_grid = nervecore.encode([norm.to_grid(c) for c in curves], resolution=r)
        gt_pts = resample_curves(curves, SPACING)
        gt_each = [resample(c, SPACING) for c in curves]
        grids = [("clean", gt_grid)] + [("corrupted", corrupt(gt_grid, 1000 * s + si)) for s in seeds]
        for setting, grid in grids:
            raw = to_pwl(grid)
            for method in ("baseline", "refined"):
                # (graph step, curve step): the plain search has no graph step
                first = (lambda: raw) if method == "baseline" else (lambda: refine(raw, r))  # noqa: E731
                second = (lambda g: baseline(g, r)) if method == "baseline" else (lambda g: extract_curves(g, r))  # noqa: E731
                times, cpu, cpu1 = [], [], []
                for _ in range(repeats):
                    t0, c0 = time.perf_counter(), time.process_time()
                    g = first()
                    c1 = time.process_time()
                    cs = second(g)
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                    cpu1.append(c1 - c0)
                row = rows[(setting, method)]
                row["ms"].append(1e3 * float(np.median(times)))
                row["cpu"].append(1e3 * float(np.median(cpu)))
                row["cpu_refine"].append(1e3 * float(np.median(cpu1)))
                g_in = PWL(norm.to_input(g.vertices), g.edges)
                cs_in = [c.transformed(norm.to_input, 1.0 / norm.scale) for c in cs]
                if g_in.num_edges == 0 or not cs_in:
                    row["fail"] += 1
                    continue
                row["pwl_cd"].append(curve_distances(g_in.sample(SPACING), gt_pts)[0])
                row["pwl_hd"].append(curve_distances(g_in.sample(SPACING), gt_pts)[1])
                each = curve_samples(cs_in)
                cd, hd = curve_distances(np.concatenate(each), gt_pts)
                row["cd"].append(cd)
                row["hd"].append(hd)
                p, rc, f1 = instance_f1(each, gt_each)
                row["p"].append(p); row["r"].append(rc); row["f1"].append(f1)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=1, help="corruptions per shape (seeds 0..N-1)")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats per shape (median taken)")
    ap.add_argument("--per-shape", action="store_true", help="also print F1 per shape")
    args = ap.parse_args(argv)
    files = sorted(Path(args.data).glob("*.npz"))
    if not files:
        sys.exit(f"no .npz shapes in {args.data}")
    shapes = []
    for f in files:
        with np.load(f) as d:
            shapes.append((f.stem, d["points"].astype(np.float64), d["curves"].astype(np.float64)))
    rows = run(shapes, args.resolution, list(range(args.seeds)), args.repeats)
    print(f"{len(shapes)} shapes from {args.data}, resolution {args.resolution}, {args.seeds} corruption seed(s)")
    print("means over shapes; time = median over shapes of the median of --repeats calls (refine + extract,")
    print("or the plain path search for the baseline): wall clock and CPU time in ms, and the CPU time of")
    print("refine alone (each a median of its own, so refine + extract need not add up to the total)")
    hdr = (f"{'grid':>9} {'method':>9} {'PWL CD':>9} {'PWL HD':>7} {'par CD':>9} {'par HD':>7} {'P':>5} {'R':>5} "
           f"{'F1':>5} {'ms':>6} {'cpu ms':>6} {'refine':>6} {'fails':>5}")
    print(hdr)
    for (setting, method), row in rows.items():
        m = lambda k: float(np.mean(row[k])) if row[k] else float("nan")  # noqa: E731
        print(f"{setting:>9} {method:>9} {m('pwl_cd'):9.6f} {m('pwl_hd'):7.4f} {m('cd'):9.6f} {m('hd'):7.4f} "
              f"{m('p'):5.3f} {m('r'):5.3f} {m('f1'):5.3f} {float(np.median(row['ms'])):6.2f} "
              f"{float(np.median(row['cpu'])):6.2f} {float(np.median(row['cpu_refine'])):6.2f} {row['fail']:5d}")
    if args.per_shape:
        for (setting, method), row in rows.items():
            print(f"{setting:>9} {method:>9} F1 ", " ".join(f"{v:.2f}" for v in row["f1"]))
            print(f"{setting:>9} {method:>9} CD ", " ".join(f"{v:.5f}" for v in row["cd"]))
            print(f"{setting:>9} {method:>9} HD ", " ".join(f"{v:.4f}" for v in row["hd"]))
            print(f"{setting:>9} {method:>9} PWL HD ", " ".join(f"{v:.4f}" for v in row["pwl_hd"]))
            print(f"{setting:>9} {method:>9} cpu ms ", " ".join(f"{v:.2f}" for v in row["cpu"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
