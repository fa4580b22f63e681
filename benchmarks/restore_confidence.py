"""The components refine's restore step puts back: how many lie on a GT curve, and whether the
network's occupancy would separate the true ones from the false (README, Post-processing).

    python benchmarks/restore_confidence.py --data data/val330 [--weights W] [--cache DIR]

For every part: the packaged model's grid of its points (cached as DIR/NAME.npz when --cache is
given), the cleaned grid graph, the refinement without the restore step, and the components
restore would bring back (at least 3 vertices, none within 1.5 l of the refined graph). A
restored component is "true" when its vertices lie on average within 1 l of a GT curve. Prints
the counts per family and what a cut on the mean occupancy probability would keep.
"""
from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import nervecore
from nervecore.data import load_sample
from nervecore.grid import NerveGrid, cube_index
from nervecore.metrics import resample
from nervecore.refine import DEFAULTS, clean, refine
from nervecore.refine.restore import lost_components


def restored_components(grid: NerveGrid, curves) -> list[tuple[int, float, float]]:
    """(vertices, mean occupancy probability, mean distance to GT in l) per restored component."""
    r = grid.resolution
    l = 2.0 / r
    raw = clean(nervecore.to_pwl(grid), r)
    lost = lost_components(raw, refine(raw, r, restore=False), DEFAULTS["restore_near"] * l,
                           DEFAULTS["restore_min_vertices"])
    if not lost.any():
        return []
    gt = np.concatenate([resample(grid.transform.to_grid(c), 0.2 * l) for c in curves])
    tree = cKDTree(gt)
    n, e = raw.num_vertices, raw.edges
    _, label = connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    occ = grid.occupancy_prob if grid.occupancy_prob is not None else grid.occupancy.astype(np.float32)
    out = []
    for c in np.unique(label[lost]):
        v = raw.vertices[label == c]
        i = cube_index(v, r)
        out.append((len(v), float(occ[i[:, 0], i[:, 1], i[:, 2]].mean()), float(tree.query(v)[0].mean() / l)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="folder of shapes with GT curves (a validation build)")
    ap.add_argument("--weights", default=None, help="weight file (default: the packaged model)")
    ap.add_argument("--cache", default=None, help="keep the predicted grids in this folder")
    args = ap.parse_args()
    model = nervecore.load_model("numpy", weights=args.weights)
    cache = Path(args.cache) if args.cache else None
    if cache:
        cache.mkdir(parents=True, exist_ok=True)
    rows = []
    for f in sorted(Path(args.data).glob("*.npz")):
        s = load_sample(f)
        cached = cache / f.name if cache else None
        if cached is not None and cached.is_file():
            grid = NerveGrid.load(cached)
        else:
            grid = model.predict(s.points)
            if cached is not None:
                grid.save(cached)
        family = (s.meta or {}).get("family", "?") if hasattr(s, "meta") else "?"
        rows += [(family, *c) for c in restored_components(grid, s.curves)]
    if not rows:
        print("no component restored")
        return
    occ = np.array([r[2] for r in rows])
    true = np.array([r[3] < 1.0 for r in rows])
    print(f"restored components: {len(rows)}, on a GT curve: {true.sum()}")
    print("| mean occupancy >= | kept | true kept | false kept |\n| --- | --- | --- | --- |")
    for th in (0.0, 0.5, 0.6, 0.7, 0.8, 0.9):
        keep = occ >= th
        print(f"| {th} | {keep.sum()} | {np.sum(keep & true)} | {np.sum(keep & ~true)} |")
    print("false per family:", dict(Counter(r[0] for r, t in zip(rows, true) if not t)))
    print("true per family:", dict(Counter(r[0] for r, t in zip(rows, true) if t)))


if __name__ == "__main__":
    main()
