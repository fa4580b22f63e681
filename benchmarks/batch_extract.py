"""Batch extraction against one CLI call per file (#13): seconds per file on the dev set's clouds.

    python benchmarks/batch_extract.py [--data ../shared/data/abc-dev] [--limit N] [--scheduler local:2]

Runs, each as a fresh process exactly as a user would: ``nervecore extract FILE -o ...`` once per
file, then ``nervecore extract FILES... --out-dir DIR`` once (the model loaded once), and with
``--scheduler`` the same batch over a Dask cluster. Checks that every way wrote the same curves
and prints a Markdown table (wall-clock seconds, whole runs, start-up included). Exits 0 with a
note when the data folder is absent.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(args, env) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "nervecore", "extract", *map(str, args), "-q"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def _curves(folder: Path) -> dict:
    return {p.name: json.loads(p.read_text())["curves"] for p in sorted(folder.glob("*.json"))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=REPO / ".." / "shared" / "data" / "abc-dev")
    ap.add_argument("--limit", type=int, default=None, help="only the first N clouds")
    ap.add_argument("--scheduler", default=None, help="also time the batch on this Dask cluster (e.g. local:2)")
    ap.add_argument("--backend", default="numpy")
    args = ap.parse_args()
    files = sorted(args.data.glob("*.npz"))[: args.limit]
    if not files:
        print(f"no clouds in {args.data}: nothing to time (pass --data DIR of .npz files with a 'points' array)")
        return 0
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "backends"),
                                                        os.environ.get("PYTHONPATH", "")]))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "single").mkdir()
        t = sum(_run([f, "-o", tmp / "single" / f"{f.name}.curves.json", "--backend", args.backend], env) for f in files)
        rows.append(("one CLI call per file", t))
        rows.append(("one batch call (--out-dir)", _run([*files, "--out-dir", tmp / "batch", "--backend", args.backend], env)))
        same = _curves(tmp / "single") == _curves(tmp / "batch")
        if args.scheduler:
            rows.append((f"batch, --scheduler {args.scheduler}", _run([*files, "--out-dir", tmp / "dask", "--scheduler",
                                                                     args.scheduler, "--backend", args.backend], env)))
            same = same and _curves(tmp / "dask") == _curves(tmp / "single")
    print(f"{len(files)} clouds from {args.data}, backend {args.backend}, {os.cpu_count()} CPUs; "
          f"the same curves every way: {'yes' if same else 'NO'}\n")
    print("| how | seconds in all | seconds per file |\n| --- | --- | --- |")
    for name, t in rows:
        print(f"| {name} | {t:.1f} | {t / len(files):.2f} |")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
