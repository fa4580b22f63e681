"""``nervecore extract``: a point cloud (or mesh) file in, its sharp feature curves out.

Reads .ply (ascii/binary), .xyz/.txt, .npy, .npz (key ``points``) or .obj point clouds; a .ply or
.obj with faces, or an .stl / .off file (with trimesh installed), is a mesh, whose surface is
sampled (32768 area-weighted points, said on stderr). Runs the network, refines the PWL graph,
fits lines/circles/arcs/B-splines and writes them in the input's frame and units: the
``nervecore.curves`` JSON (PWL + curves + dense samples), OBJ or PLY polylines, or exact B-Rep
edges in STEP / IGES / BRep (OpenCascade, ``pip install 'nervecore[cad]'``). Dense samples are
``--spacing`` x the part's bounding-box diagonal apart (at most 1000 per curve), so output sizes
do not depend on the part's units.

Several inputs (files, folders, quoted globs) make a batch: the model is loaded once, each file is
reported and skipped when bad, ``--out-dir`` collects the outputs and ``--scheduler`` spreads the
files over a Dask cluster.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import glob
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

from ..cli import UsageError
from . import add_cloud_reading_options, switched_off, tta_option

FORMATS = ("json", "obj", "ply", "step", "iges", "brep")
# extensions of each format (the first is the default name's)
_EXTS = {"json": (".json",), "obj": (".obj",), "ply": (".ply",), "step": (".step", ".stp"),
         "iges": (".iges", ".igs"), "brep": (".brep",)}
_CAD = ("step", "iges", "brep")

EXAMPLES = """examples:
  nervecore extract part.ply -o part.json
  nervecore extract scan.xyz -o scan.obj --backend jax
  nervecore extract part.npy -o part.json --plot part.html
  nervecore extract part.ply --format ply            (writes part.ply.curves.ply beside the input)
  nervecore extract part.xyz -o part.step --units mm  (exact B-Rep edges for CAD, labelled millimetres)
  nervecore extract part.xyz --no-samples             (part.xyz.curves.json: parametric data alone)
  nervecore extract part.stl -o part.json             (a mesh: its surface is sampled first)
  nervecore extract part.ply -o part.json --weights runs/r32/best.npz
  nervecore extract part.ply -o part.json --tta 8     (average 8 mirrored copies)
  nervecore extract scans/ 'more/*.ply' --out-dir curves/          (a batch: the model is loaded once)
  nervecore extract scans/ --out-dir curves/ --scheduler local:4   (a batch over 4 Dask workers)
  nervecore extract scans/ --out-dir curves/ --plot                (and curves/NAME.curves.png per input)
  nervecore extract scans/ --out-dir curves/ --plot pics/          (the pictures in pics/)

exit codes: 0 done; 1 a batch finished but some inputs failed (each named on stderr); 2 bad input
or usage (one line on stderr); 70 an internal error (a bug: the line says where its report is).
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "extract",
        help="point cloud file -> feature curves (JSON/OBJ/PLY) and an optional picture",
        description=__doc__,
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", type=str, nargs="+",
                   help="point cloud or mesh: .ply .xyz .txt .npy .npz .obj .stl .off; several files, folders "
                        "(their point-cloud files) or quoted globs make a batch")
    p.add_argument("-o", "--output", type=Path,
                   help="output file of a single input (default: INPUT's name, extension included, "
                        "+ .curves.FORMAT)")
    p.add_argument("--out-dir", type=Path, metavar="DIR",
                   help="write each input's output into DIR (named INPUT's name + .curves.FORMAT) "
                        "instead of beside the input")
    p.add_argument("--scheduler", metavar="SPEC",
                   help="batch: spread the files over a Dask cluster, local:N (N worker processes here) or a "
                        "scheduler address; each worker loads the model once (pip install 'nervecore[distributed]')")
    p.add_argument("--backend", default="numpy",
                   help="network backend: numpy (the forward pass in plain NumPy: no framework to import, the "
                        "fastest start; torch's outputs to 1e-5), torch or jax (default: numpy)")
    p.add_argument("--weights", type=Path, help="weight file (default: the packaged model)")
    p.add_argument("--resolution", type=int, help="grid resolution: without --weights, the packaged model "
                   "of that resolution (32, the default, or 64: finer, about 8x the predict time); with "
                   "--weights, a check that they have it")
    p.add_argument("--format", choices=FORMATS, help="output format (default: from --output's extension, else json)")
    p.add_argument("--units", choices=("mm", "m", "inch", "none"), default=None,
                   help="STEP / IGES: the unit the input's numbers are in, written into the file (numbers are "
                        "never scaled; default none: the formats' default label, millimetres)")
    p.add_argument("--spacing", type=float, default=None, metavar="F",
                   help="dense samples F x the part's bounding-box diagonal apart (default: 0.005; "
                        "at most 1000 per curve)")
    p.add_argument("--no-samples", dest="samples", action="store_false",
                   help="JSON: parametric data alone, no dense samples")
    p.add_argument("--binary", action="store_true", help="PLY: binary little-endian instead of ASCII")
    p.add_argument("--mesh-points", type=int, default=32768, metavar="N",
                   help="surface samples drawn from a mesh input (default: 32768)")
    p.add_argument("--plot", nargs="?", const="", default=None, metavar="FILE|DIR",
                   help="also write a picture: FILE.png (matplotlib) or FILE.html (interactive) for one input; "
                        "a folder DIR, or no value, for a PNG per input (DIR/ or beside its curves, named "
                        "like them: part.ply.curves.png); put a bare --plot after the inputs")
    p.add_argument("--force", action="store_true",
                   help="replace existing output files (without it nothing existing is replaced, checked at "
                        "the moment each file is put in place)")
    p.add_argument("--tta", default="auto", metavar="K",
                   help="average the network over K symmetric copies of the cloud (flips first, 1..48; "
                        "about K times the network time; 1 = off); default auto: 1 below 131072 points, 4 "
                        "from there up (big clouds get the same curves as their subsamples)")
    add_cloud_reading_options(p)
    from ..threads import add_threads_option

    add_threads_option(p)
    p.set_defaults(run=run)


def output_path(input_path: Path, output, fmt) -> tuple[Path, str]:
    """Resolve the output file and its format. The default name keeps the input's extension
    (``part.ply`` -> ``part.ply.curves.json``), so inputs that differ only in it never collide."""
    if output is None:
        fmt = fmt or "json"
        output = input_path.with_name(f"{input_path.name}.curves{_EXTS[fmt][0]}")
    else:
        ext = output.suffix.lower()
        known = {e: f for f, exts in _EXTS.items() for e in exts}
        if fmt is None:
            if ext not in known:
                raise UsageError(f"cannot tell the format of {output}: use a "
                                 f"{'/'.join(known)} name or --format")
            fmt = known[ext]
        elif ext not in _EXTS[fmt]:
            raise UsageError(f"{output} does not end in {' or '.join(_EXTS[fmt])} (--format {fmt})")
    return output, fmt


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (b.exists() and a.samefile(b))
    except OSError:
        return False


def _check_options(args, fmt: str) -> None:
    if args.units is not None and fmt not in ("step", "iges"):
        raise UsageError(f"--units labels STEP and IGES files; {fmt.upper()} output is in the input's units as they are")
    if args.spacing is not None and not (args.spacing > 0 and args.spacing < 1e6):
        raise UsageError(f"--spacing must be a positive fraction of the part's diagonal, got {args.spacing}")
    if not args.samples and fmt not in ("json",) + _CAD:
        raise UsageError(f"--no-samples: {fmt.upper()} files hold the dense samples only; use JSON or a CAD format")
    if args.binary and fmt != "ply":
        raise UsageError("--binary is for PLY output")
    if args.mesh_points < 64:
        raise UsageError(f"--mesh-points must be at least 64, got {args.mesh_points}")
    if fmt in _CAD:
        try:
            import OCP  # noqa: F401
        except ImportError:
            raise UsageError(f"{fmt.upper()} output needs OpenCascade: pip install 'nervecore[cad]'") from None


# ---------------------------------------------------------------------- planning
@dataclass(frozen=True)
class Job:
    """One input and the files it will produce (``plot`` None when no picture is asked for)."""

    input: Path
    output: Path
    plot: Optional[Path] = None


@dataclass(frozen=True)
class Options:
    """What every input of a run is written with (picklable: it travels to Dask workers)."""

    fmt: str
    spacing: Optional[float]
    samples: bool
    binary: bool
    units: Optional[str]
    mesh_points: int
    tta: int
    force: bool
    backend: str
    weights: Optional[str]
    threads: Optional[int]
    verbosity: int
    cloud_check: bool = True
    crease_recovery: bool = True


def _is_glob(spec: str) -> bool:
    return any(ch in spec for ch in "*?[")


def expand_inputs(specs: Sequence[str]) -> Tuple[List[Path], List[str], bool]:
    """Files of the ``specs`` (files, folders: their point-cloud files, globs) in order, without
    repeats or this command's own outputs; the specs that match nothing; whether it is a batch
    (several specs, a folder or a glob)."""
    from nervecore.data.readers import MESH_FORMATS, POINT_FORMATS

    known = {e.lower() for e in tuple(POINT_FORMATS) + tuple(MESH_FORMATS)}
    batch = len(specs) > 1
    files: List[Path] = []
    missing: List[str] = []
    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            batch = True
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in known
                           and ".curves." not in q.name and not q.name.startswith("."))
        elif not p.exists() and _is_glob(spec):
            batch = True
            found = sorted(Path(q) for q in glob.glob(spec, recursive=True)
                           if Path(q).is_file() and ".curves." not in Path(q).name)
        else:
            found = [p]
        if not found:
            missing.append(spec)
        files.extend(found)
    seen, unique = set(), []
    for f in files:
        key = os.path.abspath(f)
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return unique, missing, batch


def plan(args: argparse.Namespace) -> Tuple[List[Job], List[str], bool]:
    """Jobs, the input specs that matched nothing, and whether it is a batch. Every error that
    can be known before any work - bad options, colliding or existing outputs, an unwritable
    output or plot location - is a :class:`UsageError` (or OSError) here."""
    from nervecore.atomic import check_writable

    inputs, missing, batch = expand_inputs(args.input)
    if not inputs:
        raise UsageError(f"{' '.join(args.input)}: no point-cloud files found")
    if batch and args.output is not None:
        raise UsageError("-o/--output names the output of one input; with several inputs use --out-dir DIR")
    plot_for = _plot_names(args.plot, batch)
    if args.out_dir is not None and args.output is not None:
        raise UsageError("give -o/--output or --out-dir, not both")
    if args.out_dir is not None and args.out_dir.exists() and not args.out_dir.is_dir():
        raise UsageError(f"--out-dir {args.out_dir} is a file, not a folder")
    if not batch and not inputs[0].is_file():
        raise FileNotFoundError(f"{inputs[0]}: no such file")
    args.tta = tta_option(args.tta)
    jobs: List[Job] = []
    fmt = None
    for src in inputs:
        if args.output is not None and _same_file(src, args.output):
            raise UsageError(f"refusing to overwrite the input {src}: choose another --output")
        out, fmt = output_path(src, args.output, args.format)
        if args.out_dir is not None:
            out = args.out_dir / out.name
        jobs.append(Job(src, out, plot_for(out)))
    _check_options(args, fmt)
    if any(j.plot is not None and j.plot.suffix.lower() == ".png" for j in jobs):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot writes PNGs with matplotlib: pip install 'nervecore[plot]' "
                             "(or name one .html picture)") from None
    by_output: Dict[str, Path] = {}
    all_inputs = {os.path.abspath(j.input) for j in jobs}
    for job in jobs:
        for target in [job.output] + ([job.plot] if job.plot else []):
            key = os.path.abspath(target)
            if key in all_inputs or any(_same_file(j.input, target) for j in jobs[:1] if not batch):
                raise UsageError(f"refusing to overwrite the input {target}: choose another output")
            if key in by_output:
                raise UsageError(f"{by_output[key]} and {job.input} would both write {target}; "
                                 "rename one or use separate --out-dir runs")
            by_output[key] = job.input
    for job in jobs:
        if job.plot is not None and os.path.abspath(job.plot) == os.path.abspath(job.output):
            raise UsageError(f"--plot {job.plot} is also the curves output")
    existing = [t for j in jobs for t in [j.output] + ([j.plot] if j.plot else []) if t.exists() and not t.is_dir()]
    if existing and not args.force:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise UsageError(f"{existing[0]} exists{more}; pass --force to replace it")
    for job in jobs:
        for target in [job.output] + ([job.plot] if job.plot else []):
            check_writable(target, force=True)  # a directory, an unwritable folder: now, not after the work
    return jobs, missing, batch


_PICTURES = (".png", ".html", ".htm")


def _plot_names(plot: Optional[str], batch: bool) -> Callable[[Path], Optional[Path]]:
    """Output file -> its picture, for ``--plot`` as given: absent (none), a picture file name
    (one input only), a folder (a PNG per input in it) or no value (a PNG beside each output),
    each named like its output (``part.ply.curves.json`` -> ``part.ply.curves.png``)."""
    from nervecore.data.readers import MESH_FORMATS, POINT_FORMATS

    if plot is None:
        return lambda out: None
    if plot == "":
        return lambda out: out.with_suffix(".png")
    path = Path(plot)
    if path.suffix.lower() in _PICTURES and not path.is_dir():
        if batch:
            raise UsageError(f"--plot {plot} names one picture; with several inputs give a folder, or --plot "
                             "alone after the inputs for a picture beside each output")
        return lambda out: path
    clouds = {e.lower() for e in tuple(POINT_FORMATS) + tuple(MESH_FORMATS)}
    if path.is_file() or path.suffix.lower() in clouds:
        raise UsageError(f"--plot {plot}: not a picture name (.png, .html) or a folder; a bare --plot "
                         "goes after the inputs")
    if not batch and path.suffix:
        raise UsageError(f"--plot {plot}: use a .png or .html file name (or a folder)")
    return lambda out: path / out.with_suffix(".png").name


def options_of(args: argparse.Namespace, fmt: str) -> Options:
    from nervecore.cli import _verbosity

    return Options(fmt=fmt, spacing=args.spacing, samples=args.samples, binary=args.binary, units=args.units,
                   mesh_points=args.mesh_points, tta=args.tta, force=args.force, backend=args.backend,
                   weights=None if args.weights is None else str(args.weights),
                   threads=getattr(args, "threads", None), verbosity=_verbosity(args),
                   cloud_check=getattr(args, "cloud_check", True),
                   crease_recovery=getattr(args, "crease_recovery", True))


# ---------------------------------------------------------------------- one input
def extract_one(job: Job, model, opt: Options, report: Optional[Callable[[str], None]] = None) -> str:
    """Read ``job.input``, find its curves with ``model`` and write the job's files, all of them
    or none (:func:`nervecore.atomic.staged`). Returns the summary line for stdout; raises
    ``ValueError`` / ``OSError`` naming the file for bad inputs and unwritable outputs."""
    import time

    import numpy as np

    from nervecore.atomic import staged
    from nervecore.data import read_points
    from nervecore.pipeline import extract
    from nervecore.grid import check_scale

    t0 = time.perf_counter()
    points = read_points(job.input, n_points=opt.mesh_points, report=report if opt.verbosity >= 0 else None)
    side = check_scale(points, resolution=model.resolution, name=str(job.input))
    if opt.verbosity > 0 and report is not None:
        report(_policy_line(job.input, points, model.config))
    sparse = SPARSE_BELOW.get(model.resolution)
    if sparse and len(points) < sparse and opt.verbosity >= 0 and report is not None:
        report(f"nervecore extract: warning: {job.input}: {len(points)} points is sparse for a "
               f"{model.resolution}^3 model (below {sparse} points the 32^3 default had the better HD and "
               "curve F1 on the held-out split); consider --resolution 32")
    t1 = time.perf_counter()
    try:
        result = extract(points, model=model, tta=opt.tta, check_options=switched_off(opt.cloud_check),
                         recover=switched_off(opt.crease_recovery))
    except ValueError as exc:
        raise ValueError(exc if str(exc).startswith(str(job.input)) else f"{job.input}: {exc}") from None
    t2 = time.perf_counter()
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = side * float(np.linalg.norm((hi - lo) / side))  # the bounding-box diagonal, without overflow
    options = {"units": opt.units or "none"} if opt.fmt in _CAD else {
        "spacing": opt.spacing, "size": size, "samples": opt.samples, "binary": opt.binary}
    targets = [job.output] + ([job.plot] if job.plot else [])
    with staged(targets, force=opt.force) as tmp:
        result.save(tmp[job.output], **options)
        if job.plot:
            result.plot(tmp[job.plot], points=points, title=job.input.name)
    t3 = time.perf_counter()
    kinds: Dict[str, int] = {}
    for c in result.curves:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    summary = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "none"
    if opt.verbosity > 0 and report is not None:
        report(f"{job.input}: seconds: read {t1 - t0:.2f}, extract {t2 - t1:.2f} "
               f"({', '.join(f'{k} {v:.3f}' for k, v in result.timings.items())}), write {t3 - t2:.2f}")
    if not result.curves and opt.verbosity >= 0 and report is not None:
        report(f"nervecore extract: warning: {job.input}: no curves found")
    return f"{job.input}: {len(points)} points -> {len(result.curves)} curves ({summary})"


#: Point counts below which a resolution's packaged model is the wrong choice. The 64^3 file on
#: the held-out split (330 parts, 2026-12-15): at 4096 points param CD 0.0126 / F1 0.32 against
#: the 32^3 file's 0.0097 / 0.54, at 8192 HD 0.183 / F1 0.55 against 0.175 / 0.62, from 16384
#: points better on every figure (a 64^3 grid needs about a point per surface cube).
SPARSE_BELOW: Dict[int, int] = {64: 16384}


def _policy_line(name: Path, points, config) -> str:
    """What the input policy does to this cloud: how many repeated / near-repeated points merge."""
    import numpy as np

    from nervecore.input_policy import voxel_representatives
    from nervecore.grid import normalization_for

    if not config.input_voxel > 0:
        return f"{name}: {len(points)} points, input policy off (every point used)"
    g = normalization_for(points, extent=config.extent).to_grid(points)
    kept = len(voxel_representatives(g, config.input_voxel * 2.0 / config.resolution))
    exact = len(points) - len(np.unique(points, axis=0)) if len(points) <= 5_000_000 else -1
    return (f"{name}: {len(points)} points, {kept} after the input policy (one per voxel of "
            f"{config.input_voxel:g} cube edges): {len(points) - kept} repeated or near-repeated merged"
            + (f", {exact} exact duplicates among them" if exact >= 0 else ""))


# ---------------------------------------------------------------------- workers (Dask)
@functools.lru_cache(maxsize=4)
def _worker_model(backend: str, weights: Optional[str], threads: Optional[int]):
    """The model of a worker process, loaded once per (backend, weights)."""
    import nervecore
    from nervecore.threads import set_threads

    set_threads(threads)
    return nervecore.load_model(backend, weights)


def run_remote(job: Job, opt: Options) -> Tuple[str, str, List[str]]:
    """A worker's task: ``(status, line, messages)``, status "ok" (line: the summary), "failed"
    (line: the one-line error) or "bug" (line: the report line). Never raises."""
    from nervecore.cli import bug_report, user_error

    messages: List[str] = []
    try:
        model = _worker_model(opt.backend, opt.weights, opt.threads)
        return "ok", extract_one(job, model, opt, report=messages.append), messages
    except Exception as exc:  # noqa: BLE001 - classified below: a bug is reported as one (exit 70)
        msg = user_error(exc)
        if msg is None:
            return "bug", bug_report("extract", exc), messages
        return "failed", f"nervecore extract: error: {msg}", messages


# ---------------------------------------------------------------------- the command
def _packaged_weights(resolution: int) -> Path:
    """The packaged weights file of ``resolution`` (``nervecore/weights/default-r{R}.npz``)."""
    from nervecore.network import default_weights_path

    path = default_weights_path(resolution)
    if not path.is_file():
        have = sorted(int(f.stem.split("-r")[1]) for f in path.parent.glob("default-r*.npz") if f.stem.split("-r")[1].isdigit())
        raise UsageError(f"--resolution {resolution}: no packaged model at that resolution (packaged: "
                         f"{', '.join(map(str, have))}); pass --weights")
    return path


def run(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    import nervecore
    from nervecore.cli import EXIT_BUG, detail, say, warn

    t_import = time.perf_counter()
    if args.weights is None and args.resolution is not None:
        args.weights = _packaged_weights(args.resolution)

    jobs, missing, batch = plan(args)
    opt = options_of(args, output_path(jobs[0].input, args.output, args.format)[1])
    from nervecore.threads import set_threads

    set_threads(args.threads)  # before the backend is imported (XLA reads its flags then)
    t_plan = time.perf_counter()
    model = nervecore.load_model(args.backend, args.weights)  # bad weights: one line, before any input
    t_load = time.perf_counter()
    if args.resolution is not None and args.resolution != model.resolution:
        raise UsageError(
            f"the weights are for resolution {model.resolution}, not --resolution {args.resolution}; "
            "pass weights trained at that resolution"
        )
    if not batch:
        line = extract_one(jobs[0], model, opt, report=lambda m: print(m, file=sys.stderr, flush=True))
        print(line, flush=True)
        say(args, f"wrote {jobs[0].output}" + (f" and {jobs[0].plot}" if jobs[0].plot else "")
            + f" in {time.perf_counter() - t0:.2f} s")
        detail(args, f"seconds: import {t_import - t0:.2f}, checks {t_plan - t_import:.2f}, "
                     f"load model {t_load - t_plan:.2f}")
        return 0
    for spec in missing:
        print(f"nervecore extract: error: {spec}: no such file or no match", file=sys.stderr)
    failed, bugs = len(missing), 0
    with contextlib.ExitStack() as stack:
        client = None
        if args.scheduler is not None:  # connect (or start the cluster) before the progress bar
            from nervecore.cluster import dask_client

            client = stack.enter_context(dask_client(args.scheduler))
        failed, bugs = _batch(jobs, model, opt, client, failed)
    total = len(jobs) + len(missing)
    if failed or bugs:
        warn(args, f"{failed + bugs} of {total} inputs failed" + (f" ({bugs} internal errors)" if bugs else ""))
    else:
        say(args, f"wrote {len(jobs)} outputs" + (f" into {args.out_dir}" if args.out_dir else ""))
    return EXIT_BUG if bugs else (1 if failed else 0)


def _batch(jobs: List[Job], model, opt: Options, client, failed: int) -> Tuple[int, int]:
    """Run the jobs with a progress bar; (failed, internal errors) counts."""
    bugs = 0
    bar = _progress(len(jobs), quiet=opt.verbosity < 0)
    for status, line, messages in _results(jobs, model, opt, client):
        for m in messages:
            bar.write(m, file=sys.stderr)
        if status == "ok":
            bar.write(line, file=sys.stdout)
        else:
            bar.write(line, file=sys.stderr)
            failed += status == "failed"
            bugs += status == "bug"
        bar.update(1)
    bar.close()
    return failed, bugs


def _results(jobs: List[Job], model, opt: Options, client) -> Iterator[Tuple[str, str, List[str]]]:
    """``run_remote``'s answers for every job: here, one after the other with ``model``, or on
    the Dask ``client``'s cluster (each worker loads the model once), in the order they finish."""
    if client is None:
        for job in jobs:
            yield _run_here(job, model, opt)
        return
    from distributed import as_completed

    import dataclasses

    def absolute(job: Job) -> Job:  # workers may run in another folder (or on another machine)
        return Job(Path(os.path.abspath(job.input)), Path(os.path.abspath(job.output)),
                   None if job.plot is None else Path(os.path.abspath(job.plot)))

    if opt.weights is not None:
        opt = dataclasses.replace(opt, weights=os.path.abspath(opt.weights))
    futures = [client.submit(run_remote, absolute(job), opt, pure=False) for job in jobs]
    for fut in as_completed(futures):
        yield fut.result()


def _run_here(job: Job, model, opt: Options) -> Tuple[str, str, List[str]]:
    from nervecore.cli import bug_report, user_error

    messages: List[str] = []
    try:
        return "ok", extract_one(job, model, opt, report=messages.append), messages
    except Exception as exc:  # noqa: BLE001 - classified: a bug is reported as one (exit 70)
        msg = user_error(exc)
        if msg is None:
            return "bug", bug_report("extract", exc), messages
        return "failed", f"nervecore extract: error: {msg}", messages


class _Lines:
    """The progress bar's stand-in without tqdm (or with -q): messages only."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.done, self.quiet = total, 0, quiet

    def write(self, line: str, file=None) -> None:
        print(line, file=file, flush=True)

    def update(self, n: int) -> None:
        self.done += n
        if not self.quiet:
            print(f"[{self.done}/{self.total}]", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def _progress(total: int, quiet: bool):
    """A tqdm bar on stderr (silent with -q), or plain ``[i/n]`` lines without tqdm."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _Lines(total, quiet)
    return tqdm(total=total, file=sys.stderr, unit="file", disable=quiet, dynamic_ncols=True, leave=False)
