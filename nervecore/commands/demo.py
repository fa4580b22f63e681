"""``nervecore demo``: the built-in example part through the whole pipeline, offline.

1. ground truth: encode its curves into NerVE grids, decode them, print the round-trip error;
2. the network: run the packaged model (``--backend``) on its 32768 surface points, refine,
   fit curves, print what was found and its error against the true edges
   (``--plot`` also writes a picture).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..threads import add_threads_option, set_threads


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="round-trip the built-in example part through a NerVE grid",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  nervecore demo --resolution 64",
    )
    p.add_argument("--resolution", "-r", type=int, nargs="+", default=[32, 64], help="grid resolution(s) (default: 32 64)")
    p.add_argument("--backend", default="torch", help="network backend for step 2 (default: torch)")
    p.add_argument("--weights", help="weight file for step 2 (default: the packaged model)")
    p.add_argument("--no-network", action="store_true", help="skip step 2")
    p.add_argument("--plot", help="write a picture of step 2's result (.png or .html)")
    add_threads_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    set_threads(args.threads)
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
    if args.no_network:
        return 0
    from nervecore.evaluation import curve_points

    t0 = time.perf_counter()
    result = nervecore.extract(part.points, backend=args.backend, weights=args.weights)
    seconds = time.perf_counter() - t0
    kinds = {}
    for c in result.curves:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    print(f"network ({args.backend}, {result.grid.resolution}^3): {len(result.curves)} curves "
          f"({', '.join(f'{n} {k}' for k, n in sorted(kinds.items())) or 'none'}; true: 12 line, 2 circle) "
          f"in {seconds:.2f} s")
    if result.pwl.num_edges:
        cd, hd = curve_distances(result.pwl.sample(0.01), gt)
        print(f"  PWL    CD {cd:.2e}  HD {hd:.4f}")
    if result.curves:
        cd, hd = curve_distances(curve_points(result.curves), gt)
        print(f"  curves CD {cd:.2e}  HD {hd:.4f}")
    if args.plot:
        print(f"  wrote {result.plot(args.plot, points=part.points, title='nervecore demo: plate with a hole')}")
    return 0
