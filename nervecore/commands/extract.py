"""``nervecore extract``: a point cloud file in, its sharp feature curves out.

Reads .ply (ascii/binary), .xyz/.txt, .npy, .npz (key ``points``) or .obj vertices, runs the
network, refines the PWL graph, fits lines/circles/arcs/B-splines and writes them, in the
input's frame, as ``nervecore.curves`` JSON (PWL + curves), OBJ or PLY.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import UsageError

FORMATS = ("json", "obj", "ply")

EXAMPLES = """examples:
  nervecore extract part.ply -o part.json
  nervecore extract scan.xyz -o scan.obj --backend jax
  nervecore extract part.npy -o part.json --plot part.html
  nervecore extract part.ply --format ply            (writes part.curves.ply beside the input)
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
    p.add_argument("input", type=Path, help="point cloud: .ply .xyz .txt .npy .npz .obj")
    p.add_argument("-o", "--output", type=Path, help="output file (default: INPUT's name + .curves.FORMAT)")
    p.add_argument("--backend", default="torch", help="network backend: torch or jax (default: torch)")
    p.add_argument("--weights", type=Path, help="weight file (default: the packaged model)")
    p.add_argument("--resolution", type=int, help="grid resolution the weights must have (a check)")
    p.add_argument("--format", choices=FORMATS, help="output format (default: from --output's extension, else json)")
    p.add_argument("--plot", type=Path, help="also write a picture: .png (matplotlib) or .html (interactive)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--tta", type=int, default=1, metavar="K",
                   help="average the network over K symmetric copies of the cloud (flips first, 1..48; "
                        "about K times the network time; default: 1 = off)")
    p.set_defaults(run=run)


def output_path(input_path: Path, output, fmt) -> tuple[Path, str]:
    """Resolve the output file and its format; refuse anything that would touch the input."""
    if output is None:
        fmt = fmt or "json"
        output = input_path.with_name(f"{input_path.stem}.curves.{fmt}")
    else:
        ext = output.suffix.lower().lstrip(".")
        if fmt is None:
            if ext not in FORMATS:
                raise UsageError(f"cannot tell the format of {output}: use a .json/.obj/.ply name or --format")
            fmt = ext
        elif ext != fmt:
            raise UsageError(f"{output} does not end in .{fmt} (--format {fmt})")
    return output, fmt


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (b.exists() and a.samefile(b))
    except OSError:
        return False


def run(args: argparse.Namespace) -> int:
    import time

    import nervecore
    from nervecore.data import read_points
    from nervecore.pipeline import extract

    t0 = time.perf_counter()
    if not args.input.is_file():
        raise FileNotFoundError(f"{args.input}: no such file")
    if args.output is not None and _same_file(args.input, args.output):
        raise UsageError(f"refusing to overwrite the input {args.input}: choose another --output")
    out, fmt = output_path(args.input, args.output, args.format)
    for target in [out] + ([args.plot] if args.plot else []):
        if _same_file(args.input, target):
            raise UsageError(f"refusing to overwrite the input {args.input} with {target}")
        if target.exists() and not args.force:
            raise UsageError(f"{target} exists; pass --force to replace it")
    if not 1 <= args.tta <= 48:
        raise UsageError(f"--tta must lie in 1..48 (1 = off), got {args.tta}")
    if args.plot and args.plot.suffix.lower() not in (".png", ".html", ".htm"):
        raise UsageError(f"--plot {args.plot}: use a .png or .html file name")
    points = read_points(args.input)
    model = nervecore.load_model(args.backend, args.weights)
    if args.resolution is not None and args.resolution != model.resolution:
        raise UsageError(
            f"the weights are for resolution {model.resolution}, not --resolution {args.resolution}; "
            "pass weights trained at that resolution"
        )
    result = extract(points, model=model, tta=args.tta)
    result.save(out)
    if args.plot:
        result.plot(args.plot, points=points, title=args.input.name)
    kinds = {}
    for c in result.curves:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    summary = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "none"
    print(f"{args.input}: {len(points)} points -> {len(result.curves)} curves ({summary})")
    print(f"wrote {out}" + (f" and {args.plot}" if args.plot else "") + f" in {time.perf_counter() - t0:.2f} s")
    if not result.curves:
        print("warning: no curves found")
    return 0
