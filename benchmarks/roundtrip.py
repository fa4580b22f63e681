"""GT round trip on the ABC dev set: encode -> to_pwl -> score against the curves (protocol of
the dev set's README), and the median encode / to_pwl time per shape.

    python benchmarks/roundtrip.py [--data DIR] [--resolutions 32 64 128] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import nervecore
from nervecore.metrics import curve_distances, resample_curves

DEFAULT_DATA = Path(os.environ.get("NERVECORE_SHARED", Path(__file__).resolve().parents[1] / ".." / "shared")) / "data" / "abc-dev"


def load_dev(data: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    files = sorted(Path(data).glob("*.npz"))
    if not files:
        sys.exit(f"no .npz shapes in {data}")
    out = []
    for f in files:
        with np.load(f) as d:
            out.append((f.stem, d["points"].astype(np.float64), d["curves"].astype(np.float64)))
    return out


def median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median over ``repeats`` calls; ``clock=time.process_time`` gives CPU time, which other
    processes on a shared machine disturb less than wall time."""
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 64, 128])
    ap.add_argument("--repeats", type=int, default=7, help="timing repeats per shape (median taken)")
    args = ap.parse_args(argv)
    shapes = load_dev(args.data)
    print(f"{len(shapes)} shapes from {args.data}")
    print("times: median per shape of the median of --repeats calls; wall clock (CPU time)")
    print(f"{'res':>5} {'CD':>10} {'HD':>8} {'HD max':>8} {'cubes':>7} {'encode ms':>16} {'to_pwl ms':>16} {'fails':>6}")
    for r in args.resolutions:
        cds, hds, cubes, t_enc, t_pwl, c_enc, c_pwl, fails = [], [], [], [], [], [], [], 0
        for name, points, curves in shapes:
            norm = nervecore.normalization_for(points)
            curves_g = [norm.to_grid(c) for c in curves]
            try:
                grid = nervecore.encode(curves_g, r)
                pwl = nervecore.to_pwl(grid)
            except Exception as exc:  # a benchmark reports failures instead of stopping
                print(f"  {name}: FAILED {exc!r}")
                fails += 1
                continue
            t_enc.append(median_time(lambda: nervecore.encode(curves_g, r), args.repeats))
            t_pwl.append(median_time(lambda: nervecore.to_pwl(grid), args.repeats))
            c_enc.append(median_time(lambda: nervecore.encode(curves_g, r), args.repeats, time.process_time))
            c_pwl.append(median_time(lambda: nervecore.to_pwl(grid), args.repeats, time.process_time))
            pred = norm.to_input(pwl.sample(0.01 * norm.scale))  # 0.01 in the data frame
            gt = resample_curves(curves, 0.01)
            cd, hd = curve_distances(pred, gt)
            cds.append(cd)
            hds.append(hd)
            cubes.append(grid.num_occupied)
        print(
            f"{r:>5} {np.mean(cds):>10.6f} {np.mean(hds):>8.4f} {np.max(hds):>8.4f} {np.mean(cubes):>7.0f} "
            f"{1e3 * np.median(t_enc):>7.2f} ({1e3 * np.median(c_enc):>6.2f}) "
            f"{1e3 * np.median(t_pwl):>7.3f} ({1e3 * np.median(c_pwl):>6.3f}) {fails:>6}"
        )
    print("paper GT-grid round trip (32^3): CD 0.000136, HD 0.0243")
    return 0


if __name__ == "__main__":
    sys.exit(main())
