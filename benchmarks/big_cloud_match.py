"""Do a big cloud's curves match those of its subsample? Per test-time averaging K.

Two sections, each a Markdown table on stdout (progress on stderr):

- ``part``: the synthetic 2 x 1 x 1 box with a hole (``model_speed.synthetic_part``; GT: 12
  lines, 2 circles) at ``--big`` points against a random ``--big / 4``-point subsample, for
  ``--seeds``: curve count and kinds of each and the CD between the two curve sets.
- ``data``: every shape of ``--data`` (built with many points, e.g. ``nervecore dataset build
  --source synthetic --count 60 --seed 9000000 --sharp-angle 30 --points 262144``) at its full
  point count against a ``--sub``-point subsample (``nervecore.evaluation.perturb``, seeded per
  shape): parametric CD and curve-instance F1 of each against the GT, the share of shapes whose
  two curve sets have the same count and kinds, and the CD between the two.

    python benchmarks/big_cloud_match.py --sections part data --data data/val262k [--weights W] [--tta 1 4 8]
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import nervecore  # noqa: E402
from nervecore.data import load_sample  # noqa: E402
from nervecore.evaluation import curve_points, evaluate_shape, network_predictor, perturb  # noqa: E402
from nervecore.metrics import curve_distances  # noqa: E402


def _kinds(curves) -> str:
    c = Counter(x.kind for x in curves)
    return " ".join(f"{n} {k}" for k, n in sorted(c.items()))


def _between(a, b) -> float:
    """CD between two curve sets (inf when one is empty)."""
    if not a or not b:
        return float("inf")
    return float(curve_distances(curve_points(a), curve_points(b))[0])


def section_part(args, model) -> None:
    sys.path.insert(0, str(HERE))
    from model_speed import synthetic_part

    print(f"\n## synthetic part: {args.big} points against a {args.big // 4}-point subsample (GT: 12 line, 2 circle)")
    print("| K | seed | big: curves | subsample: curves | same count and kinds | CD between |")
    print("|---|---|---|---|---|---|")
    for k in args.tta:
        for seed in args.seeds:
            pts = synthetic_part(args.big, seed=seed).points
            sub = pts[np.sort(np.random.default_rng(0).choice(len(pts), args.big // 4, replace=False))]
            a = nervecore.extract(pts, model=model, tta=k).curves
            b = nervecore.extract(sub, model=model, tta=k).curves
            same = Counter(c.kind for c in a) == Counter(c.kind for c in b)
            print(f"| {k} | {seed} | {len(a)}: {_kinds(a)} | {len(b)}: {_kinds(b)} | {'yes' if same else 'no'} | "
                  f"{_between(a, b):.1e} |", flush=True)


def section_data(args, model) -> None:
    files = sorted(Path(args.data).glob("*.npz"))[: args.limit]
    if not files:
        sys.exit(f"no .npz shapes in {args.data}")
    rows = {k: [] for k in args.tta}
    for i, f in enumerate(files):
        s = load_sample(f)
        sub = perturb(s.points, model.resolution, 0.0, args.sub, i)
        for k in args.tta:
            got = {}
            predict = network_predictor(model, k)
            keep = lambda tag: (lambda score, p, c, r: got.__setitem__(tag, r))  # noqa: E731
            big = evaluate_shape(s.name, s.points, s.curves, predict, on_result=keep("big"))
            small = evaluate_shape(s.name, sub, s.curves, predict, on_result=keep("sub"))
            a = got["big"].curves if "big" in got else []
            b = got["sub"].curves if "sub" in got else []
            rows[k].append((big.param_cd, small.param_cd, big.inst_f1, small.inst_f1,
                            Counter(c.kind for c in a) == Counter(c.kind for c in b), _between(a, b)))
        print(f"  {i + 1}/{len(files)} {s.name}", file=sys.stderr, flush=True)
    n_big = len(load_sample(files[0]).points)
    print(f"\n## {len(files)} shapes of {args.data} at their {n_big} points against a {args.sub}-point subsample")
    print("| K | param CD (median), full | param CD, subsample | F1 full | F1 subsample | same count and kinds | "
          "CD between < 1e-4 | CD between (median) |")
    print("|---|---|---|---|---|---|---|---|")
    for k, r in rows.items():
        x = np.array(r, dtype=float)
        print(f"| {k} | {np.nanmean(x[:, 0]):.5f} ({np.nanmedian(x[:, 0]):.5f}) | {np.nanmean(x[:, 1]):.5f} | "
              f"{np.nanmean(x[:, 2]):.3f} | {np.nanmean(x[:, 3]):.3f} | {int(x[:, 4].sum())}/{len(x)} | "
              f"{int((x[:, 5] < 1e-4).sum())}/{len(x)} | {np.median(x[:, 5]):.1e} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", nargs="+", default=["part"], choices=["part", "data"])
    ap.add_argument("--weights", default=None, help="weights file (default: the packaged model)")
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--tta", type=int, nargs="+", default=[1, 4, 8], help="values of K (default 1 4 8)")
    ap.add_argument("--big", type=int, default=1048576, help="part section: points of the big cloud")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="part section: sampling seeds")
    ap.add_argument("--data", help="data section: a folder of shapes built with many points")
    ap.add_argument("--sub", type=int, default=65536, help="data section: points of the subsample")
    ap.add_argument("--limit", type=int, default=None, help="data section: the first N shapes only")
    args = ap.parse_args()
    if "data" in args.sections and not args.data:
        ap.error("--sections data needs --data")
    model = nervecore.load_model(args.backend, weights=args.weights)
    print(f"# big clouds against their subsamples: {args.backend} backend, "
          f"{args.weights or 'the packaged weights'}")
    for name in args.sections:
        globals()[f"section_{name}"](args, model)


if __name__ == "__main__":
    main()
