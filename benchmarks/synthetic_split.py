"""Held-out synthetic shapes scored per generator family, beside the ABC dev set.

Scores a folder of built synthetic validation shapes (``nervecore dataset build --source
synthetic``; use seeds never trained on, e.g. ``--seed 7000000``) with the packaged model or
``--weights``, at each ``--points`` count (clouds resampled without replacement by
``nervecore.evaluation.perturb``, seeded per shape) and under the noise stress tests
(``--noise``, sigma in cube edges l, at full points). Each setting prints one Markdown table
with a row per family (``meta["family"]``; "unknown" without one) and "all": shapes,
failures, mean / median PWL CD, PWL HD, mean / median parametric CD, parametric HD and
curve-instance P / R / F1 (fitted curves matched one-to-one to GT curves with CD < 0.005,
``nervecore.metrics.match_curves``), then the 5 worst parts by PWL CD. The ABC dev set
(``--dev``, if present) is scored at 32768 points as a "dev set" row of the 32768-point table
(its own table when 32768 is not among ``--points``), so the synthetic figures can be read
against the real parts'.

    python benchmarks/synthetic_split.py --data /tmp/valdev [--weights W] [--backend torch]
        [--points 4096 8192 16384 32768] [--noise 0.25 0.5] [--limit N] [--json OUT]

Progress goes to stderr, the tables to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import nervecore  # noqa: E402
from nervecore.data import load_sample  # noqa: E402
from nervecore.evaluation import (CURVE_COLUMNS, evaluate, format_table, format_worst, group_scores,  # noqa: E402
                                  network_predictor, scores_to_json, summarise)
from nervecore.io import atomic_write  # noqa: E402
from nervecore.metrics import MATCH_CD  # noqa: E402

DEFAULT_DEV = (
    Path(os.environ.get("NERVECORE_SHARED", Path(__file__).resolve().parents[1] / ".." / "shared"))
    / "data"
    / "abc-dev"
)
DEV_POINTS = 32768  # the protocol's point count


def load(folder: Path, limit=None) -> list:
    files = sorted(Path(folder).glob("*.npz"))
    if limit is not None:
        files = files[:limit]
    if not files:
        sys.exit(f"no .npz shapes in {folder}")
    return [load_sample(f) for f in files]


def score(shapes, predict, resolution: int, n_points, noise: float, seed: int, match_cd: float, tag: str):
    t0 = time.perf_counter()
    scores = evaluate(shapes, predict, noise=noise, n_points=n_points, resolution=resolution, seed=seed,
                      match_cd=match_cd)
    print(f"  {tag}: {len(shapes)} shapes in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return scores


def rows_of(scores) -> list:
    """(label, summary) per family, then "all"."""
    rows = [(name, summarise(group)) for name, group in group_scores(scores, "family").items()]
    return rows + [("all", summarise(scores))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="folder of built synthetic validation shapes")
    ap.add_argument("--weights", type=Path, help="weight file (default: the packaged model)")
    ap.add_argument("--backend", default="torch", help="network backend: torch or jax (default: torch)")
    ap.add_argument("--points", type=int, nargs="+", default=[4096, 8192, 16384, 32768],
                    help="point counts to score at (default: 4096 8192 16384 32768)")
    ap.add_argument("--noise", type=float, nargs="*", default=[0.25, 0.5],
                    help="noise sigmas in cube edges l, at full points (default: 0.25 0.5; none: no stress rows)")
    ap.add_argument("--limit", type=int, help="score only the first N shapes of --data (sorted by file name)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the resampling and noise (default: 0)")
    ap.add_argument("--match-cd", type=float, default=MATCH_CD, help=f"instance match CD (default: {MATCH_CD:g})")
    ap.add_argument("--worst", type=int, default=5, help="worst parts listed per setting (default: 5)")
    ap.add_argument("--dev", type=Path, default=DEFAULT_DEV, help="the ABC dev set (skipped when absent)")
    ap.add_argument("--json", type=Path, help="also write every summary and per-shape score to this file")
    args = ap.parse_args(argv)
    if any(p < 64 for p in args.points):
        ap.error("--points must be at least 64")
    if any(n < 0 for n in args.noise):
        ap.error("--noise must be >= 0")
    if args.limit is not None and args.limit < 1:
        ap.error("--limit must be at least 1")

    shapes = load(args.data, args.limit)
    model = nervecore.load_model(args.backend, args.weights)
    predict, r = network_predictor(model), model.resolution
    weights = args.weights or "packaged model"
    print(f"{len(shapes)} shapes from {args.data}, {args.backend} {r}^3 ({weights}); means over shapes "
          f"(failures left out), instances matched at CD < {args.match_cd:g}")

    dev = None
    if args.dev and args.dev.is_dir() and any(args.dev.glob("*.npz")):
        dev_scores = score(load(args.dev), predict, r, DEV_POINTS, 0.0, args.seed, args.match_cd, "dev set")
        dev = {"summary": summarise(dev_scores), "scores": dev_scores}
    else:
        print(f"(no dev set at {args.dev}: no dev-set row)", file=sys.stderr)

    settings = [(f"{n} points", n, 0.0) for n in args.points]
    settings += [(f"noise {v:g} l, full points", None, v) for v in args.noise]
    doc = {"data": str(args.data), "weights": str(weights), "backend": args.backend, "match_cd": args.match_cd,
           "settings": []}
    dev_shown = False
    for title, n_points, noise in settings:
        scores = score(shapes, predict, r, n_points, noise, args.seed, args.match_cd, title)
        rows = rows_of(scores)
        if dev is not None and noise == 0.0 and n_points == DEV_POINTS:
            rows.append(("dev set", dev["summary"]))
            dev_shown = True
        print(f"\n### {title}\n")
        print(format_table(rows, columns=CURVE_COLUMNS, title="family"))
        failures = [s.name for s in scores if s.failed]
        if failures:
            print("failures: " + ", ".join(failures))
        if args.worst:
            print(f"\nworst {args.worst} by PWL CD ({title}):\n")
            print(format_worst(scores, args.worst, group="family"))
        doc["settings"].append({"setting": title, "points": n_points, "noise": noise, "rows": dict(rows),
                                "shapes": scores_to_json(scores)})
    if dev is not None:
        if not dev_shown:
            print(f"\n### dev set ({args.dev}, {DEV_POINTS} points)\n")
            print(format_table([("dev set", dev["summary"])], columns=CURVE_COLUMNS, title="family"))
        if dev["summary"]["failures"]:
            print("dev-set failures: " + ", ".join(dev["summary"]["failures"]))
        if args.worst:
            print(f"\nworst {args.worst} of the dev set by PWL CD:\n")
            print(format_worst(dev["scores"], args.worst))
        doc["dev"] = {"summary": dev["summary"], "shapes": scores_to_json(dev["scores"])}
    if args.json:
        with atomic_write(args.json) as fh:
            json.dump(doc, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
