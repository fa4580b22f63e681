"""``nervecore train``: train a NerVE network on a built data set, validating every epoch.

Writes into ``--out RUN``: ``config.json`` (the options), ``checkpoint.npz`` (weights, Adam
state and counters, every epoch), ``model.npz`` (weights of the latest epoch, for
``nervecore.load_model(backend, weights="RUN/model.npz")``) and ``log.jsonl`` (one JSON
line per epoch: mean losses, seconds, and validation metrics on the ABC dev set when it is
available: R_o, P_o, C_e, D_p and CD/HD of the raw PWL graph of the predicted grid under the dev
set's protocol; with ``--val-pipeline``, those of the whole pipeline as ``nervecore eval``) and
``curves.png`` (those losses and validation figures per epoch; needs matplotlib).
``--resume`` continues a run from its checkpoint up to ``--epochs``.

Training in stretches: ``--max-minutes T`` stops cleanly after the first training step that ends
more than T minutes after the command started (set-up and validation included). The stop writes
``checkpoint.npz`` (with the step reached inside the epoch, so ``--resume`` continues the same
shuffled epoch exactly), ``model.npz``, ``ema.npz`` with ``--ema``, and a ``log.jsonl`` row marked
``"partial": true`` (the epoch's mean losses so far, counting earlier stretches of the epoch;
``mean_steps`` steps; no validation), prints how to resume and exits 0. A step that ends an
epoch finishes it first (checkpoint, validation, row). ``--device cuda`` trains the torch
backend on a GPU; the files are the same as on the CPU.

Scaling out: ``--batch-size B`` trains on B shapes per step and rank (the loss is the mean of
the per-shape losses); ``torchrun --nproc_per_node N -m nervecore train ...`` (or ``--devices N``,
which launches it) trains torch data-parallel on N ranks (gloo on the CPU, NCCL with ``--device
cuda``; each rank reads its own shard of every global batch of N * B shapes; rank 0 alone writes
the run's files and validates); ``--backend jax --devices N`` shards each batch over N JAX
devices. Learning-rate rule for a global batch G = N * B: scale ``--lr`` linearly (lr * G) with
``--warmup`` steps (50-100) of linear ramp (1024 steps of batch 8 matched or beat batch 1 on the held-out
split; the sqrt(G) rule without warm-up lagged); the default rate is the batch-1 one and is not
changed for you. ``--workers W`` prepares inputs (kNN, pooling
indices, GT encoding) in W processes ahead of the network step; results do not depend on W.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..threads import add_threads_option, set_threads

_EPILOG = """examples:
  nervecore train --data data/synth --backend torch --resolution 32 --width 32 --epochs 20 --out runs/r32
  nervecore train --data data/synth --epochs 40 --out runs/r32 --resume      # continue to epoch 40
  nervecore train --data data/synth --width 128 --val none --out runs/paper   # the paper's width
  nervecore train --data shard.npz --out runs/ft --init nervecore/weights/default-r32.npz --max-minutes 9 \
      --checkpoint-every 500 --device cuda --val none                          # one stretch on a GPU"""

# Architecture flags: None means "the default" (or, with --resume, "as in the checkpoint").
_ARCH = ("resolution", "width", "k", "separate_encoders", "input_features", "learning_rate", "input_voxel",
         "crease_features")
# Options a run started with --init may set differently from the weights it starts from. The
# resolution is free: the inputs are in cube units and every layer acts per point or per cube
# neighbourhood, so 32^3 weights are a start for a 64^3 model (the same layers on finer cubes).
_INIT_FREE = ("learning_rate", "input_voxel", "resolution")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a NerVE network", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    p.add_argument("--data", required=True, help="training data: a directory from 'nervecore dataset build' (or .npz "
                   "samples), or a shard file from 'nervecore dataset pack'")
    p.add_argument("--out", required=True, help="run directory (created)")
    p.add_argument("--backend", default="torch", help="network backend (default torch)")
    p.add_argument("--epochs", type=int, default=10, help="train until this many epochs are done (default 10)")
    p.add_argument("--resolution", type=int, default=None, help="grid resolution r (default 32)")
    p.add_argument("--width", type=int, default=None, help="feature width C (default: the library default; 128 = paper)")
    p.add_argument("--k", type=int, default=None, help="neighbours per point (default 8)")
    p.add_argument("--input-features", dest="input_features", choices=("both", "point"), default=None,
                   help="per-neighbour inputs (default both; point = (neighbour - point) * r only)")
    p.add_argument("--separate-encoders", dest="separate_encoders", action="store_const", const=True, default=None,
                   help="one encoder per decoder, as the authors' three networks")
    p.add_argument("--input-voxel", dest="input_voxel", type=float, default=None, metavar="CUBES",
                   help="input policy: thin every cloud to one point per voxel of this many cube edges "
                        "(default 0.25; 0 = every point)")
    p.add_argument("--crease-features", dest="crease_features", action="store_const", const=True, default=None,
                   help="feed each neighbour's surface variation within l/2 and l as two more input channels "
                        "(with --init from weights without them: zero-initialised, the same outputs at the start)")
    p.add_argument("--lr", dest="learning_rate", type=float, default=None, help="Adam learning rate (default 5e-4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial weights and the shuffling (default 0)")
    p.add_argument("--val", default=None,
                   help="validation shapes (.npz with points and curves): a directory, 'auto' = the ABC dev set "
                        "if present, 'none' = no validation (default: auto; with --resume, the run's own choice)")
    p.add_argument("--val-limit", type=int, default=None, help="validate on the first N shapes only")
    p.add_argument("--val-pipeline", action="store_true",
                   help="validate the whole pipeline (refinement, parametric curves: nervecore.evaluation) "
                        "instead of the raw PWL graph of the predicted grid")
    p.add_argument("--augment", type=_augment_list, default=None, metavar="LIST",
                   help="comma-separated: scan = every epoch, each shape keeps 4096-32768 random points and half "
                        "get noise up to l/2 (the paper's stress tests); symmetry = one of the 48 signed axis "
                        "permutations per shape and epoch (exact grid symmetries); none. Both are incompatible "
                        "with --cache. Default: none, or the resumed run's choice")
    p.add_argument("--init", default=None, metavar="WEIGHTS",
                   help="start a new run from these weights (any weights or checkpoint file; its architecture, a "
                        "fresh optimizer with --lr); e.g. fine-tune the packaged model. A --width above "
                        "the weights' widens them first, computing the same function (copied units)")
    p.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=0, metavar="STEPS",
                   help="also write checkpoint.npz every STEPS steps inside an epoch; --resume continues from "
                        "the same step of the same shuffled epoch (default: only at epoch ends)")
    p.add_argument("--keep-epochs", dest="keep_epochs", action="store_true",
                   help="also keep each epoch's weights as model-eNNN.npz (and ema-eNNN.npz), to pick one later")
    p.add_argument("--ema", type=float, default=None, metavar="DECAY",
                   help="keep an exponential moving average of the weights (e.g. 0.999), written as ema.npz "
                        "with every checkpoint (default: none, or the resumed run's choice)")
    p.add_argument("--cache", action="store_true", help="keep prepared inputs in memory (kNN/encoding once per shape)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--max-minutes", dest="max_minutes", type=float, default=None, metavar="T",
                   help="stop after the first step that ends past T minutes since the command started, with a "
                        "checkpoint to --resume from (mid-epoch, exactly) and a partial log row; exit 0")
    p.add_argument("--device", default="cpu", metavar="DEV",
                   help="torch backend: where the network trains, cpu (default), cuda or cuda:N")
    p.add_argument("--batch-size", dest="batch_size", type=int, default=None, metavar="B",
                   help="shapes per step and rank (default 1, or the resumed run's); the loss is the mean of the "
                        "per-shape losses. LR rule for a global batch G = ranks x B: --lr 5e-4*G with --warmup "
                        "50-100 steps (README, Scaling out)")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="data-parallel over N devices: torch launches N torchrun ranks on this machine (gloo on "
                        "the CPU, NCCL with --device cuda; several machines: run torchrun yourself with its "
                        "--nnodes/--rdzv-endpoint flags); jax shards each batch over N devices (a Mesh with a data "
                        "axis; on the CPU, N forced host devices)")
    p.add_argument("--warmup", type=int, default=None, metavar="STEPS",
                   help="ramp the learning rate linearly up to --lr over the first STEPS steps (default 0: none, "
                        "or the resumed run's)")
    p.add_argument("--workers", type=int, default=0, metavar="W",
                   help="prepare inputs (loading, kNN, pooling indices, GT encoding) in W processes ahead of the "
                        "network step (default 0: in the training process); the results do not depend on W")
    p.add_argument("--amp", action="store_true",
                   help="mixed precision: bf16 autocast of the torch forward pass; needs --device cuda")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(p)
    p.set_defaults(run=run, _parser=p)


_AUGMENTS = ("none", "scan", "symmetry")


def _augment_list(text: str) -> str:
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    bad = [p for p in parts if p not in _AUGMENTS]
    if bad or not parts:
        raise argparse.ArgumentTypeError(f"unknown augmentation {', '.join(bad) or repr(text)}; "
                                         f"choose from {', '.join(_AUGMENTS)} (comma-separated)")
    parts = [p for p in parts if p != "none"]
    return ",".join(p for p in _AUGMENTS if p in parts) or "none"


def make_augment(spec: str, resolution: int):
    """The training augmentation of an ``--augment`` list (None for 'none'); symmetry first,
    so the scan variation's noise is drawn in the moved frame."""
    from nervecore.data import AxisSymmetry, Compose, ScanVariation

    steps = []
    parts = spec.split(",")
    if "symmetry" in parts:
        steps.append(AxisSymmetry())
    if "scan" in parts:
        steps.append(ScanVariation(resolution=resolution))
    return Compose(tuple(steps)) if steps else None


def _shared_dir() -> Path:
    env = os.environ.get("NERVECORE_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[2] / ".." / "shared"


def dev_set_dir() -> Optional[Path]:
    """The ABC dev set (validation only), or None when this checkout has no ../shared."""
    d = (_shared_dir() / "data" / "abc-dev").resolve()
    return d if d.is_dir() and any(d.glob("*.npz")) else None


# ---------------------------------------------------------------------- validation
def _validation_dir(val: Optional[str], previous: Dict[str, object], dev: Optional[Path]) -> Optional[Path]:
    """The directory a run validates on: ``--val`` when given; else a resumed run's own choice
    (``config.json``'s ``validation``: a path, or null for none); else ``auto`` (the ABC dev set
    when this checkout has it)."""
    if val is None and "validation" in previous:
        kept = previous["validation"]
        if kept is None:
            return None
        if Path(kept).is_dir():
            return Path(kept)
        print(f"--resume: the run validated on {kept}, which is not here; going on without validation "
              f"(choose with --val)", file=sys.stderr)
        return None
    if val is None or val == "auto":
        return dev
    if val == "none":
        return None
    if not Path(val).is_dir():
        raise FileNotFoundError(f"--val {val}: no such directory")
    return Path(val)


def load_validation(directory: Path, limit: Optional[int] = None) -> List[tuple]:
    """(name, points, curves) of every .npz in ``directory`` (dev-set layout or project samples)."""
    from nervecore.data import load_sample

    files = sorted(Path(directory).glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no validation shapes (*.npz) in {directory}")
    out = []
    for f in files[:limit]:
        s = load_sample(f)
        out.append((s.name or f.stem, s.points.astype(np.float64), [np.asarray(c, np.float64) for c in s.curves]))
    return out


def validate(model, shapes: List[tuple], spacing: float = 0.01) -> Dict[str, object]:
    """Mean grid metrics and PWL CD/HD (input frame, dev-set protocol) over ``shapes``.

    A shape whose prediction has no curve points counts as a failure and is listed, not averaged.
    """
    from nervecore import PWL, to_pwl
    from nervecore.metrics import curve_distances, grid_metrics, resample_curves
    from nervecore.network import prepare_targets

    rows, failures = [], []
    for name, points, curves in shapes:
        grid = model.predict(points)
        gt = prepare_targets(curves, grid.transform, model.resolution).grid
        m = grid_metrics(grid, gt, points=grid.transform.to_grid(points)).as_dict()
        pwl = to_pwl(grid)
        pred = PWL(grid.transform.to_input(pwl.vertices), pwl.edges).sample(spacing) if pwl.num_vertices else np.zeros((0, 3))
        if len(pred) == 0 or not curves:
            failures.append(name)
            rows.append(m)
            continue
        m["CD"], m["HD"] = curve_distances(pred, resample_curves(curves, spacing))
        rows.append(m)
    out: Dict[str, object] = {}
    for key in ("R_o", "P_o", "C_e", "D_p", "CD", "HD"):
        vals = [r[key] for r in rows if key in r and np.isfinite(r[key])]
        out[key] = float(np.mean(vals)) if vals else None
    out["shapes"] = len(shapes)
    out["failures"] = failures
    return out


def validate_pipeline(model, shapes: List[tuple]) -> Dict[str, object]:
    """:func:`nervecore.evaluation.evaluate` of the whole pipeline (as ``nervecore eval``)."""
    from types import SimpleNamespace

    from nervecore.evaluation import evaluate, network_predictor, summarise

    items = [SimpleNamespace(name=n, points=p, curves=c) for n, p, c in shapes]
    summary = summarise(evaluate(items, network_predictor(model), resolution=model.resolution))
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in summary.items()}


# ---------------------------------------------------------------------- progress
class _Progress:
    """tqdm when installed, else one rewritten stderr line; silent when disabled."""

    def __init__(self, total: Optional[int], desc: str, enabled: bool, initial: int = 0) -> None:
        self.enabled, self.total, self.desc, self.n, self.t0 = enabled, total, desc, initial, time.perf_counter()
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=desc, unit="step", leave=True, file=sys.stderr, initial=initial)
            except ImportError:
                pass

    def update(self, parts: Dict[str, float]) -> None:
        self.n += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix(loss=f"{parts['loss']:.4f}", refresh=False)
            self.bar.update(1)
            return
        rate = self.n / max(time.perf_counter() - self.t0, 1e-9)
        total = f"/{self.total}" if self.total else ""
        print(f"\r{self.desc} {self.n}{total} loss {parts['loss']:.4f} ({rate:.1f} steps/s)",
              end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            print(file=sys.stderr)


# ---------------------------------------------------------------------- the command
def _write_json(path: Path, doc: dict) -> None:
    from nervecore.io import atomic_write

    with atomic_write(path, "w") as fh:
        json.dump(doc, fh, indent=2, sort_keys=True)
        fh.write("\n")


def _append_log(path: Path, row: dict) -> None:
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(row, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _plot_log(args, log: Path, path: Path) -> None:
    """``curves.png``: losses and validation figures per epoch, redrawn after every epoch
    (skipped, with one warning, without matplotlib)."""
    from nervecore.cli import warn

    try:
        from nervecore.plot import plot_training

        plot_training(log, path)
    except ImportError as exc:
        if not getattr(args, "_warned_plot", False):
            warn(args, f"no {path.name}: {exc}")
            args._warned_plot = True


def run(args: argparse.Namespace) -> int:
    from nervecore.cli import UsageError
    from nervecore.data import Dataset
    from nervecore.network import create_model, load_model

    from nervecore import distributed

    started = _clock()
    w = distributed.world()
    if args.devices is not None and args.devices < 1:
        raise UsageError(f"--devices must be at least 1, got {args.devices}")
    if args.backend == "torch" and (args.devices or 1) > 1 and not w.distributed:
        return distributed.launch(args.devices, ["train"] + distributed.argv_of(args._parser, args, drop=("devices",)))
    if w.distributed and args.backend != "torch":
        raise UsageError(f"torchrun ranks train the torch backend; --backend {args.backend} runs data parallel "
                         "in one process with --devices N")
    if args.batch_size is not None and args.batch_size < 1:
        raise UsageError(f"--batch-size must be at least 1, got {args.batch_size}")
    if args.warmup is not None and args.warmup < 0:
        raise UsageError(f"--warmup must be >= 0, got {args.warmup}")
    if args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.workers and args.cache:
        raise UsageError("--workers prepares every shape anew each epoch; --cache prepares each once: pick one")
    if args.amp and args.backend != "torch":
        raise UsageError(f"--amp is for the torch backend (--backend {args.backend})")
    if args.amp and args.device == "cpu":
        raise UsageError("--amp needs CUDA: pass --device cuda (mixed precision on the CPU is not supported)")
    if args.backend == "jax" and (args.devices or 1) > 1 and "jax" not in sys.modules:
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_force_host_platform_device_count" not in flags:  # CPU: N host devices (GPUs are unaffected)
            os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={args.devices}".strip()
    if args.epochs < 1:
        raise UsageError(f"--epochs must be at least 1, got {args.epochs}")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise UsageError(f"--max-minutes must be positive, got {args.max_minutes}")
    deadline = None if args.max_minutes is None else started + 60.0 * args.max_minutes
    set_threads(args.threads)
    if w.distributed and args.device == "cuda":
        args.device = f"cuda:{w.local_rank}"
    _check_device(args)
    out = Path(args.out)
    ckpt, final, log, cfg_path = out / "checkpoint.npz", out / "model.npz", out / "log.jsonl", out / "config.json"
    data = Path(args.data)
    dataset = Dataset(data, resolution=None, seed=args.seed)
    if len(dataset) == 0:
        raise UsageError(f"--data {data}: no training shapes (*.npz) found")

    dev = dev_set_dir()
    previous = json.loads(cfg_path.read_text()) if args.resume and cfg_path.is_file() else {}
    val_dir = _validation_dir(args.val, previous, dev)
    if dev is not None and data.resolve() == dev:
        raise UsageError(f"--data {data} is the ABC dev set, which is for validation only; train on a built data set")

    arch = {k: getattr(args, k) for k in _ARCH if getattr(args, k) is not None}
    if args.resume:
        if not ckpt.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint at {ckpt}")
        model = load_model(args.backend, weights=ckpt)
        clash = {k: (v, getattr(model.config, k)) for k, v in arch.items() if getattr(model.config, k) != v}
        if clash:
            what = ", ".join(f"{k}={v} (checkpoint: {c})" for k, (v, c) in clash.items())
            raise UsageError(f"--resume: options differ from the checkpoint's: {what}")
        if model.epochs_trained >= args.epochs:
            print(f"{out}: already trained for {model.epochs_trained} epochs (--epochs {args.epochs})", file=sys.stderr)
            return 0
    else:
        if ckpt.exists() or log.exists():
            raise UsageError(f"{out} already holds a run; continue it with --resume or choose another --out")
        if args.init:
            model = _init_model(args, arch)
        else:
            model = create_model(args.backend, seed=args.seed, **arch)
    ranks = w.size if w.distributed else (args.devices or 1)
    if args.batch_size is None:
        args.batch_size = int(previous.get("batch_size", 1) * previous.get("ranks", 1)) // ranks if args.resume else 1
        args.batch_size = max(1, args.batch_size)
    if args.warmup is None:
        args.warmup = int(previous.get("warmup", 0))
    global_batch = args.batch_size * ranks
    if args.resume and model.epoch_step and global_batch != previous.get("batch_size", 1) * previous.get("ranks", 1):
        raise UsageError(f"--resume: the checkpoint stopped inside an epoch at global batch "
                         f"{previous.get('batch_size', 1) * previous.get('ranks', 1)}; continue it with the same "
                         f"global batch (ranks x --batch-size), not {ranks} x {args.batch_size}")
    model.warmup = args.warmup
    now = {"batch_size": args.batch_size, "ranks": ranks, "warmup": args.warmup}
    if args.resume and w.main and previous and any(previous.get(k, d) != now[k] for k, d in
                                                   (("batch_size", 1), ("ranks", 1), ("warmup", 0))):
        _write_json(cfg_path, {**previous, **now})  # an epoch boundary: the run goes on at the new batch
    if not args.resume and w.main:
        out.mkdir(parents=True, exist_ok=True)
        _write_json(cfg_path, {
            "backend": args.backend, "seed": args.seed, "data": str(data), "shapes": len(dataset),
            "augment": args.augment or "none",
            "validation": str(val_dir) if val_dir else None, "model": model.config.to_dict(),
            "init": str(args.init) if args.init else None, "ema": args.ema,
            "batch_size": args.batch_size, "ranks": ranks, "warmup": args.warmup,
        })
    if args.augment is None:  # a resumed run keeps its augmentation
        args.augment = previous.get("augment") or "none"
    if args.ema is None:
        args.ema = previous.get("ema")
    if args.ema is not None and not 0.0 < args.ema < 1.0:
        raise UsageError(f"--ema must lie in (0, 1), got {args.ema}")
    if args.checkpoint_every < 0:
        raise UsageError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    ema_path = out / "ema.npz"
    if args.ema and args.resume and ema_path.is_file():
        from nervecore.network import read_weights

        model.ema = read_weights(ema_path)[1]
    if args.augment != "none":
        if args.cache:
            raise UsageError(f"--augment {args.augment} draws new variations every epoch; it cannot be combined with --cache")
        # Model.fit calls dataset.set_epoch before every epoch: new, reproducible variations.
        dataset.augment = make_augment(args.augment, model.config.resolution)
    val_shapes = load_validation(val_dir, args.val_limit) if val_dir and w.main else []
    if args.device != "cpu":
        model.to(args.device)
    if args.amp:
        model.amp = True
    if args.backend == "jax" and (args.devices or 1) > 1:
        try:
            model.set_devices(args.devices)
        except ValueError as exc:
            raise UsageError(f"--devices {args.devices}: {exc}") from None
    distributed.init(w, args.device)
    distributed.barrier(w)  # every rank has read the run's files before rank 0 writes any
    args.quiet = args.quiet or not w.main
    steps_per_epoch = math.ceil(len(dataset) / global_batch)
    if not args.quiet:
        print(f"training {model!r} on {len(dataset)} shapes from {data}, global batch {global_batch} "
              f"({ranks} x {args.batch_size}); "
              f"validation: {f'{len(val_shapes)} shapes from {val_dir}' if val_shapes else 'none'}", file=sys.stderr)
    try:
        return _train(args, model, dataset, val_shapes, w, deadline, started, steps_per_epoch, ranks)
    finally:
        distributed.finish(w)


def _train(args, model, dataset, val_shapes, w, deadline, started, steps_per_epoch: int, ranks: int) -> int:
    """The epochs of a run (every rank); rank 0 writes the files and validates."""
    from nervecore import distributed

    out = Path(args.out)
    ckpt, final, log = out / "checkpoint.npz", out / "model.npz", out / "log.jsonl"
    ema_path = out / "ema.npz"
    fit_batch = args.batch_size * (ranks if args.backend == "jax" else 1)

    cache = {} if args.cache else None
    samples = _Cached(dataset, model, cache) if cache is not None else dataset
    while model.epochs_trained < args.epochs:
        epoch = model.epochs_trained + 1
        start_step = model.epoch_step
        bar = _Progress(steps_per_epoch, f"epoch {epoch}/{args.epochs}", not args.quiet, initial=start_step)
        parts: List[Dict[str, float]] = []

        def progress(step, total, p, bar=bar, parts=parts):
            parts.append(p)
            bar.update(p)
            if step < (total or step + 1):  # inside the epoch
                if deadline is not None and distributed.any_rank(w, _clock() >= deadline):
                    raise _Stop
                if args.checkpoint_every and step % args.checkpoint_every == 0 and w.main:
                    model.save(ckpt, optimizer=True)
                    if args.ema:
                        model.save_ema(ema_path)

        t0 = time.perf_counter()
        stopped = False
        try:
            model.fit(samples, epochs=1, progress=progress, ema_decay=args.ema or None, batch_size=fit_batch,
                      rank=w.rank, world_size=w.size, workers=args.workers)
        except _Stop:
            stopped = True
        finally:
            bar.close()
        # the time limit after a whole epoch (and rank 0's validation), decided by all ranks together
        limit = not stopped and deadline is not None and model.epochs_trained < args.epochs
        if not w.main:  # the other ranks only train
            if stopped or (limit and distributed.any_rank(w, _clock() >= deadline)):
                return 0
            continue
        row = _loss_row(log, epoch, start_step, parts, time.perf_counter() - t0)
        row["steps"] = model.steps_trained
        if stopped:
            row.update(partial=True, epoch_step=model.epoch_step, mean_steps=row.get("mean_steps", len(parts)))
        model.save(ckpt, optimizer=True)
        model.save(final)
        if args.ema:
            model.save_ema(ema_path)
        if stopped:  # (curves.png plots whole epochs only)
            _append_log(log, row)
            return _stopped(args, model, final, f"at epoch {epoch}, step {model.epoch_step}/{steps_per_epoch}", started)
        if args.keep_epochs:
            model.save(out / f"model-e{epoch:03d}.npz")
            if args.ema:
                model.save_ema(out / f"ema-e{epoch:03d}.npz")
        if val_shapes:
            t1 = time.perf_counter()
            row["val"] = (validate_pipeline if args.val_pipeline else validate)(model, val_shapes)
            row["val_seconds"] = round(time.perf_counter() - t1, 3)
        _append_log(log, row)
        _plot_log(args, log, out / "curves.png")
        if not args.quiet:
            v = row.get("val") or {}
            fmt = lambda x: "n/a" if x is None else f"{x:.4g}"  # noqa: E731
            keys = ("R_o", "P_o", "C_e", "D_p", "CD", "HD", "pwl_cd", "pwl_hd", "param_cd", "param_hd")
            extra = "".join(f" {k} {fmt(v[k])}" for k in keys if k in v) if v else ""
            print(f"epoch {epoch}: loss {row['loss']:.4f}{extra}", file=sys.stderr)
        if limit and distributed.any_rank(w, _clock() >= deadline):
            return _stopped(args, model, final, f"after epoch {epoch}", started)
    if w.main:
        print(final)
    return 0


# The clock of --max-minutes (a module attribute, so a test can replace it).
_clock = time.monotonic


class _Stop(Exception):
    """Raised by the progress callback when --max-minutes is spent (the step is done)."""


def _stopped(args, model, final: Path, where: str, started: float) -> int:
    """The end of a stretch: where it stopped and how to go on (stderr), the weights (stdout)."""
    minutes = (_clock() - started) / 60.0
    print(f"nervecore train: stopped {where} after {minutes:.1f} min (--max-minutes {args.max_minutes:g}); "
          f"resume with: nervecore train --data {args.data} --out {args.out} --epochs {args.epochs} --resume",
          file=sys.stderr)
    print(final)
    return 0


def _loss_row(log: Path, epoch: int, start_step: int, parts: List[Dict[str, float]], seconds: float) -> dict:
    """The epoch's log row: mean losses over its steps so far, this stretch's (``parts``) and
    those of an earlier stretch of the same epoch that ended where this one began (its partial
    row), weighted by their step counts; ``mean_steps`` says how many steps when it is not the
    whole epoch in one go."""
    row: Dict[str, object] = {"epoch": epoch}
    n = len(parts)
    means = {key: float(np.mean([p[key] for p in parts])) for key in parts[0]}
    before = _partial_row(log, epoch) if start_step else None
    if before is not None and 0 < int(before.get("epoch_step", 0)) <= start_step:
        m = int(before.get("mean_steps", before["epoch_step"]))
        means = {k: (m * float(before[k]) + n * v) / (m + n) if isinstance(before.get(k), (int, float)) else v
                 for k, v in means.items()}
        seconds += float(before.get("seconds", 0.0))
        n += m
    row["seconds"] = round(seconds, 3)
    row.update(means)
    if start_step or before is not None:
        row["mean_steps"] = n
    return row


def _partial_row(log: Path, epoch: int) -> Optional[dict]:
    """The last row of ``log`` when it is a partial row of ``epoch`` (else None)."""
    if not log.is_file():
        return None
    last = None
    for line in log.read_text(encoding="utf-8").splitlines():
        try:
            last = json.loads(line)
        except json.JSONDecodeError:
            continue
    if isinstance(last, dict) and last.get("partial") and last.get("epoch") == epoch:
        return last
    return None


def _check_device(args) -> None:
    """--device, checked before any work: cpu for every backend; cuda[:N] for torch, on a machine
    where torch sees that GPU."""
    from nervecore.cli import UsageError

    dev = str(args.device).strip().lower()
    args.device = dev
    if dev == "cpu":
        return
    if dev != "cuda" and not (dev.startswith("cuda:") and dev[5:].isdigit()):
        raise UsageError(f"--device must be cpu, cuda or cuda:N, got {args.device!r}")
    if args.backend != "torch":
        raise UsageError(f"--device {dev} is for the torch backend (--backend {args.backend} trains on the device "
                         "its framework finds: JAX uses its GPU when jax[cuda] is installed)")
    try:
        import torch
    except ImportError:
        return  # creating the model reports the missing framework
    if not torch.cuda.is_available():
        why = "torch was built without CUDA" if torch.version.cuda is None else "no usable GPU"
        raise UsageError(f"--device {dev}: CUDA is not available on this machine ({why}; torch {torch.__version__})")
    index = int(dev[5:]) if ":" in dev else 0
    if index >= torch.cuda.device_count():
        raise UsageError(f"--device {dev}: this machine has {torch.cuda.device_count()} CUDA device(s)")


def _init_model(args, arch: dict):
    """A new run's model from ``--init`` weights: their architecture (flags must agree; a
    larger ``--width`` widens the weights, :mod:`nervecore.network.widen`), the given learning
    rate, a fresh optimizer and counters; ``--crease-features`` adds zero-initialised input
    channels to weights without them."""
    import dataclasses

    from nervecore.cli import UsageError
    from nervecore.network import backend_class, read_weights

    config, weights, _, _ = read_weights(args.init)
    if arch.get("width", config.width) > config.width:
        from nervecore.network.widen import widen_weights

        config, weights = widen_weights(weights, config, arch["width"], seed=args.seed)
    if arch.get("crease_features") and not config.crease_features:
        from nervecore.network.widen import add_crease_inputs

        config, weights = add_crease_inputs(weights, config)
    clash = {k: (v, getattr(config, k)) for k, v in arch.items() if k not in _INIT_FREE and getattr(config, k) != v}
    if clash:
        what = ", ".join(f"{k}={v} (--init weights: {c})" for k, (v, c) in clash.items())
        raise UsageError(f"--init: options differ from the weights' architecture: {what}")
    config = dataclasses.replace(config, **{k: arch[k] for k in _INIT_FREE if k in arch})
    return backend_class(args.backend)(config, seed=args.seed, weights=weights)


class _Cached:
    """A sequence view of a dataset that keeps each shape's prepared inputs (``--cache``)."""

    def __init__(self, dataset, model, store: dict) -> None:
        self.dataset, self.model, self.store = dataset, model, store

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int):
        from nervecore.network import PreparedSample

        if i not in self.store:
            self.store[i] = PreparedSample(*self.model.prepare(self.dataset[i]))
        return self.store[i]
