"""CPU speed of the JAX backend per width: compile times, ``predict`` after compilation, a train step.

    python benchmarks/jax_speed.py [--widths 32] [--resolution 32] [--points 32768]
                                   [--repeats 5] [--compare-torch] [--parity] [--threads auto]
                                   [--kernels]

Same protocol as ``benchmarks/model_speed.py`` (same synthetic part, whose cloud and curves it
imports from there): ``predict`` is end to end (normalisation, kNN, pooling indices, masks,
network, conversion to a NerveGrid) with the orientation / point decoders on the GT occupied
cubes (what a trained network passes them), split into input preparation and network time;
``worst`` decodes every M_o cube. ``compile`` is the first call minus the median of the later
ones (tracing + XLA compilation for that configuration and bucket sizes), for predict (all
three jit functions) and for the train step. ``--compare-torch`` times the torch backend's
predict and train step in the same process, so both columns see the same (shared) machine.
``--parity`` also trains a torch model 5 steps on the part, loads its weights file in JAX and
prints the largest differences of the outputs (on every M_o cube) and of the occupied cubes.
``--threads N`` sets both backends' network threads as the commands' option does.
``--kernels`` times one 3x3x3 convolution layer (r^3 x width, in and out) and its gradients,
the backend's own filter gradient against XLA's autodiff of the plain form, interleaved.
Times are medians of wall-clock runs; ``CPU s`` is the median process CPU time of predict
(all threads; steadier than wall time on a shared machine).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from model_speed import median, synthetic_part  # noqa: E402  (median: wall, CPU, fastest)

from nervecore.network import ModelConfig, create_model, outputs_to_grid, prepare_inputs  # noqa: E402


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def parity(shape, resolution: int, width: int, path: Path) -> str:
    """Max |torch - JAX| of the outputs for one torch weights file loaded in both backends."""
    from nervecore.network import load_model

    tm = create_model("torch", resolution=resolution, width=width)
    tm.fit([shape] * 5)
    tm.save(path)
    jm = load_model("jax", weights=path)
    x = prepare_inputs(shape.points, tm.config)
    ot, oj = tm.predict_inputs(x, x.mask_o), jm.predict_inputs(x, x.mask_o)
    diff = {f: float(np.abs(getattr(ot, f) - getattr(oj, f)).max()) for f in ("occupancy_prob", "orientation_prob", "points")}
    gt, gj = tm.predict(shape.points), jm.predict(shape.points)
    same = np.array_equal(gt.occupancy, gj.occupancy) and np.array_equal(gt.orientation, gj.orientation)
    # A 5-step network may occupy few cubes at 0.5: also compare decisions at other thresholds.
    pt, pj = ot.occupancy_prob[x.mask_o], oj.occupancy_prob[x.mask_o]
    flips = sum(int(np.count_nonzero((pt >= t) != (pj >= t))) for t in np.linspace(0.1, 0.9, 9))
    return (f"parity width {width}: max |torch - jax| occupancy_prob {diff['occupancy_prob']:.1e}, orientation_prob "
            f"{diff['orientation_prob']:.1e}, points (cube-local) {diff['points']:.1e} on {int(x.mask_o.sum())} M_o cubes; "
            f"occupied cubes {int(gt.occupancy.sum())} vs {int(gj.occupancy.sum())}, identical grids: {same}; "
            f"occupancy decisions differing at thresholds 0.1..0.9: {flips}")


def kernels(resolution: int, widths, repeats: int) -> None:
    """One convolution layer's forward pass, input gradient and filter gradient (the backend's
    scan and XLA's autodiff of the plain three-2D-convolution form), interleaved."""
    import jax
    import jax.numpy as jnp
    from nervecore_jax import network

    print(f"\n## One 3x3x3 convolution layer at {resolution}^3, ms (median of {repeats} interleaved; wall / CPU)")
    print("| width | forward | input gradient | filter gradient | XLA's filter gradient | XLA / own |")
    print("|---|---|---|---|---|---|")
    for width in widths:
        rng = np.random.default_rng(0)
        g = jnp.asarray(rng.normal(size=(resolution,) * 3 + (width,)), jnp.float32)
        dy = jnp.asarray(rng.normal(size=(resolution,) * 3 + (width,)), jnp.float32)
        w = jnp.asarray(rng.normal(size=(3, 3, 3, width, width)) * 0.05, jnp.float32)
        plain = lambda g, w: network._conv2d_sum(g, w)  # noqa: E731
        fns = {
            "forward": (jax.jit(plain), (g, w)),
            "input": (jax.jit(lambda dy, w: plain(dy, jnp.flip(w, (0, 1, 2)).swapaxes(3, 4))), (dy, w)),
            "filter": (jax.jit(network.conv_weight_grad), (g, dy)),
            "xla": (jax.jit(lambda g, dy: jax.vjp(lambda w: plain(g, w), w)[1](dy)[0]), (g, dy)),
        }
        times = {k: ([], []) for k in fns}
        for f, a in fns.values():
            jax.block_until_ready(f(*a))
        for _ in range(repeats):
            for k, (f, a) in fns.items():
                t0, c0 = time.perf_counter(), time.process_time()
                jax.block_until_ready(f(*a))
                times[k][0].append(time.perf_counter() - t0)
                times[k][1].append(time.process_time() - c0)
        med = {k: (float(np.median(v[0])) * 1e3, float(np.median(v[1])) * 1e3) for k, v in times.items()}
        cell = lambda k: f"{med[k][0]:.1f} / {med[k][1]:.1f}"  # noqa: E731
        print(f"| {width} | {cell('forward')} | {cell('input')} | {cell('filter')} | {cell('xla')} | "
              f"{med['xla'][1] / med['filter'][1]:.2f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=int, nargs="+", default=[ModelConfig().width])
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--train-repeats", type=int, default=3)
    ap.add_argument("--compare-torch", action="store_true")
    ap.add_argument("--parity", action="store_true")
    ap.add_argument("--kernels", action="store_true", help="also time one convolution layer and its gradients")
    ap.add_argument("--threads", default="auto", help="network threads of both backends (as the commands' --threads)")
    args = ap.parse_args()
    from nervecore.threads import set_threads

    set_threads(args.threads)  # before JAX is imported: XLA reads its thread flags once

    shape = synthetic_part(args.points)
    import jax

    jax.block_until_ready(jax.numpy.ones(3) + 1)  # backend start-up, not part of any compile time
    print(f"JAX {jax.__version__} on {jax.devices()[0].platform}, resolution {args.resolution}, {args.points} points, "
          f"median of {args.repeats} (train: {args.train_repeats}), default width {ModelConfig().width}")
    head = (f"{'width':>5} {'compile s':>9} {'predict s':>9} {'CPU s':>6} {'inputs s':>8} {'network s':>9} {'M_e':>5} {'worst s':>7} "
            f"{'M_o':>5} {'train compile s':>15} {'train step s':>12}")
    if args.compare_torch:
        head += f" {'torch predict s':>15} {'torch train s':>13}"
    print(head)
    for width in args.widths:
        model = create_model("jax", resolution=args.resolution, width=width)
        inputs, targets = model.prepare(shape)
        threshold = model.config.threshold

        def predict(m, mask_e):
            x = prepare_inputs(shape.points, m.config)
            return outputs_to_grid(m.predict_inputs(x, mask_e), x, threshold)

        cold = timed(lambda: predict(model, targets.mask_e))
        t_pred, c_pred, _ = median(lambda: predict(model, targets.mask_e), args.repeats)
        predict(model, inputs.mask_o)  # compiles the decoders for the M_o bucket
        t_worst = median(lambda: predict(model, inputs.mask_o), args.repeats)[0]
        t_in = median(lambda: prepare_inputs(shape.points, model.config), args.repeats)[0]
        t_net = median(lambda: model.predict_inputs(inputs, targets.mask_e), args.repeats)[0]
        cold_train = timed(lambda: model._train_step(inputs, targets))
        t_train = median(lambda: model._train_step(inputs, targets), args.train_repeats)[0]
        row = (f"{width:>5} {cold - t_pred:>9.2f} {t_pred:>9.3f} {c_pred:>6.3f} {t_in:>8.3f} {t_net:>9.3f} {int(targets.mask_e.sum()):>5} "
               f"{t_worst:>7.3f} {int(inputs.mask_o.sum()):>5} {cold_train - t_train:>15.2f} {t_train:>12.3f}")
        if args.compare_torch:
            tm = create_model("torch", resolution=args.resolution, width=width)
            predict(tm, targets.mask_e)
            tp = median(lambda: predict(tm, targets.mask_e), args.repeats)[0]
            tm._train_step(inputs, targets)
            tt = median(lambda: tm._train_step(inputs, targets), args.train_repeats)[0]
            row += f" {tp:>15.3f} {tt:>13.3f}"
        print(row, flush=True)
    if args.kernels:
        kernels(args.resolution, args.widths, max(args.repeats, 5))
    if args.parity:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            for width in args.widths:
                print(parity(shape, args.resolution, width, Path(tmp) / f"w{width}.npz"), flush=True)


if __name__ == "__main__":
    main()
