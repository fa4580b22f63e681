"""Scaling-out figures (#13): training samples/s per rank count and batch size, and dataset-build
shapes/s per Dask worker count. Prints two Markdown tables.

Training: ``nervecore train`` for one epoch over the first ``--samples`` shapes of ``--data``
(torch, ``--width``, ``--resolution``; ranks > 1 through ``--devices``, i.e. torchrun with gloo);
samples/s = samples / the epoch's seconds in log.jsonl (start-up, compilation of nothing, and the
launcher not counted). Build: ``dataset build --source synthetic`` of ``--build-count`` parts at
``--points`` on a ``LocalCluster`` of 1 and 2 workers; shapes/s over the build call (cluster
start-up not counted).

    python benchmarks/scale_throughput.py --data /work/data/synth1500 --out /tmp/scale
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def train_rate(data: Path, out: Path, ranks: int, batch: int, args) -> float:
    run = out / f"train-r{ranks}-b{batch}"
    if not (run / "log.jsonl").is_file():
        subprocess.run([sys.executable, "-m", "nervecore", "train", "--data", str(data), "--out", str(run),
                        "--epochs", "1", "--batch-size", str(batch), "--devices", str(ranks), "--width",
                        str(args.width), "--resolution", str(args.resolution), "--val", "none", "--quiet",
                        "--threads", "1"], check=True, stdout=subprocess.DEVNULL)
    row = json.loads((run / "log.jsonl").read_text().splitlines()[0])
    return args.samples / row["seconds"]


def build_rate(out: Path, workers: int, args) -> float:
    from nervecore.cluster import dask_client
    from nervecore.data.dataset import build, dask_mapper

    folder = out / f"build-w{workers}"
    with dask_client(f"local:{workers}") as client:
        client.run(lambda: __import__("nervecore.data.synthetic"))  # imports (OCP) before the clock
        t0 = time.perf_counter()
        report = build("synthetic", folder, count=args.build_count, n_points=args.points, seed=args.seed,
                       progress=False, mapper=dask_mapper(client))
        dt = time.perf_counter() - t0
    return len(report.built) / dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="a built data set (the first --samples shapes are used)")
    ap.add_argument("--out", type=Path, required=True, help="scratch folder")
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--build-count", dest="build_count", type=int, default=16)
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--seed", type=int, default=5000000)
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-build", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    subset = args.out / "data"
    subset.mkdir(parents=True, exist_ok=True)
    for f in sorted(args.data.glob("*.npz"))[: args.samples]:
        if not (subset / f.name).exists():
            (subset / f.name).symlink_to(f.resolve())
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the start")
    if not args.skip_train:
        print(f"\n### training samples/s (torch, CPU, width {args.width}, {args.resolution}^3, "
              f"{args.samples} samples, one thread per rank)\n")
        print("| ranks | " + " | ".join(f"batch {b}" for b in args.batches) + " |")
        print("|---|" + "---|" * len(args.batches))
        for ranks in args.ranks:
            rates = [train_rate(subset, args.out, ranks, b, args) for b in args.batches]
            print(f"| {ranks} | " + " | ".join(f"{r:.2f}" for r in rates) + " |", flush=True)
    if not args.skip_build:
        print(f"\n### dataset build shapes/s (synthetic, {args.build_count} parts at {args.points} points, "
              "Dask LocalCluster)\n")
        print("| workers | shapes/s |")
        print("|---|---|")
        for w in (1, 2):
            print(f"| {w} | {build_rate(args.out, w, args):.2f} |", flush=True)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
