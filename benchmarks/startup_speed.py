"""Where users wait: the CLI per file, training throughput, threads, and big clouds.

    python benchmarks/startup_speed.py [--sections cli train ratios threads big] [--baseline DIR]
                                       [--file FILE.xyz] [--repeats 5] [--spin 0]

Every figure is an A/B measured in this one run, the variants interleaved (A, B, A, B, ...), so
both see the same machine; on a shared machine read the ratios, and the CPU seconds (process
time, all threads) next to the wall ones. Sections:

- ``cli``: ``nervecore extract FILE -o out.json`` (default weights, torch, test-time augmentation
  off) end to end, one fresh process per run, and its split: interpreter start, imports
  (nervecore, the pipeline, the reader), read, ``load_model``, ``predict``, post-processing
  (``from_grid``), write. ``--baseline DIR``: the same for another source tree (e.g. ``git
  worktree add /tmp/base <commit>``), run with ``PYTHONPATH=DIR:DIR/backends``.
- ``train``: samples/s of ``Model.fit`` (epochs of 4 synthetic 32768-point parts; the input
  policy thins them to ~20k points) for torch (fast encoder), torch (``reference=True``, the
  plain autograd form) and JAX, interleaved per epoch; one thread each.
- ``workers``: steady-state ``Model.fit`` samples/s of the two torch forms with the input
  preparation in this process and in ``--workers`` processes ahead of the step (``nervecore
  train --workers N``).
- ``ratios``: torch / JAX time of one training step and one forward pass on the same inputs.
- ``threads``: torch step and forward with 1 and 2 intra-op threads (``--spin N`` starts N
  busy processes for the duration: "busy" on an otherwise idle machine).
- ``big``: ``predict`` (packaged weights, with their input policy) at 4k / 32k / 262k / 1M points: wall,
  CPU and peak RSS,
  each size and backend (``--backends``) in a fresh process (``--baseline``: the other tree's torch).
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

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

_SPLIT = r"""
import json, sys, time
t0 = time.perf_counter()
import nervecore
from nervecore.cli import build_parser
from nervecore.data import read_points
from nervecore.pipeline import extract, from_grid
backend = build_parser().parse_args(["extract", sys.argv[1]]).backend  # the command's default
try:
    from nervecore.threads import set_threads
    set_threads("auto")   # what the extract command does
except ImportError:
    pass
t1 = time.perf_counter()
points = read_points(sys.argv[1])
t2 = time.perf_counter()
model = nervecore.load_model(backend)
t3 = time.perf_counter()
grid = model.predict(points)
t4 = time.perf_counter()
result = from_grid(grid)
t5 = time.perf_counter()
result.save(sys.argv[2])
t6 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "read": t2 - t1, "load": t3 - t2, "predict": t4 - t3,
                  "pipeline": t5 - t4, "write": t6 - t5, "cpu": time.process_time(), "backend": backend}))
"""

_BIG = r"""
import json, sys, time
import numpy as np

def hwm_mb():  # this process's peak RSS (VmHWM; ru_maxrss would carry the parent's over exec)
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmHWM")) / 1024

import nervecore
try:
    from nervecore.threads import set_threads
    set_threads("auto")
except ImportError:
    pass
pts = np.load(sys.argv[1])
model = nervecore.load_model(sys.argv[2])
base = hwm_mb()
c0, t0 = time.process_time(), time.perf_counter()
model.predict(pts)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                  "peak_mb": hwm_mb(), "base_mb": base}))
"""


def _env(tree: Path | None) -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", env.get("OMP_NUM_THREADS", ""))
    if not env["OMP_NUM_THREADS"]:
        env.pop("OMP_NUM_THREADS")
    if tree is not None:
        env["PYTHONPATH"] = f"{tree}{os.pathsep}{tree / 'backends'}"
    return env


def _run(cmd, tree: Path | None) -> tuple:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(tree), cwd=str(tree or ROOT))
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{out.stderr[-2000:]}")
    return wall, out.stdout


def _variants(args) -> list:
    v = [("this tree", None)]
    if args.baseline:
        v.insert(0, ("baseline", Path(args.baseline).resolve()))
    return v


def _median(rows, key):
    return float(np.median([r[key] for r in rows]))


def _load() -> str:
    try:
        return "load average %.1f %.1f %.1f" % os.getloadavg()
    except OSError:  # pragma: no cover
        return "load average n/a"


# ---------------------------------------------------------------------- sections
def section_cli(args) -> None:
    src = Path(args.file) if args.file else _default_file()
    tmp = Path(tempfile.mkdtemp(prefix="nervecore-cli-"))
    rows = {name: {"cli": [], "split": []} for name, _ in _variants(args)}
    print(f"\n## CLI: nervecore extract {src.name} -o out.json ({_count_lines(src)} points), "
          f"median of {args.repeats}, interleaved; {_load()}")
    for rep in range(args.repeats):
        for name, tree in _variants(args):
            out = tmp / f"{rep}-{name.replace(' ', '_')}.json"
            cli = [sys.executable, "-c", "import sys; from nervecore.cli import main; sys.exit(main())",
                   "extract", str(src), "-o", str(out), "--force"]
            wall, _ = _run(cli, tree)
            rows[name]["cli"].append({"wall": wall})
            wall, stdout = _run([sys.executable, "-c", _SPLIT, str(src), str(tmp / "split.json")], tree)
            d = json.loads(stdout.strip().splitlines()[-1])
            d["start"] = wall - sum(d[k] for k in ("import", "read", "load", "predict", "pipeline", "write"))
            d["wall"] = wall
            rows[name]["split"].append(d)
    keys = ("start", "import", "read", "load", "predict", "pipeline", "write")
    print("| tree (backend) | CLI wall s | split wall s | cpu s | " + " | ".join(keys) + " |")
    print("|---|---|---|---|" + "---|" * len(keys))
    for name, r in rows.items():
        s = r["split"]
        print(f"| {name} ({s[0]['backend']}) | {_median(r['cli'], 'wall'):.2f} | {_median(s, 'wall'):.2f} | {_median(s, 'cpu'):.2f} | "
              + " | ".join(f"{_median(s, k):.3f}" for k in keys) + " |")
    if len(rows) == 2:
        (a, ra), (b, rb) = rows.items()
        print(f"CLI wall ratio {a} / {b}: {_median(ra['cli'], 'wall') / _median(rb['cli'], 'wall'):.2f}")


def _default_file() -> Path:
    dev = ROOT.parent / "shared" / "data" / "abc-dev"
    files = sorted(dev.glob("*.npz"))
    if not files:
        raise SystemExit("no --file and no ../shared/data/abc-dev/*.npz to make one from")
    with np.load(files[0]) as d:
        pts = d["points"]
    path = Path(tempfile.mkdtemp(prefix="nervecore-xyz-")) / f"{files[0].stem}.xyz"
    np.savetxt(path, pts, fmt="%.6f")
    return path


def _count_lines(path: Path) -> int:
    with open(path, "rb") as fh:
        return sum(1 for _ in fh)


def _shapes(n: int = 4, points: int = 32768):
    sys.path.insert(0, str(HERE))
    from model_speed import synthetic_part

    return [synthetic_part(points, seed=i) for i in range(n)]


def section_train(args) -> None:
    import torch

    from nervecore.network import create_model
    from nervecore.threads import set_threads

    set_threads(1)
    torch.set_num_threads(1)
    shapes = _shapes()
    models = _torch_models()
    try:
        models["jax"] = create_model("jax", seed=0)
    except ImportError as exc:
        print(f"(skipping jax: {exc})")
    for m in models.values():
        m.fit(shapes[:1])  # warm-up (JAX: compilation)
    wall = {n: [] for n in models}
    cpu = {n: [] for n in models}
    for _ in range(args.repeats):
        for name, m in models.items():
            t0, c0 = time.perf_counter(), time.process_time()
            m.fit(shapes)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    n = len(shapes)
    print(f"\n## Training: Model.fit samples/s (4 synthetic 32768-point parts per epoch, thinned by the input "
          f"policy to ~20k points; width 32, 32^3; one thread), median of {args.repeats} interleaved epochs; {_load()}")
    print("| backend | samples/s (wall) | samples/s (CPU time) |")
    print("|---|---|---|")
    for name in models:
        print(f"| {name} | {n / np.median(wall[name]):.2f} | {n / np.median(cpu[name]):.2f} |")
    if "torch reference" in models:
        print(f"torch fast / reference: {np.median(wall['torch reference']) / np.median(wall['torch']):.2f}x (wall), "
              f"{np.median(cpu['torch reference']) / np.median(cpu['torch']):.2f}x (CPU)")


def _step_and_forward(model, inputs, targets, repeats):
    model._train_step(inputs, targets)
    model._forward(inputs, targets.mask_e)
    out = {"step": [], "forward": [], "step_cpu": [], "forward_cpu": []}
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        model._train_step(inputs, targets)
        out["step"].append(time.perf_counter() - t0)
        out["step_cpu"].append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        model._forward(inputs, targets.mask_e)
        out["forward"].append(time.perf_counter() - t0)
        out["forward_cpu"].append(time.process_time() - c0)
    return out


def _torch_models():
    """The torch model with its fast encoder and with the plain autograd form, the same weights."""
    from nervecore.network import create_model
    from nervecore_torch.network import NerveNet

    fast = create_model("torch", seed=0)
    plain = create_model("torch", seed=0)
    plain.net = NerveNet(plain.config, reference=True)
    plain._layout = plain.net.named_layout()
    plain.set_weights(fast.get_weights())
    return {"torch": fast, "torch reference": plain}


def section_workers(args) -> None:
    """Steady-state Model.fit samples/s with the input preparation in this process (workers 0)
    and in ``--workers`` processes ahead of the step (the first 3 steps of each epoch, which
    include the workers' start-up, are left out)."""
    import torch

    from nervecore.threads import set_threads

    set_threads(1)
    torch.set_num_threads(1)
    shapes = _shapes(12)
    models = _torch_models()
    for m in models.values():
        m.fit(shapes[:1])  # warm-up
    counts = (0, args.workers)
    rate = {(n, w): [] for n in models for w in counts}
    for _ in range(args.repeats):
        for name, m in models.items():
            for w in counts:
                stamps: list = []
                m.fit(shapes, workers=w, progress=lambda *_: stamps.append(time.perf_counter()))
                rate[(name, w)].append((len(stamps) - 3) / (stamps[-1] - stamps[2]))
    print(f"\n## Training with input preparation in workers: Model.fit samples/s, steady state (steps 4-12 of "
          f"12 synthetic 32768-point parts per epoch; one torch thread), median of {args.repeats}; {_load()}")
    print("| encoder | workers 0 | workers " + str(args.workers) + " |")
    print("|---|---|---|")
    med = {k: float(np.median(v)) for k, v in rate.items()}
    for name in models:
        print(f"| {name} | {med[(name, 0)]:.2f} | {med[(name, args.workers)]:.2f} |")
    w = args.workers
    print(f"fast / reference: {med[('torch', 0)] / med[('torch reference', 0)]:.2f}x with workers 0, "
          f"{med[('torch', w)] / med[('torch reference', w)]:.2f}x with workers {w}; fast with workers {w} / "
          f"reference with workers 0: {med[('torch', w)] / med[('torch reference', 0)]:.2f}x")


def section_ratios(args) -> None:
    import torch

    from nervecore.network import create_model
    from nervecore.threads import set_threads

    set_threads(1)
    torch.set_num_threads(1)
    shape = _shapes(1)[0]
    tm = create_model("torch", seed=0)
    try:
        jm = create_model("jax", seed=0)
    except ImportError as exc:
        print(f"\n(no JAX: {exc})")
        return
    inputs, targets = tm.prepare(shape)
    res = {"torch": [], "jax": []}
    for _ in range(args.repeats):
        for name, m in (("torch", tm), ("jax", jm)):
            res[name].append(_step_and_forward(m, inputs, targets, 1))
    print(f"\n## torch / JAX on the same inputs ({inputs.num_points} points after the input policy; one thread), "
          f"median of {args.repeats} interleaved; {_load()}")
    print("| | torch s | JAX s | torch / JAX |")
    print("|---|---|---|---|")
    for key in ("step", "step_cpu", "forward", "forward_cpu"):
        a = float(np.median([r[key][0] for r in res["torch"]]))
        b = float(np.median([r[key][0] for r in res["jax"]]))
        print(f"| {key.replace('_cpu', ' (CPU)')} | {a:.3f} | {b:.3f} | {a / b:.2f} |")


def section_threads(args) -> None:
    import torch

    from nervecore.network import create_model
    from nervecore.threads import set_threads

    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.spin)]
    try:
        shape = _shapes(1)[0]
        m = create_model("torch", seed=0)
        inputs, targets = m.prepare(shape)
        res = {1: [], 2: []}
        for _ in range(args.repeats):
            for n in (1, 2):
                set_threads(n)
                res[n].append(_step_and_forward(m, inputs, targets, 1))
        set_threads("auto")
    finally:
        for p in spinners:
            p.kill()
    print(f"\n## torch threads ({args.spin} extra busy processes started; {_load()}), median of {args.repeats} interleaved")
    print("| threads | step s | forward s |")
    print("|---|---|---|")
    for n in (1, 2):
        print(f"| {n} | {np.median([r['step'][0] for r in res[n]]):.3f} | {np.median([r['forward'][0] for r in res[n]]):.3f} |")
    print(f"2 threads / 1 thread: step {np.median([r['step'][0] for r in res[2]]) / np.median([r['step'][0] for r in res[1]]):.2f}x, "
          f"forward {np.median([r['forward'][0] for r in res[2]]) / np.median([r['forward'][0] for r in res[1]]):.2f}x")


def section_big(args) -> None:
    sys.path.insert(0, str(HERE))
    from model_speed import synthetic_part

    tmp = Path(tempfile.mkdtemp(prefix="nervecore-big-"))
    sizes = args.sizes
    files = {}
    for n in sizes:
        files[n] = tmp / f"part_{n}.npy"
        np.save(files[n], synthetic_part(n, seed=1).points)
    rows = {}
    runs = [(name, tree, backend) for name, tree in _variants(args)
            for backend in (["torch"] if name == "baseline" else args.backends)]
    for _ in range(args.big_repeats):
        for n in sizes:
            for name, tree, backend in runs:
                _, stdout = _run([sys.executable, "-c", _BIG, str(files[n]), backend], tree)
                rows.setdefault((name, backend, n), []).append(json.loads(stdout.strip().splitlines()[-1]))
    print(f"\n## predict on big clouds (packaged weights with their input policy, thinning every cloud to about one "
          f"point per l/4 voxel before the kNN; synthetic part), one fresh process "
          f"each, median of {args.big_repeats}; {_load()}")
    print("| tree | backend | points | wall s | CPU s | peak RSS MB | RSS before predict MB |")
    print("|---|---|---|---|---|---|---|")
    for (name, backend, n), r in rows.items():
        print(f"| {name} | {backend} | {n} | {_median(r, 'wall'):.2f} | {_median(r, 'cpu'):.2f} | "
              f"{_median(r, 'peak_mb'):.0f} | {_median(r, 'base_mb'):.0f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", nargs="+", default=["cli", "train", "ratios", "threads", "big"],
                    choices=["cli", "train", "workers", "ratios", "threads", "big"])
    ap.add_argument("--baseline", help="another source tree to compare (cli, big)")
    ap.add_argument("--file", help="point cloud for the cli section (default: an .xyz of the first dev-set part)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--big-repeats", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs="+", default=[4096, 32768, 262144, 1048576])
    ap.add_argument("--workers", type=int, default=1, help="workers section: preparation processes (default 1)")
    ap.add_argument("--spin", type=int, default=0, help="threads section: start N busy processes meanwhile")
    ap.add_argument("--backends", nargs="+", default=["torch", "numpy"], help="big section: backends of this tree")
    args = ap.parse_args()
    print(f"# nervecore speed: {os.cpu_count()} CPUs; {_load()}")
    for name in args.sections:
        globals()[f"section_{name}"](args)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
