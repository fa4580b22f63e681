"""Does a larger batch lose accuracy at an equal number of samples seen? (#13, the LR rule)

Trains the same small model on the first ``--parts`` shapes of a built synthetic set for
``--epochs`` epochs (equal samples seen) at batch 1 (``--lr``) and at batch ``--batch`` with the
square-root rule (lr * sqrt(B), no warm-up) and the linear rule (lr * B, ``--warmup`` steps), then
scores each on the first ``--limit`` shapes of a held-out folder with
``benchmarks/synthetic_split.py`` (32768 points, no noise) and prints one Markdown table.

    python benchmarks/batch_lr_check.py --train /work/data/synth1500 --val /work/data/val330 \
        --parts 256 --epochs 2 --limit 30 --out /tmp/lrcheck
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--val", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True, help="scratch folder (runs, the training subset)")
    ap.add_argument("--parts", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--limit", type=int, default=30)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--width", type=int, default=16)
    args = ap.parse_args()

    subset = args.out / "train"
    subset.mkdir(parents=True, exist_ok=True)
    files = sorted(p for p in args.train.glob("*.npz"))[: args.parts]
    for f in files:
        link = subset / f.name
        if not link.exists():
            link.symlink_to(f.resolve())
    b = args.batch
    runs = [("batch 1", 1, args.lr, 0), (f"batch {b}, sqrt rule", b, args.lr * math.sqrt(b), 0),
            (f"batch {b}, linear rule + warm-up {args.warmup}", b, args.lr * b, args.warmup)]
    rows = []
    for label, batch, lr, warmup in runs:
        run = args.out / f"b{batch}-lr{lr:.2g}-w{warmup}"
        t0 = time.perf_counter()
        if not (run / "model.npz").is_file():
            subprocess.run([sys.executable, "-m", "nervecore", "train", "--data", str(subset), "--out", str(run),
                            "--epochs", str(args.epochs), "--batch-size", str(batch), "--lr", f"{lr:g}",
                            "--warmup", str(warmup), "--resolution", str(args.resolution), "--width",
                            str(args.width), "--val", "none", "--quiet", "--seed", "0"], check=True)
        train_s = time.perf_counter() - t0
        js = run / "score.json"
        if not js.is_file():
            subprocess.run([sys.executable, str(ROOT / "benchmarks" / "synthetic_split.py"), "--data", str(args.val),
                            "--weights", str(run / "model.npz"), "--points", "32768", "--noise",
                            "--limit", str(args.limit), "--dev", str(args.out / "no-dev"), "--json", str(js)],
                           check=True, stdout=subprocess.DEVNULL)
        doc = json.loads(js.read_text())
        log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
        rows.append((label, batch, lr, warmup, log[-1]["loss"], doc, train_s))
    print("| run | batch | lr | warm-up | last-epoch loss | R_o | P_o | PWL CD | param CD | inst F1 | failed | train s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, batch, lr, warmup, loss, doc, secs in rows:
        s = _all(doc)
        print(f"| {label} | {batch} | {lr:.3g} | {warmup} | {loss:.4f} | {_f(s, 'R_o')} | {_f(s, 'P_o')} "
              f"| {_f(s, 'pwl_cd')} | {_f(s, 'param_cd')} | {_f(s, 'inst_f1')} | {len(s.get('failures', []))} "
              f"| {secs:.0f} |")
    return 0


def _all(doc) -> dict:
    """The 'all' row of the first (only) setting of a synthetic_split --json file."""
    return doc["settings"][0]["rows"].get("all", {})


def _f(d: dict, key: str) -> str:
    v = d.get(key)
    return f"{v:.4g}" if isinstance(v, (int, float)) else "n/a"


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
