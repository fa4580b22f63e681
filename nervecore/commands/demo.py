"""``nervecore demo``: encode the built-in example part, decode it, print the round-trip error.

Runs offline on the embedded sample (no files needed); a quick check that the install works.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="round-trip the built-in example part through a NerVE grid",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  nervecore demo --resolution 64",
    )
    p.add_argument("--resolution", "-r", type=int, nargs="+", default=[32, 64], help="grid resolution(s) (default: 32 64)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import nervecore
    from nervecore.metrics import curve_distances, resample_curves
    from nervecore.samples import plate_with_hole

    part = plate_with_hole()
    norm = nervecore.normalization_for(part.points)
    curves = [norm.to_grid(c) for c in part.curves]
    gt = resample_curves(part.curves, 0.01)
    print(f"example part: plate with a hole, {len(part.points)} points, {len(part.curves)} curves")
    print(f"{'res':>5} {'cubes':>6} {'PWL edges':>9} {'components':>10} {'CD':>10} {'HD':>8} {'encode ms':>9}")
    for r in args.resolution:
        if r < 2:
            raise ValueError(f"resolution must be >= 2, got {r}")
        t0 = time.perf_counter()
        grid = nervecore.encode(curves, r)
        ms = 1e3 * (time.perf_counter() - t0)
        pwl = nervecore.to_pwl(grid)
        cd, hd = curve_distances(norm.to_input(pwl.sample(0.01 * norm.scale)), gt)
        print(f"{r:>5} {grid.num_occupied:>6} {pwl.num_edges:>9} {pwl.num_components:>10} {cd:>10.2e} {hd:>8.4f} {ms:>9.2f}")
    return 0
