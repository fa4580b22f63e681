"""``nervecore extract``: a point cloud (or mesh) file in, its sharp feature curves out.

Reads .ply (ascii/binary), .xyz/.txt, .npy, .npz (key ``points``) or .obj point clouds; a .ply or
.obj with faces, or an .stl / .off file (with trimesh installed), is a mesh, whose surface is
sampled (32768 area-weighted points, said on stderr). Runs the network, refines the PWL graph,
fits lines/circles/arcs/B-splines and writes them in the input's frame and units: the
``nervecore.curves`` JSON (PWL + curves + dense samples), OBJ or PLY polylines, or exact B-Rep
edges in STEP / IGES / BRep (OpenCascade, ``pip install 'nervecore[cad]'``). Dense samples are
``--spacing`` x the part's bounding-box diagonal apart (at most 1000 per curve), so output sizes
do not depend on the part's units.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import UsageError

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
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "extract",
        help="point cloud file -> feature curves (JSON/OBJ/PLY) and an optional picture",
        description=__doc__,
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", type=Path, help="point cloud or mesh: .ply .xyz .txt .npy .npz .obj .stl .off")
    p.add_argument("-o", "--output", type=Path,
                   help="output file (default: INPUT's name, extension included, + .curves.FORMAT)")
    p.add_argument("--backend", default="numpy",
                   help="network backend: numpy (the forward pass in plain NumPy: no framework to import, the "
                        "fastest start; torch's outputs to 1e-5), torch or jax (default: numpy)")
    p.add_argument("--weights", type=Path, help="weight file (default: the packaged model)")
    p.add_argument("--resolution", type=int, help="grid resolution the weights must have (a check)")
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
    p.add_argument("--plot", type=Path, help="also write a picture: .png (matplotlib) or .html (interactive)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--tta", type=int, default=1, metavar="K",
                   help="average the network over K symmetric copies of the cloud (flips first, 1..48; "
                        "about K times the network time; default: 1 = off)")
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


def run(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    import numpy as np

    import nervecore
    from nervecore.cli import detail, say, warn
    from nervecore.data import read_points
    from nervecore.pipeline import extract
    from nervecore.grid import check_scale

    t_import = time.perf_counter()
    if not args.input.is_file():
        raise FileNotFoundError(f"{args.input}: no such file")
    if args.output is not None and _same_file(args.input, args.output):
        raise UsageError(f"refusing to overwrite the input {args.input}: choose another --output")
    out, fmt = output_path(args.input, args.output, args.format)
    _check_options(args, fmt)
    for target in [out] + ([args.plot] if args.plot else []):
        if _same_file(args.input, target):
            raise UsageError(f"refusing to overwrite the input {args.input} with {target}")
        if target.exists() and not args.force:
            raise UsageError(f"{target} exists; pass --force to replace it")
    if not 1 <= args.tta <= 48:
        raise UsageError(f"--tta must lie in 1..48 (1 = off), got {args.tta}")
    if args.plot and args.plot.suffix.lower() not in (".png", ".html", ".htm"):
        raise UsageError(f"--plot {args.plot}: use a .png or .html file name")
    points = read_points(args.input, n_points=args.mesh_points, report=lambda m: say(args, m))
    side = check_scale(points, name=str(args.input))
    t_read = time.perf_counter()
    from nervecore.threads import set_threads

    set_threads(args.threads)  # before the backend is imported (XLA reads its flags then)
    model = nervecore.load_model(args.backend, args.weights)
    if args.resolution is not None and args.resolution != model.resolution:
        raise UsageError(
            f"the weights are for resolution {model.resolution}, not --resolution {args.resolution}; "
            "pass weights trained at that resolution"
        )
    t_load = time.perf_counter()
    result = extract(points, model=model, tta=args.tta)
    t_run = time.perf_counter()
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = side * float(np.linalg.norm((hi - lo) / side))  # the bounding-box diagonal, without overflow
    options = {"units": args.units or "none"} if fmt in _CAD else {
        "spacing": args.spacing, "size": size, "samples": args.samples, "binary": args.binary}
    result.save(out, **options)
    if args.plot:
        result.plot(args.plot, points=points, title=args.input.name)
    t_write = time.perf_counter()
    kinds = {}
    for c in result.curves:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    summary = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "none"
    print(f"{args.input}: {len(points)} points -> {len(result.curves)} curves ({summary})")
    say(args, f"wrote {out}" + (f" and {args.plot}" if args.plot else "") + f" in {t_write - t0:.2f} s")
    detail(args, f"seconds: import {t_import - t0:.2f}, read {t_read - t_import:.2f}, load model "
                 f"{t_load - t_read:.2f}, extract {t_run - t_load:.2f} "
                 f"({', '.join(f'{k} {v:.3f}' for k, v in result.timings.items())}), write {t_write - t_run:.2f}")
    if not result.curves:
        warn(args, f"{args.input}: no curves found")
    return 0
