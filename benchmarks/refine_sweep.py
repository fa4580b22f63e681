"""Post-processing options swept on cached network grids of the held-out split.

The network runs once per shape (its grid is cached in ``--cache``, keyed by the weights file,
the row and the shape); every variant then re-runs only refinement and fitting on the same
grids, so a variant over 330 shapes costs about a minute. Each variant is ``NAME`` or
``NAME:opt=value,opt=value`` with options of :func:`nervecore.refine.refine` (the names of
``nervecore.refine.DEFAULTS``), of :func:`nervecore.fitting.extract_curves` (prefix
``fit.``) or of the cloud check :func:`nervecore.fitting.drop_flat_curves` (prefix ``check.``,
e.g. ``nocheck:check.enabled=False``). Rows as in ``synthetic_split.py`` (``perturb`` seeded per shape); one Markdown
table per row on stdout: the raw grid PWL's CD (the same for every variant), the parametric
CD mean / median and worst part, HD, curve-instance F1, parts above param CD 0.01, and the mean of
``param CD - PWL CD`` (below zero: the end product is closer to the GT than the raw PWL).

    python benchmarks/refine_sweep.py --data data/val330 --cache /tmp/grids \\
        --variants default old:delta_r=4,hooks=True,restore_min_vertices=3 np2:n_p=2 \\
        --rows 32768 4096 noise0.5
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

import nervecore
from nervecore.evaluation import evaluate_shape, perturb
from nervecore.grid import NerveGrid
from nervecore.network import default_weights_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic_split import load  # noqa: E402


def parse_variant(spec: str) -> Tuple[str, dict, dict, dict]:
    """``NAME[:k=v,...]`` -> (name, refine options, fit options, cloud-check options); values
    parsed as Python literals where they are (``True``, ``3``, ``0.5``), else kept as strings."""
    import ast

    name, _, rest = spec.partition(":")
    refine, fit, check = {}, {}, {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise SystemExit(f"variant {spec!r}: {item!r} is not opt=value")
        try:
            v = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            v = value
        if key.startswith("fit."):
            fit[key[4:]] = v
        elif key.startswith("check."):
            check[key[6:]] = v
        else:
            refine[key] = v
    return name, refine, fit, check


def parse_row(row: str) -> Tuple[int | None, float]:
    """``32768`` (points, no noise) or ``noise0.5`` (all points, noise 0.5 l)."""
    if row.startswith("noise"):
        return None, float(row[5:])
    return int(row), 0.0


def cached_grids(model, weights_tag: str, shapes, row: str, cache: Path | None,
                 recover: dict | None = None) -> List[Tuple]:
    """(shape, points, grid) of every shape at ``row``; grids cached as ``.npz`` per shape
    (``weights_tag`` must tell the ``recover`` options apart)."""
    n_points, noise = parse_row(row)
    out = []
    for i, s in enumerate(shapes):
        pts = perturb(s.points, model.resolution, noise, n_points, i)
        path = cache / f"{weights_tag}-{row}-{s.name}.npz" if cache else None
        if path is not None and path.is_file():
            grid = NerveGrid.load(path)
        else:
            grid = model.predict(pts, recover=recover)
            if path is not None:
                grid.save(path)
        out.append((s, pts, grid))
        print(f"  grids {row}: {i + 1}/{len(shapes)}", end="\r", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="the held-out split (e.g. data/val330)")
    ap.add_argument("--weights", default=None, help="weights file (default: the packaged model)")
    ap.add_argument("--cache", default=None, help="folder for the predicted grids (reused when present)")
    ap.add_argument("--rows", nargs="+", default=["32768"], help="point counts and/or noiseX (default 32768)")
    ap.add_argument("--variants", nargs="+", default=["default"])
    ap.add_argument("--limit", type=int, default=None, help="the first N shapes only")
    ap.add_argument("--no-crease-recovery", dest="crease_recovery", action="store_false",
                    help="predict with the plain occupancy threshold (nervecore.network.recovery off)")
    args = ap.parse_args(argv)
    variants = [parse_variant(v) for v in args.variants]
    model = nervecore.load_model("torch", weights=args.weights)
    wpath = Path(args.weights) if args.weights else default_weights_path(32)
    tag = hashlib.sha1(wpath.read_bytes()).hexdigest()[:10] + ("r" if args.crease_recovery else "")  # cache key
    cache = Path(args.cache) if args.cache else None
    if cache:
        cache.mkdir(parents=True, exist_ok=True)
    shapes = load(Path(args.data), args.limit)  # synthetic_split.py's shapes, in its order (the same seeds)
    print(f"# post-processing variants on {len(shapes)} shapes of {args.data}, weights {wpath.name} ({tag})")
    for row in args.rows:
        items = cached_grids(model, tag, shapes, row, cache, None if args.crease_recovery else {"enabled": False})
        print(f"\n## row {row}\n")
        print("| variant | PWL CD | param CD mean / median | worst param CD | param HD | F1 | param CD > 0.01 | param - PWL (mean) |")
        print("|---|---|---|---|---|---|---|---|")
        for name, ropt, fopt, copt in variants:
            rows: Dict[str, list] = {"pwl": [], "cd": [], "hd": [], "f1": []}
            for s, pts, grid in items:
                sc = evaluate_shape(s.name, pts, s.curves, lambda p, c, g=grid: g,
                                    refine_options=ropt, curve_options=fopt, check_options=copt)
                rows["pwl"].append(sc.pwl_cd)
                rows["cd"].append(sc.param_cd)
                rows["hd"].append(sc.param_hd)
                rows["f1"].append(sc.inst_f1)
            x = {k: np.array(v, dtype=float) for k, v in rows.items()}
            print(f"| {name} | {np.nanmean(x['pwl']):.5f} | {np.nanmean(x['cd']):.5f} / {np.nanmedian(x['cd']):.5f} | "
                  f"{np.nanmax(x['cd']):.4f} | {np.nanmean(x['hd']):.4f} | {np.nanmean(x['f1']):.3f} | {int(np.sum(x['cd'] > 0.01))} | "
                  f"{np.nanmean(x['cd'] - x['pwl']):+.5f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
