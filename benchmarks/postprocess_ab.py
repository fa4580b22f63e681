"""Interleaved A/B of refine + extract_curves against another tree, in one process.

The other tree's ``nervecore`` package is copied to a temporary folder as ``nervecore_base``
(its geometry modules import each other relatively), both are imported, and every benchmark
graph (dev-set GT grids at 64^3, clean and corrupted as in ``postprocess.py``) is run by both
in alternating order, ``--repeats`` times; the CPU time medians per graph, then over graphs,
are compared. Busy machines drift by 20-30 % from minute to minute; interleaving cancels that.

    git worktree add /tmp/base <commit>     # the tree before a change
    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/postprocess_ab.py --baseline /tmp/base --repeats 9
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import nervecore
from nervecore.grid.corruption import corrupt

DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "abc-dev"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True, help="root of the other tree (holds nervecore/)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="nervecore-ab-"))
    shutil.copytree(args.baseline / "nervecore", tmp / "nervecore_base")
    sys.path.insert(0, str(tmp))
    base = importlib.import_module("nervecore_base")
    r = args.resolution
    graphs = []
    for si, f in enumerate(sorted(args.data.glob("*.npz"))):
        with np.load(f) as d:
            pts, curves = d["points"].astype(np.float64), d["curves"].astype(np.float64)
        norm = nervecore.normalization_for(pts)
        g = nervecore.encode([norm.to_grid(c) for c in curves], resolution=r)
        for setting, grid in (("clean", g), ("corrupted", corrupt(g, si))):
            raw = nervecore.to_pwl(grid)
            graphs.append((setting, base.PWL(raw.vertices, raw.edges), raw))
    if not graphs:
        sys.exit(f"no .npz shapes in {args.data}")

    def cpu(mod, pwl, extract=True):
        c0 = time.process_time()
        g = mod.refine(pwl, r)
        if extract:
            mod.extract_curves(g, r)
        return time.process_time() - c0

    t = {(who, what): [[] for _ in graphs] for who in ("before", "after") for what in ("total", "refine")}
    for _, a, b in graphs:  # warm-up
        cpu(base, a), cpu(nervecore, b)
    for k in range(args.repeats):
        for gi, (_, a, b) in enumerate(graphs):
            order = (("before", base, a), ("after", nervecore, b))
            for who, mod, p in order if (k + gi) % 2 == 0 else order[::-1]:
                t[(who, "total")][gi].append(cpu(mod, p))
                t[(who, "refine")][gi].append(cpu(mod, p, extract=False))
    print(f"{len(graphs)} graphs, {args.repeats} interleaved repeats; CPU ms, median over graphs of the per-graph medians")
    for setting in ("clean", "corrupted", "all"):
        idx = [i for i, g in enumerate(graphs) if setting == "all" or g[0] == setting]
        for what, label in (("total", "refine + extract"), ("refine", "refine")):
            med = {w: 1e3 * float(np.median([np.median(t[(w, what)][i]) for i in idx])) for w in ("before", "after")}
            print(f"{setting:>9} {label:>16}: before {med['before']:.3f}  after {med['after']:.3f}  "
                  f"ratio {med['after'] / med['before']:.3f}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
