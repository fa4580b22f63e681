"""CPU speed of the NerVE network per width: ``predict`` of one cloud and one training step.

    python benchmarks/model_speed.py [--backend torch] [--widths 16 24 32 48 64 96 128]
                                     [--resolution 32] [--points 32768] [--repeats 5] [--device cuda]

The cloud is a synthetic part (a box with a through hole, surface samples; its 12 box edges and
2 circles as curves), so no dev data is needed. ``predict`` is timed end to end (normalisation,
kNN, pooling indices, masks, network, conversion to a NerveGrid) with the orientation and
point decoders run on the GT occupied cubes (``M_e``, what a trained network passes them), and
split into input preparation and network time; ``worst`` runs them on every M_o cube (an
untrained network's upper bound).
A train step (forward, masked losses, backward, Adam) is timed on prepared inputs. Times are
medians of wall-clock runs; ``min`` is the fastest predict and ``cpu`` the process CPU time
(all threads); the torch thread count is shown. On a shared machine the medians carry other
processes' load: compare ``min`` and ``cpu`` too.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from nervecore.network import create_model, outputs_to_grid, prepare_inputs


@dataclass
class Shape:
    points: np.ndarray
    curves: list


def synthetic_part(n: int, seed: int = 0) -> Shape:
    """A 2 x 1 x 1 box with a vertical hole of radius 0.3: surface samples and sharp curves."""
    rng = np.random.default_rng(seed)
    lo, hi, rad, c = np.zeros(3), np.array([2.0, 1.0, 1.0]), 0.3, np.array([1.0, 0.5])
    pts = []
    while sum(len(p) for p in pts) < n:
        p = rng.uniform(lo, hi, (n, 3))
        axis = rng.integers(0, 3, n)
        side = rng.integers(0, 2, n)
        p[np.arange(n), axis] = np.where(side, hi[axis], lo[axis])
        keep = ~((axis == 2) & (np.linalg.norm(p[:, :2] - c, axis=1) < rad))
        pts.append(p[keep])
    n_wall = n // 10
    t = rng.uniform(0, 2 * np.pi, n_wall)
    wall = np.stack([c[0] + rad * np.cos(t), c[1] + rad * np.sin(t), rng.uniform(0, 1, n_wall)], axis=1)
    # (Before 2026-12-24 the faces filled all n points and the wall was cut off: the hole was a
    # flat face's open boundary, which no closed solid has.)
    points = np.concatenate([np.concatenate(pts)[: n - n_wall], wall])
    corners = np.array([[x, y, z] for x in (0, 2) for y in (0, 1) for z in (0, 1)], dtype=float)
    curves = [
        np.linspace(corners[i], corners[j], 32)
        for i in range(8)
        for j in range(i + 1, 8)
        if np.count_nonzero(corners[i] != corners[j]) == 1
    ]
    s = np.linspace(0, 2 * np.pi, 65)
    for z in (0.0, 1.0):
        curves.append(np.stack([c[0] + rad * np.cos(s), c[1] + rad * np.sin(s), np.full_like(s, z)], axis=1))
        curves[-1][-1] = curves[-1][0]
    return Shape(points, curves)


def median(fn, repeats: int) -> tuple:
    """Median wall-clock, median CPU (process, all threads) and fastest wall-clock seconds of
    ``repeats`` calls; on a shared machine the fastest run is the least disturbed one."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu)), float(np.min(wall))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--widths", type=int, nargs="+", default=[16, 24, 32, 48, 64, 96, 128])
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--train-repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's choice)")
    ap.add_argument("--device", default=None, help="torch device, e.g. cuda (default: the CPU)")
    args = ap.parse_args()

    shape = synthetic_part(args.points)
    threads = ""
    if args.backend == "torch":
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        threads = f", torch threads {torch.get_num_threads()}, device {args.device or 'cpu'}"
    print(f"backend {args.backend}, resolution {args.resolution}, {args.points} points, "
          f"median of {args.repeats} (train: {args.train_repeats}){threads}")
    print(f"{'width':>5} {'params':>8} | {'predict s':>9} {'min s':>6} {'cpu s':>6} | {'inputs s':>8} {'network s':>9} {'M_e':>4} | "
          f"{'worst s':>7} {'M_o':>5} | {'train step s':>12} {'cpu s':>6}")
    for width in args.widths:
        model = create_model(args.backend, resolution=args.resolution, width=width)
        if args.device:
            model.to(args.device)
        params = sum(w.size for w in model.get_weights().values())
        inputs, targets = model.prepare(shape)
        threshold = model.config.threshold

        def predict(mask_e):
            x = prepare_inputs(shape.points, model.config)
            return outputs_to_grid(model.predict_inputs(x, mask_e), x, threshold)

        predict(targets.mask_e)  # warm-up (allocations, lazy init)
        t_pred = median(lambda: predict(targets.mask_e), args.repeats)
        t_worst = median(lambda: predict(inputs.mask_o), args.repeats)
        t_in = median(lambda: prepare_inputs(shape.points, model.config), args.repeats)
        t_net = median(lambda: model.predict_inputs(inputs, targets.mask_e), args.repeats)
        model._train_step(inputs, targets)  # warm-up
        t_train = median(lambda: model._train_step(inputs, targets), args.train_repeats)
        print(f"{width:>5} {params:>8} | {t_pred[0]:>9.3f} {t_pred[2]:>6.3f} {t_pred[1]:>6.3f} | {t_in[0]:>8.3f} {t_net[0]:>9.3f} "
              f"{int(targets.mask_e.sum()):>4} | {t_worst[0]:>7.3f} {int(inputs.mask_o.sum()):>5} | "
              f"{t_train[0]:>12.3f} {t_train[1]:>6.3f}", flush=True)


if __name__ == "__main__":
    main()
