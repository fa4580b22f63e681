"""``nervecore eval``: the paper's tables for a folder of shapes.

Prints R_o, P_o, C_e, D_p (grid metrics under the paper's masks), PWL and parametric CD/HD
(the protocol of the ABC dev set's README) with the medians of the two CDs beside their means,
curve-instance precision / recall / F1 (fitted curves matched one-to-one to GT curves where
their CD is below ``--match-cd``), failures and seconds per shape, then the ``--worst`` shapes
by PWL CD. ``--by family`` adds a row per value of the shapes' ``meta`` key (synthetic builds
record their generator family). ``--noise`` and ``--points`` run the paper's stress tests;
``--gt`` replaces the network by ground-truth grids to measure the post-processing alone.
Progress goes to stderr, the tables to stdout.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import List

from nervecore.commands import add_cloud_reading_options, switched_off, tta_option
from nervecore.atomic import Staging

EXAMPLES = """examples:
  nervecore eval ../shared/data/abc-dev
  nervecore eval DATA --noise 0.25            (sigma = l/4)
  nervecore eval DATA --points 4096
  nervecore eval DATA --tta 8                 (network averaged over 8 mirrored copies)
  nervecore eval DATA --gt --resolution 64    (post-processing on GT grids, no network)
  nervecore eval DATA --by family --worst 10  (a row per generator family, the 10 worst parts)
  nervecore eval DATA --gt --plot report/          (per shape PNG + HTML with the ground truth, report/index.html)
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="score the pipeline on a folder of shapes (.npz with points and curves)",
        description=__doc__,
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("data", type=Path, help="folder of .npz shapes (dev-set layout or `nervecore dataset build` output), "
                   "or a shard from `nervecore dataset pack`")
    p.add_argument("--backend", default="torch", help="network backend: torch or jax (default: torch)")
    p.add_argument("--weights", type=Path, help="weight file (default: the packaged model)")
    p.add_argument("--gt", action="store_true", help="use ground-truth grids instead of the network")
    p.add_argument("--resolution", type=int, default=32, help="grid resolution for --gt (default: 32)")
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian noise sigma in cube edges l (paper: 0.25, 0.5)")
    p.add_argument("--points", type=int, help="resample every cloud to this many points (paper: 16384 8192 4096)")
    p.add_argument("--seed", type=int, default=0, help="seed of the stress tests (default: 0)")
    p.add_argument("--tta", default="auto", metavar="K",
                   help="average the network over K symmetric copies of each cloud (1..48; 1 = off; default "
                        "auto: 1 below 131072 points, 4 from there up); C_e and D_p stay teacher-forced single "
                        "passes")
    p.add_argument("--json", type=Path, help="also write per-shape scores to this JSON file")
    p.add_argument("--plot", type=Path, metavar="DIR",
                   help="also write pictures into DIR: per shape NAME.png and NAME.html (ground truth in its own "
                        "colour, curves coloured by distance to it) and index.html with the tables")
    p.add_argument("--force", action="store_true", help="replace an existing --json file and the pictures of an "
                   "earlier --plot DIR")
    from ..threads import add_threads_option

    add_threads_option(p)
    add_cloud_reading_options(p)
    p.add_argument("--by", metavar="KEY", help="also a row per value of the shapes' meta KEY, e.g. family "
                   "(shapes without one: unknown)")
    p.add_argument("--worst", type=int, default=5, metavar="N",
                   help="list the N shapes with the largest PWL CD (default: 5; 0: none)")
    p.add_argument("--match-cd", type=float, default=None, metavar="CD",
                   help="CD below which a fitted and a GT curve match, for instance P/R/F1 (default: 0.005)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from nervecore.cli import UsageError
    from nervecore.evaluation import load_shapes
    from nervecore.metrics import MATCH_CD
    from nervecore.threads import set_threads

    set_threads(args.threads)  # before a backend is imported (XLA reads its flags then)
    if args.noise < 0:
        raise UsageError(f"--noise must be >= 0, got {args.noise}")
    if args.points is not None and args.points < 64:
        raise UsageError(f"--points must be at least 64, got {args.points}")
    if args.worst < 0:
        raise UsageError(f"--worst must be >= 0, got {args.worst}")
    match_cd = MATCH_CD if args.match_cd is None else args.match_cd
    if not match_cd > 0:
        raise UsageError(f"--match-cd must be positive, got {args.match_cd}")
    args.tta = tta_option(args.tta)
    if args.gt and args.tta not in (1, "auto"):
        raise UsageError("--tta averages the network; it has no effect with --gt")
    if not args.data.is_dir():
        from nervecore.data.shard import is_shard

        if not is_shard(args.data):
            raise FileNotFoundError(f"{args.data}: no such folder (or packed shard file)")
    _check_outputs(args)  # unwritable / existing outputs: one line, before any work
    shapes = load_shapes(args.data)
    from nervecore.cli import say

    with Staging(force=args.force) as stage:  # every output of the run published together, or none
        wrote = _evaluate(args, shapes, match_cd, stage)
    for line in wrote:
        say(args, line)
    return 0


def _evaluate(args: argparse.Namespace, shapes, match_cd: float, stage: Staging) -> List[str]:
    """The evaluation proper, its tables on stdout and its files written into ``stage``;
    the lines to report once they are published."""
    from nervecore.cli import say, warn
    from nervecore.evaluation import (evaluate, format_table, format_worst, group_scores, gt_predictor,
                                      network_predictor, scores_to_json, summarise, teacher_forced_grid)

    plots = _plots(args, shapes, stage) if args.plot else None
    options = {"match_cd": match_cd, "check_options": switched_off(args.cloud_check)}
    if plots is not None:
        options["on_result"] = plots
    if args.gt:
        resolution, predict, label = args.resolution, gt_predictor(args.resolution), f"GT grid {args.resolution}^3"
    else:
        import nervecore

        model = nervecore.load_model(args.backend, args.weights)
        recover = switched_off(args.crease_recovery)
        resolution, predict, label = (model.resolution, network_predictor(model, tta=args.tta, recover=recover),
                                      f"{args.backend} {model.resolution}^3")
        if args.tta != "auto" and args.tta > 1:
            label += f" tta{args.tta}"
        options["teacher_forced"] = lambda points, curves: teacher_forced_grid(model, points, curves)
    if args.noise:
        label += f" n{args.noise:g}l"
    if args.points:
        label += f" {args.points}p"

    done = []

    def progress(score):
        done.append(score)
        status = f"FAILED ({score.error})" if score.failed else f"PWL HD {score.pwl_hd:.4f}, {score.curves} curves"
        say(args, f"  [{len(done)}/{len(shapes)}] {score.name}: {status}")

    scores = evaluate(shapes, predict, noise=args.noise, n_points=args.points, resolution=resolution,
                      seed=args.seed, progress=progress, **options)
    summary = summarise(scores)
    groups = {}
    if args.by:
        groups = {name: summarise(group) for name, group in group_scores(scores, args.by).items()}
        print(format_table(list(groups.items()) + [("all", summary)], title=f"{label}, by {args.by}"))
    else:
        print(format_table(summary, label))
    print(f"inst P / R / F1: fitted curves matched one-to-one to GT curves with CD < {match_cd:g}, "
          "means over shapes")
    if summary["failures"]:
        print("failures: " + ", ".join(summary["failures"]))
    if args.worst:
        print(f"\nworst {args.worst} by PWL CD:")
        print(format_worst(scores, args.worst, group=args.by))
    wrote: List[str] = []
    if plots is not None:
        index = plots.write_index(scores, summary, label, groups)
        for name, err in plots.errors.items():
            warn(args, f"no pictures of {name}: {err}")
        wrote.append(f"wrote {index} and the pictures of {len(plots.files)} shapes")
    if args.json:
        doc = {"summary": summary, "match_cd": match_cd, "shapes": scores_to_json(scores)}
        if args.by:
            doc["by"], doc["groups"] = args.by, groups
        with open(stage.reserve(args.json), "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        wrote.append(f"wrote {args.json}")
    return wrote


def _check_outputs(args: argparse.Namespace) -> None:
    """--json and --plot, checked before any work: not the input, writable (a probe file in the
    nearest existing folder; nothing is created), not replacing a file without --force, and
    matplotlib there for the PNGs."""
    import os

    from nervecore.atomic import check_writable
    from nervecore.cli import UsageError

    if args.json is not None:
        if os.path.abspath(args.json) == os.path.abspath(args.data):
            raise UsageError(f"refusing to overwrite the input {args.data}: choose another --json")
        check_writable(args.json, force=args.force)
    if args.plot is None:
        return
    d = args.plot
    if d.exists() and not d.is_dir():
        raise UsageError(f"--plot {d}: not a folder")
    if (d / "index.html").exists() and not args.force:
        raise UsageError(f"--plot {d} already holds a report (index.html); pass --force to replace it")
    if args.json is not None and os.path.abspath(args.json) == os.path.abspath(d / "index.html"):
        raise UsageError(f"--json {args.json} is the report's index page")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError("--plot writes PNGs with matplotlib: pip install 'nervecore[plot]'") from None
    check_writable(d / "index.html", force=True)


def _plots(args: argparse.Namespace, shapes, stage: Staging):
    """The report's writer; its picture names (fixed by the shapes' names) checked against
    existing files and --json before any network work."""
    import os

    from nervecore.cli import UsageError
    from nervecore.eval_report import EvalPlots

    plots = EvalPlots(args.plot, names=[s.name for s in shapes], stage=stage)
    targets = plots.targets()
    if args.json is not None and os.path.abspath(args.json) in {os.path.abspath(t) for t in targets}:
        raise UsageError(f"--json {args.json} is also one of the report's pictures")
    existing = [t for t in targets if t.exists()]
    if existing and not args.force:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise UsageError(f"{existing[0]} exists{more}; pass --force to replace it")
    return plots
