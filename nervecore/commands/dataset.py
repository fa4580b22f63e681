"""``nervecore dataset``: build training data (synthetic parts, standard warehouse parts, ABC meshes,
STEP files) and inspect it.

``build`` writes one compressed .npz per shape plus ``manifest.json`` into ``--out``; it is
resumable (shapes already written are skipped; a resume with another source, input, seed,
``--points`` or ``--sharp-angle`` is refused), records each shape as it finishes (a killed build
keeps its records) and never stops on a bad input (those are listed in the manifest and at the
end). ``--scheduler`` runs it on a Dask cluster (``local:N`` or a scheduler address). ``info`` summarises a built dataset (or a shard).
``pack`` writes many shapes into one compressed shard file (points as float16, a few thousand
points each: see :mod:`nervecore.data.shard`) for a machine that can take little data along;
``train``, ``eval`` and ``info`` read a shard wherever they read a folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path

_EPILOG = """examples:
  nervecore dataset build --source synthetic --count 1000 --out data/synth --workers 2 --seed 0
  nervecore dataset build --source synthetic --count 100000 --out /shared/synth --scheduler tcp://head:8786
  nervecore dataset build --source warehouse --count 600 --seed 1000 --out data/warehouse
  nervecore dataset build --source abc ~/abc/chunk0000 --out data/abc
  nervecore dataset build --source step parts/ --out data/step --points 16384
  nervecore dataset info data/synth
  nervecore dataset pack data/synth --out synth-8192.npz --points 8192 --count 500 --max-mb 50"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="build and inspect training data sets", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    b = actions.add_parser("build", help="build a data set (one .npz per shape + manifest.json)",
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    b.add_argument("--source", nargs="+", required=True, metavar=("KIND", "DIR"),
                   help="synthetic, warehouse (standard parts; needs nervecore[parts]), or abc DIR / step DIR "
                        "(DIR may also be given with --input)")
    b.add_argument("--input", default=None, help="input directory for abc and step sources")
    b.add_argument("--out", required=True, help="output directory (created; existing shapes are kept)")
    b.add_argument("--count", type=int, default=None, help="number of shapes (required for synthetic and warehouse)")
    b.add_argument("--seed", type=int, default=0,
                   help="first seed of synthetic or warehouse parts; point-sampling seed otherwise")
    b.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    b.add_argument("--scheduler", default=None, metavar="SPEC",
                   help="build on a Dask cluster: local:N (a LocalCluster of N worker processes) or a scheduler "
                        "address (tcp://host:8786; --out must then be a folder every worker can write). Workers "
                        "write the shapes, this process the manifest; needs nervecore[distributed]")
    b.add_argument("--points", type=int, default=32768, help="points per shape (default 32768)")
    # the same value as nervecore.data.brep.DEFAULT_SHARP_ANGLE (a test checks), kept literal so
    # building the parser imports no data code
    b.add_argument("--sharp-angle", type=float, default=20.0,
                   help="dihedral angle in degrees above which a B-Rep edge is sharp (default 20, "
                        "calibrated on the dev set by benchmarks/label_rule.py; builds before it used 30)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(run=run_build)
    i = actions.add_parser("info", help="summarise a built data set")
    i.add_argument("dir", help="a directory written by 'nervecore dataset build', or a shard from 'dataset pack'")
    i.set_defaults(run=run_info)
    k = actions.add_parser("pack", help="pack shapes into one compressed shard file (points float16)",
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    k.add_argument("src", help="a data set: a folder of .npz shapes (or a shard)")
    k.add_argument("--out", required=True, help="the shard file to write (.npz)")
    k.add_argument("--points", type=int, default=8192,
                   help="points kept per shape, drawn without replacement (default 8192; a shape with fewer keeps all)")
    k.add_argument("--count", type=int, default=None,
                   help="shapes to pack, drawn without replacement from SRC (default: all)")
    k.add_argument("--max-mb", dest="max_mb", type=float, default=50.0,
                   help="refuse to write a shard larger than this many MB (10^6 bytes; default 50)")
    k.add_argument("--seed", type=int, default=0, help="seed of the shape and point draws (default 0)")
    k.add_argument("--force", action="store_true", help="replace an existing --out file")
    k.add_argument("--quiet", action="store_true", help="no progress")
    k.set_defaults(run=run_pack)
    p.set_defaults(run=lambda args: _usage(p))


def _usage(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def run_build(args: argparse.Namespace) -> int:
    from nervecore.cli import UsageError
    from nervecore.data.dataset import SOURCES, build

    kind, *rest = args.source
    if kind not in SOURCES:
        raise UsageError(f"--source must be one of {', '.join(SOURCES)}, got {kind!r}")
    if len(rest) > 1 or (rest and args.input):
        raise UsageError("give one input directory, after --source KIND or with --input")
    input_dir = rest[0] if rest else args.input
    if kind in ("synthetic", "warehouse"):
        if input_dir:
            raise UsageError(f"--source {kind} takes no input directory")
        if args.count is None:
            raise UsageError(f"--source {kind} needs --count N")
    elif input_dir is None:
        raise UsageError(f"--source {kind} needs an input directory: --source {kind} DIR")
    if args.points < 64:
        raise UsageError(f"--points must be at least 64, got {args.points}")
    options = dict(input_dir=input_dir, count=args.count, seed=args.seed, workers=args.workers,
                   n_points=args.points, sharp_angle=args.sharp_angle, progress=not args.quiet)
    if args.scheduler is None:
        report = build(kind, args.out, **options)
    else:
        from nervecore.cluster import dask_client, parse_scheduler
        from nervecore.data.dataset import check_resume, dask_mapper, read_manifest

        parse_scheduler(args.scheduler)  # a bad spec is a usage error before anything starts
        if args.workers != 1:
            raise UsageError("--workers is for a local build; with --scheduler the cluster's workers build")
        out = Path(args.out)
        if out.is_dir():  # refuse a resume with other options before starting a cluster
            params = {"source": kind, "input_dir": None if input_dir is None else str(input_dir),
                      "seed": args.seed, "n_points": args.points, "sharp_angle": args.sharp_angle}
            check_resume(out, read_manifest(out).get("params"), params)
        with dask_client(args.scheduler) as client:
            report = build(kind, out, mapper=dask_mapper(client), **options)
    secs = sorted(report.seconds)
    timing = f", median {secs[len(secs) // 2]:.2f} s per shape" if secs else ""
    print(f"{args.out}: built {len(report.built)}, already there {len(report.skipped)}, "
          f"failed {len(report.failed)}{timing}")
    for rec in report.failed:
        print(f"  failed {rec['name']}: {rec['error']}")
    return 0 if not report.failed or report.built or report.skipped else 1


def run_info(args: argparse.Namespace) -> int:
    root = Path(args.dir)
    if root.is_file():
        return _info_shard(root)
    from nervecore.data.dataset import JOURNAL, read_manifest

    manifest = root / "manifest.json"
    if not manifest.is_file():
        raise FileNotFoundError(f"{manifest}: no such file (not a built data set?)")
    doc = _checked_manifest(manifest)
    if (root / JOURNAL).is_file():  # a build was killed or is running: its finished shapes count too
        doc = read_manifest(root)
    samples = doc.get("samples", [])
    kinds: Counter = Counter()
    for s in samples:
        kinds.update(s.get("kinds", {}))
    curves = [s["num_curves"] for s in samples if "num_curves" in s]
    print(f"{root}: {len(samples)} samples, {len(doc.get('failed', []))} failed; params {doc.get('params', {})}")
    if curves:
        print(f"curves per shape: mean {sum(curves) / len(curves):.1f}, min {min(curves)}, max {max(curves)}")
    total = sum(kinds.values())
    if total:
        print("kinds: " + ", ".join(f"{k} {100 * v / total:.1f}%" for k, v in kinds.most_common()))
    return 0


def _checked_manifest(path: Path) -> dict:
    """The manifest's JSON, or a one-line ValueError saying what is malformed."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: malformed manifest (a JSON {type(doc).__name__}, not an object)")
    samples, failed = doc.get("samples", []), doc.get("failed", [])
    if not isinstance(samples, list) or not isinstance(failed, list):
        raise ValueError(f"{path}: malformed manifest ('samples' and 'failed' must be lists)")
    if not isinstance(doc.get("params", {}), dict):
        raise ValueError(f"{path}: malformed manifest ('params' must be an object)")
    for i, s in enumerate(samples):
        if not isinstance(s, dict):
            raise ValueError(f"{path}: malformed manifest (sample {i} is not an object)")
        n = s.get("num_curves", 0)
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"{path}: malformed manifest (sample {i}: num_curves {n!r} is not a count)")
        kinds = s.get("kinds", {})
        if not isinstance(kinds, dict) or not all(isinstance(v, int) and not isinstance(v, bool) for v in kinds.values()):
            raise ValueError(f"{path}: malformed manifest (sample {i}: kinds must map curve kinds to counts)")
    return doc


def _info_shard(path: Path) -> int:
    import numpy as np

    from nervecore.data.shard import Shard, is_shard

    if not is_shard(path):
        raise ValueError(f"{path}: not a shard from 'nervecore dataset pack' (give a data set folder or a shard)")
    shard = Shard(path)
    h = shard.header
    n_points, n_curves = shard.point_counts, shard.curve_counts
    print(f"{path}: shard of {len(shard)} shapes (of {h.get('of')}), {path.stat().st_size / 1e6:.1f} MB; "
          f"points per shape: max {int(n_points.max())}, min {int(n_points.min())} (--points {h.get('points')}, "
          f"float16), seed {h.get('seed')}")
    print(f"curves per shape: mean {n_curves.mean():.1f}, min {int(n_curves.min())}, max {int(n_curves.max())}")
    kinds = Counter(shard.kinds)
    total = sum(kinds.values())
    if total:
        print("kinds: " + ", ".join(f"{k} {100 * v / total:.1f}%" for k, v in kinds.most_common()))
    families = Counter(str(m.get("family")) for m in shard.meta)
    print("families: " + ", ".join(f"{k} {v}" for k, v in families.most_common()))
    return 0


def run_pack(args: argparse.Namespace) -> int:
    """``dataset pack``: one shard file, written whole or not at all, within ``--max-mb``."""
    from nervecore.cli import UsageError, say
    from nervecore.data import Dataset
    from nervecore.data.shard import ShardTooBig, pack, write_shard

    if args.points < 64:
        raise UsageError(f"--points must be at least 64, got {args.points}")
    if args.count is not None and args.count < 1:
        raise UsageError(f"--count must be at least 1, got {args.count}")
    if not args.max_mb > 0:
        raise UsageError(f"--max-mb must be positive, got {args.max_mb}")
    src, out = Path(args.src), Path(args.out)
    if not src.exists():
        raise FileNotFoundError(f"{src}: no such data set folder or shard")
    if out.exists() and not args.force:
        raise UsageError(f"{out} exists; pass --force to replace it")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {out} is a directory; give the shard's file name")
    parent = next((p for p in out.absolute().parents if p.exists()), None)
    if parent is None or not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: cannot write into {parent or out.parent}")
    if src.is_dir() and out.resolve().parent == src.resolve():
        raise UsageError(f"--out {out} lies inside the data set it packs; write the shard elsewhere")
    ds = Dataset(src, resolution=None)
    if len(ds) == 0:
        raise UsageError(f"{src}: no shapes (*.npz) to pack")
    step = max(1, min(len(ds), args.count or len(ds)) // 20)

    def progress(done, total):
        if done % step == 0 or done == total:
            say(args, f"packed {done}/{total} shapes")

    arrays = pack(ds, n_points=args.points, count=args.count, seed=args.seed, progress=progress)
    count = len(arrays["names"])
    try:
        size = write_shard(out, arrays, max_mb=args.max_mb, force=args.force)
    except ShardTooBig as exc:
        fit = int(count * args.max_mb * 1e6 / exc.size * 0.98)
        raise UsageError(f"{out}: not written: {count} shapes of {args.points} points would take "
                         f"{exc.size / 1e6:.1f} MB, over --max-mb {args.max_mb:g}; about {fit} shapes fit "
                         f"(--count {fit}), or pass fewer --points") from None
    except FileExistsError as exc:
        raise UsageError(str(exc)) from None
    print(f"{out}: {count} shapes of up to {args.points} points, {size / 1e6:.1f} MB")
    return 0
