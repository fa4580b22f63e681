"""A small training run from scratch: synthetic CAD parts (OpenCascade, `pip install
"nervecore[cad]"`), a narrow network, a few epochs, then a prediction scored with the paper's
metrics. Minutes on a laptop CPU; the packaged model was trained the same way, longer.

    python examples/train_small.py [--backend torch|jax] [--shapes 40] [--epochs 3] [--out runs/small]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import nervecore
from nervecore.data import Dataset, ScanVariation, build, synthetic_shape
from nervecore.evaluation import evaluate, gt_predictor, network_predictor, summarise


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--shapes", type=int, default=40)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--out", type=Path, default=Path("runs/small"))
    args = ap.parse_args()

    data = args.out / "data"
    build("synthetic", data, count=args.shapes, seed=0, workers=1)  # resumable: reruns skip done shapes
    train = Dataset(data, resolution=None, augment=ScanVariation(resolution=32), seed=0)
    model = nervecore.create_model(args.backend, resolution=32, width=args.width, seed=0)
    for epoch in range(args.epochs):
        loss = model.fit(train, epochs=1)[0]
        print(f"epoch {epoch + 1}: mean loss {loss:.4f}")
    model.save(args.out / "model.npz")

    # Score on parts the network has not seen (other seeds), and on their GT grids for reference.
    test = [synthetic_shape(10_000 + i) for i in range(5)]
    for label, predict in (("network", network_predictor(model)), ("GT grids", gt_predictor(32))):
        s = summarise(evaluate(test, predict, resolution=32))
        print(f"{label:9s} R_o {s['R_o']:.3f} P_o {s['P_o']:.3f} PWL CD {s['pwl_cd']:.5f} HD {s['pwl_hd']:.4f} "
              f"param CD {s['param_cd']:.5f} HD {s['param_hd']:.4f} failures {len(s['failures'])}")
    print(f"weights: {args.out / 'model.npz'} (nervecore extract PART --weights {args.out / 'model.npz'})")


if __name__ == "__main__":
    main()
