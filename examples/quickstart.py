"""Quick start: point cloud -> feature curves with the packaged model, on the built-in example
part (no files, no downloads).

    python examples/quickstart.py [--backend torch|jax] [--out DIR]

Writes DIR/plate.json (nervecore.curves: PWL + parametric curves), DIR/plate.html (an
interactive viewer) and DIR/plate.png, and prints the curves it found.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import nervecore
from nervecore.metrics import curve_distances, resample_curves
from nervecore.samples import plate_with_hole


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--out", type=Path, default=Path("quickstart-out"))
    args = ap.parse_args()

    part = plate_with_hole(n_points=32768, seed=0)  # a plate with a hole: 12 lines, 2 circles
    result = nervecore.extract(part.points, backend=args.backend)
    for curve in result.curves:
        print(f"{curve.kind:8s} length {curve.length:.3f}")
    gt = resample_curves(part.curves, 0.01)
    if result.curves:
        from nervecore.evaluation import curve_points

        cd, hd = curve_distances(curve_points(result.curves), gt)
        print(f"{len(result.curves)} curves; against the true edges CD {cd:.5f}, HD {hd:.4f}")
    print("timings:", {k: f"{v * 1e3:.0f} ms" for k, v in result.timings.items()})
    args.out.mkdir(parents=True, exist_ok=True)
    result.save(args.out / "plate.json")
    result.plot(args.out / "plate.html", points=part.points, title="plate with a hole")
    result.plot(args.out / "plate.png", points=part.points, title="plate with a hole")
    print(f"wrote {args.out}/plate.json, plate.html, plate.png")


if __name__ == "__main__":
    main()
