"""Cost and benefit of test-time symmetry averaging (``Model.predict(points, tta=K)``).

    python benchmarks/tta.py [--data ../shared/data/abc-dev] [--tta 1 4 8] [--backend torch]
                             [--weights FILE]

For each K: the median wall-clock and process-CPU seconds of ``predict`` per shape (normalisation,
kNN, K network passes, averaging, conversion to a NerveGrid; on a shared machine the CPU time is
the steadier of the two) and the dev-set scores of
:func:`nervecore.evaluation.evaluate` with ``network_predictor(model, tta=K)``: PWL and
parametric CD / HD, means and medians over the shapes that produced output, plus R_o / P_o and
the failures. Uses the packaged model unless ``--weights`` is given. The dev set lives in the
workspace's shared folder; without it the script says so and exits.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import nervecore
from nervecore.evaluation import evaluate, load_shapes, network_predictor, summarise

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO / ".." / "shared" / "data" / "abc-dev"


def timed(predict, seconds: list, cpu: list):
    def run(points, curves):
        t0, c0 = time.perf_counter(), time.process_time()
        grid = predict(points, curves)
        seconds.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        return grid

    return run


def nan_median(scores, field: str) -> float:
    vals = np.array([getattr(s, field) for s in scores if not s.failed], dtype=np.float64)
    return float(np.nanmedian(vals)) if np.isfinite(vals).any() else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of dev-set .npz shapes")
    ap.add_argument("--tta", type=int, nargs="+", default=[1, 4, 8], help="values of K (default: 1 4 8)")
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--weights", type=Path, help="weights file (default: the packaged model)")
    args = ap.parse_args(argv)

    data = args.data.resolve()
    if not data.is_dir() or not any(data.glob("*.npz")):
        print(f"skipped: no ABC dev set at {data} (pass --data DIR)")
        return 0
    shapes = load_shapes(data)
    model = nervecore.load_model(args.backend, args.weights)
    try:
        import torch

        threads = f", torch threads {torch.get_num_threads()}" if args.backend == "torch" else ""
    except ImportError:
        threads = ""
    print(f"{len(shapes)} shapes from {data}; {args.backend} model r={model.resolution} "
          f"width={model.config.width}{threads}")

    head = ["K", "predict s (median)", "predict CPU s (median)", "fail", "R_o", "P_o", "PWL CD", "PWL CD med", "PWL HD", "PWL HD med",
            "param CD", "param CD med", "param HD", "param HD med"]
    rows = []
    for k in args.tta:
        seconds: list = []
        cpu: list = []
        scores = evaluate(shapes, timed(network_predictor(model, tta=k), seconds, cpu), resolution=model.resolution)
        s = summarise(scores)
        rows.append([
            str(k), f"{np.median(seconds):.3f}", f"{np.median(cpu):.3f}", str(len(s["failures"])), f"{s['R_o']:.3f}", f"{s['P_o']:.3f}",
            f"{s['pwl_cd']:.5f}", f"{s['pwl_cd_median']:.5f}", f"{s['pwl_hd']:.4f}", f"{nan_median(scores, 'pwl_hd'):.4f}",
            f"{s['param_cd']:.5f}", f"{s['param_cd_median']:.5f}", f"{s['param_hd']:.4f}",
            f"{nan_median(scores, 'param_hd'):.4f}",
        ])
        print(f"  K={k} done ({sum(seconds):.1f} s of predict)", file=sys.stderr, flush=True)
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
