"""File output shared by the whole package: :func:`atomic_write` (from :mod:`nervecore.atomic`:
never a half-written or clobbered file) and feature curves to / from JSON, OBJ and PLY
(:func:`save_curves`, :func:`load_curves`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional, Tuple

from .atomic import atomic_write  # re-exported: the writers' one way to put a file in place

if TYPE_CHECKING:  # imported lazily at run time: io stays importable on its own
    from .curves import Curve
    from .grid import PWL

__all__ = ["atomic_write", "save_curves", "load_curves", "save_step", "sample_counts", "CURVE_FORMATS",
           "SAVE_FORMATS", "curves_diagonal", "DEFAULT_SPACING", "MAX_SAMPLES", "JSON_SCHEMA"]

#: File extensions :func:`load_curves` reads (and :func:`save_curves` writes).
CURVE_FORMATS = (".json", ".obj", ".ply")
#: Everything :func:`save_curves` writes: the curve formats plus the CAD ones (OpenCascade).
SAVE_FORMATS = CURVE_FORMATS + (".step", ".stp", ".iges", ".igs", ".brep")
_JSON_FORMAT = "nervecore.curves"
_JSON_VERSION = 1
#: Default distance between dense samples, as a fraction of the part's bounding-box diagonal.
DEFAULT_SPACING = 0.005
#: Dense samples per curve at most (a curve many diagonals long is not drawn finer than this).
MAX_SAMPLES = 1000
#: The JSON Schema of the ``nervecore.curves`` JSON file, shipped in the package.
JSON_SCHEMA = Path(__file__).with_name("curves.schema.json")


# ---------------------------------------------------------------------- curves
def _curve_format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in CURVE_FORMATS:
        raise ValueError(f"{path}: unknown curve file type {ext!r}; use one of {', '.join(CURVE_FORMATS)}")
    return ext


def sample_counts(curves, spacing: Optional[float] = None, size: Optional[float] = None,
                  max_samples: int = MAX_SAMPLES) -> List[int]:
    """Dense samples per curve: ``spacing`` x ``size`` apart (at least 2, at most ``max_samples``).

    ``spacing`` is a fraction of ``size``, the part's bounding-box diagonal (default
    :data:`DEFAULT_SPACING`); ``size`` defaults to the diagonal of the curves' own bounding box.
    The counts depend on the part's shape only, not on its units.
    """
    import math

    spacing = DEFAULT_SPACING if spacing is None else float(spacing)
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be a positive fraction of the part's diagonal, got {spacing!r}")
    if int(max_samples) < 2:
        raise ValueError(f"max_samples must be at least 2, got {max_samples!r}")
    curves = list(curves)
    if size is None:
        size = curves_diagonal(curves)
    size = float(size)
    if not (math.isfinite(size) and size >= 0):
        raise ValueError(f"the part's size must be finite, got {size!r}")
    out = []
    for c in curves:
        ratio = c.length / size if size > 0 else 0.0  # the curve's length in diagonals
        n = ratio / spacing if math.isfinite(ratio) else float(max_samples)
        out.append(int(min(max(2, math.ceil(n) + 1), int(max_samples))) if math.isfinite(n) else int(max_samples))
    return out


def curves_diagonal(curves, pwl=None) -> float:
    """Bounding-box diagonal of curves (their ends and a few samples) and a PWL's vertices."""
    import numpy as np

    parts = [c.sample(9) for c in curves]
    if pwl is not None and pwl.num_vertices:
        parts.append(pwl.vertices)
    if not parts:
        return 0.0
    a = np.concatenate(parts)
    lo, hi = a.min(axis=0), a.max(axis=0)
    ext = hi - lo
    m = float(np.abs(ext).max())
    return float(m * np.linalg.norm(ext / m)) if m > 0 else 0.0  # scaled: no overflow for huge parts


def save_curves(path: str | os.PathLike, curves: "List[Curve]", pwl: "Optional[PWL]" = None, *,
                spacing: Optional[float] = None, size: Optional[float] = None, samples: bool = True,
                max_samples: int = MAX_SAMPLES, binary: bool = False, units: str = "none") -> Path:
    """Write curves (and optionally the PWL graph they came from) atomically; the extension
    picks the format:

    - ``.json``: ``{"format": "nervecore.curves", "version": 1, "spacing", "pwl": {"vertices",
      "edges"}, "curves": [{"kind", "closed", "params", "points"}]}`` - parameters plus dense
      samples; ``pwl`` is null when not given; ``samples=False`` leaves the samples out
      (parametric data alone). Reads back exactly; the JSON Schema is :data:`JSON_SCHEMA`.
    - ``.obj``: ``v`` records and one ``l`` polyline record per curve (object ``curve_<i>``),
      the PWL edges as two-vertex ``l`` records in object ``pwl``.
    - ``.ply`` (ASCII, or binary little-endian with ``binary=True``): a vertex element and an
      edge element whose ``curve`` property (binary: an ``edge_curve`` element of the same
      length, so trimesh reads the edges) numbers the curve of each polyline edge (-1 for
      PWL edges).
    - ``.step`` / ``.stp``, ``.iges`` / ``.igs``, ``.brep``: exact B-Rep edges through
      OpenCascade (:func:`save_step`; ``pwl`` is not written); ``units`` labels the file.

    Dense samples are ``spacing`` x ``size`` apart: ``spacing`` a fraction of the part's
    bounding-box diagonal ``size`` (default :data:`DEFAULT_SPACING`; ``size`` defaults to the
    diagonal of the curves and the PWL), at most ``max_samples`` per curve - so a file's size
    does not depend on the part's units. OBJ and PLY keep the dense polylines only;
    :func:`load_curves` returns them as degree-1 B-splines. Returns the path written.
    """
    from .curves import Curve

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SAVE_FORMATS:
        raise ValueError(f"{path}: unknown curve file type {ext!r}; use one of {', '.join(SAVE_FORMATS)}")
    curves = list(curves)
    for i, c in enumerate(curves):
        if not isinstance(c, Curve):
            raise ValueError(f"{path}: curve {i} is a {type(c).__name__}, not a nervecore Curve")
    if ext not in CURVE_FORMATS:
        return save_step(path, curves, units=units)
    fmt = ext
    if not samples and fmt != ".json":
        raise ValueError(f"{path}: {fmt[1:].upper()} files hold the dense samples only; "
                         "without samples use .json or a CAD format")
    if size is None:
        size = curves_diagonal(curves, pwl)
    try:
        counts = sample_counts(curves, spacing, size, max_samples)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    step = (DEFAULT_SPACING if spacing is None else float(spacing)) * float(size)
    if fmt == ".json":
        import json

        doc = {
            "format": _JSON_FORMAT,
            "version": _JSON_VERSION,
            "spacing": step if samples else None,
            "pwl": None if pwl is None else {"vertices": pwl.vertices.tolist(), "edges": pwl.edges.tolist()},
            "curves": [dict(c.to_dict(), points=c.sample(n).tolist()) if samples else c.to_dict()
                       for c, n in zip(curves, counts)],
        }
        text = json.dumps(doc, allow_nan=False, separators=(",", ":"))
        with atomic_write(path, "w") as fh:
            fh.write(text)
        return path
    sampled = [c.sample(n) for c, n in zip(curves, counts)]
    if fmt == ".ply":
        return _save_ply(path, curves, sampled, pwl, binary)
    lines: List[str] = ["# nervecore feature curves: one polyline per curve, PWL edges in object 'pwl'"]
    base = 1
    for i, s in enumerate(sampled):
        lines.append(f"o curve_{i}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in s.tolist())
        idx = list(range(base, base + len(s)))
        if curves[i].closed:
            idx[-1] = idx[0]  # the repeated end point is the first vertex
        lines.append("l " + " ".join(map(str, idx)))
        base += len(s)
    if pwl is not None and pwl.num_vertices:
        lines.append("o pwl")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in pwl.vertices.tolist())
        lines.extend(f"l {a + base} {b + base}" for a, b in pwl.edges.tolist())
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def _save_ply(path: Path, curves, sampled, pwl, binary: bool) -> Path:
    import numpy as np

    verts = [s for s in sampled]
    edges = []
    start = 0
    for i, s in enumerate(sampled):
        k = np.arange(start, start + len(s) - 1)
        edges.append(np.stack([k, k + 1, np.full(len(k), i)], axis=1))
        start += len(s)
    if pwl is not None and pwl.num_vertices:
        verts.append(pwl.vertices)
        edges.append(np.column_stack([pwl.edges + start, np.full(len(pwl.edges), -1)]))
    v = np.concatenate(verts).astype(np.float64) if verts else np.zeros((0, 3))
    e = np.concatenate(edges).astype(np.int32) if edges else np.zeros((0, 3), np.int32)
    # binary: the curve numbers in an element of their own (trimesh reads a binary edge element
    # with a third property as 3-column edges and gives up)
    curve = ([f"element edge_curve {len(e)}"] if binary else []) + ["property int32 curve"]
    header = "\n".join(["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
                        "comment nervecore feature curves (edge curve = -1: PWL edge)",
                        f"element vertex {len(v)}", "property float64 x", "property float64 y", "property float64 z",
                        f"element edge {len(e)}", "property int32 vertex1", "property int32 vertex2",
                        *curve, "end_header"]) + "\n"
    with atomic_write(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(v.astype("<f8").tobytes())
            fh.write(e[:, :2].astype("<i4").tobytes())
            fh.write(e[:, 2].astype("<i4").tobytes())
        else:
            np.savetxt(fh, v, fmt="%.17g")
            np.savetxt(fh, e, fmt="%d")
    return path


def save_step(path: str | os.PathLike, curves: "List[Curve]", units: str = "none", format: Optional[str] = None) -> Path:
    """Curves as exact B-Rep edges in a STEP file (or IGES / BRep by ``format`` or extension).

    Lines, circles, arcs (trimmed circles) and B-splines (the fitted knots and control
    points) become one edge each, junctions shared vertices, all in one compound, with the
    numbers unchanged and the file labelled ``units`` (``"mm"``, ``"m"``, ``"inch"``, or
    ``"none"``: the formats' default label, millimetres). Needs OpenCascade
    (``pip install 'nervecore[cad]'``). Returns the path written.
    """
    from .cad_export import cad_format, write_cad

    path = Path(path)
    fmt = format or cad_format(path) or "step"
    return write_cad(path, curves, fmt, units)


def load_curves(path: str | os.PathLike) -> "Tuple[List[Curve], Optional[PWL]]":
    """Read a file written by :func:`save_curves`: ``(curves, pwl)``, ``pwl`` None if absent.

    JSON gives the parametric curves back; OBJ / PLY give each polyline as a degree-1
    B-spline through its vertices. Raises ``FileNotFoundError`` or a ``ValueError`` naming
    the file and the problem.
    """
    path = Path(path)
    fmt = _curve_format(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such curve file")
    try:
        if fmt == ".ply":
            return _load_ply(path.read_bytes())
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ValueError("not a text file") from None
        if fmt == ".json":
            return _load_json(text)
        return _load_obj(text)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except (KeyError, IndexError, TypeError) as exc:
        raise ValueError(f"{path}: malformed {fmt[1:].upper()} curve file ({type(exc).__name__}: {exc})") from None


def _polyline_curve(pts) -> "Curve":
    """A polyline as the degree-1 B-spline through its vertices (chord-length knots)."""
    import numpy as np

    from .curves import Curve

    p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        raise ValueError("a curve polyline needs at least 2 points")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if not s[-1] > 0:
        s = np.arange(len(p), dtype=np.float64)
    u = s / s[-1]
    # Repeated points make zero-length knot spans; nudge them so the knots stay increasing.
    u = np.maximum.accumulate(u + np.arange(len(u)) * 1e-15)
    t = np.concatenate([[u[0]], u, [u[-1]]])
    return Curve.bspline(1, t, p, closed=bool(np.array_equal(p[0], p[-1])) and len(p) > 2)


def _load_json(text: str):
    import json

    import numpy as np

    from .curves import Curve
    from .grid import PWL

    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != _JSON_FORMAT:
        raise ValueError(f"not a {_JSON_FORMAT} file (format field {doc.get('format') if isinstance(doc, dict) else None!r})")
    if doc.get("version") != _JSON_VERSION:
        raise ValueError(f"unsupported {_JSON_FORMAT} version {doc.get('version')!r} (this reader knows {_JSON_VERSION})")
    if not isinstance(doc.get("curves"), list):
        raise ValueError("'curves' must be a list")
    curves = [Curve.from_dict(c) for c in doc["curves"]]
    pwl = None
    if doc.get("pwl") is not None:
        g = doc["pwl"]
        pwl = PWL(np.asarray(g["vertices"], dtype=np.float64), np.asarray(g["edges"], dtype=np.int64))
    return curves, pwl


def _floats(parts, what: str):
    try:
        return [float(x) for x in parts]
    except ValueError:
        raise ValueError(f"bad number in {what}: {' '.join(parts)!r}") from None


def _load_obj(text: str):
    import numpy as np

    from .grid import PWL

    verts: List[List[float]] = []
    groups: List[Tuple[str, List[List[int]]]] = [("", [])]
    for n, raw in enumerate(text.splitlines(), 1):
        parts = raw.split("#", 1)[0].split()
        if not parts:
            continue
        if parts[0] == "v":
            if len(parts) < 4:
                raise ValueError(f"line {n}: a 'v' record needs x y z")
            verts.append(_floats(parts[1:4], f"line {n}"))
        elif parts[0] == "o":
            groups.append((" ".join(parts[1:]), []))
        elif parts[0] == "l":
            try:
                idx = [int(p.split("/")[0]) for p in parts[1:]]
            except ValueError:
                raise ValueError(f"line {n}: bad vertex index in {raw.strip()!r}") from None
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]  # 1-based; negative = relative
            if any(i < 0 or i >= len(verts) for i in idx) or len(idx) < 2:
                raise ValueError(f"line {n}: 'l' record indexes missing vertices or has < 2 of them")
            groups[-1][1].append(idx)
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    curves, pwl = [], None
    for name, recs in groups:
        if name == "pwl":
            used = sorted({i for r in recs for i in r})
            remap = {old: new for new, old in enumerate(used)}
            edges = [(remap[a], remap[b]) for r in recs for a, b in zip(r[:-1], r[1:])]
            pwl = PWL(v[used], np.asarray(edges, dtype=np.int64).reshape(-1, 2))
        else:
            curves.extend(_polyline_curve(v[r]) for r in recs)
    return curves, pwl


_PLY_DTYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
               "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
               "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _load_ply(raw: bytes):
    import numpy as np

    from .grid import PWL

    if raw.split(b"\n", 1)[0].strip() != b"ply":
        raise ValueError("not a PLY file (no 'ply' magic line)")
    end = raw.find(b"end_header")
    if end < 0:
        raise ValueError("PLY header has no end_header")
    body = raw.find(b"\n", end) + 1 or len(raw)
    elements: List[Tuple[str, int, List[Tuple[str, str]]]] = []
    fmt = "ascii"
    for n, line in enumerate(raw[:end].decode("ascii", errors="replace").splitlines()[1:], 2):
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1] if len(parts) > 1 else ""
            if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise ValueError(f"unknown PLY format {' '.join(parts[1:])!r}")
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise ValueError(f"line {n}: property before any element")
            if parts[1] == "list" or parts[1] not in _PLY_DTYPES:
                raise ValueError(f"line {n}: unsupported PLY property {' '.join(parts[1:])!r}")
            elements[-1][2].append((parts[-1], _PLY_DTYPES[parts[1]]))
    data = {}
    if fmt == "ascii":
        rows = [r.split() for r in raw[body:].decode("utf-8").splitlines() if r.strip()]
        at = 0
        for name, count, props in elements:
            block = rows[at : at + count]
            if len(block) < count:
                raise ValueError(f"PLY element {name!r} promises {count} rows, file has {len(block)}")
            data[name] = ([p for p, _ in props], np.asarray(
                [_floats(r[: len(props)], f"PLY {name} row") for r in block]).reshape(count, len(props)))
            at += count
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        at = body
        for name, count, props in elements:
            dt = np.dtype([(p, order + t) for p, t in props])
            if len(raw) - at < dt.itemsize * count:
                raise ValueError(f"PLY element {name!r} promises {count} rows, the file is truncated")
            rec = np.frombuffer(raw, dtype=dt, count=count, offset=at)
            at += dt.itemsize * count
            data[name] = ([p for p, _ in props], np.stack([rec[p].astype(np.float64) for p, _ in props], axis=1)
                          if props else np.zeros((count, 0)))
    if "vertex" not in data:
        raise ValueError("PLY file has no vertex element")
    vp, vd = data["vertex"]
    try:
        v = vd[:, [vp.index("x"), vp.index("y"), vp.index("z")]]
    except ValueError:
        raise ValueError("PLY vertex element needs x, y, z properties") from None
    curves, pwl = [], None
    if "edge" in data:
        ep, ed = data["edge"]
        try:
            a, b = ed[:, ep.index("vertex1")].astype(np.int64), ed[:, ep.index("vertex2")].astype(np.int64)
        except ValueError:
            raise ValueError("PLY edge element needs vertex1, vertex2 properties") from None
        if len(a) and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= len(v)):
            raise ValueError("PLY edges index missing vertices")
        cid = np.full(len(a), -1)
        if "curve" in ep:
            cid = ed[:, ep.index("curve")].astype(np.int64)
        elif "edge_curve" in data and "curve" in data["edge_curve"][0]:  # binary files
            cp, cd = data["edge_curve"]
            if len(cd) != len(a):
                raise ValueError(f"PLY edge_curve element has {len(cd)} rows for {len(a)} edges")
            cid = cd[:, cp.index("curve")].astype(np.int64)
        for c in np.unique(cid[cid >= 0]).tolist():
            sel = np.flatnonzero(cid == c)
            chain = [int(a[sel[0]])] + [int(b[k]) for k in sel]
            curves.append(_polyline_curve(v[chain]))
        sel = cid < 0
        if sel.any():
            used = np.unique(np.concatenate([a[sel], b[sel]]))
            remap = np.full(len(v), -1)
            remap[used] = np.arange(len(used))
            pwl = PWL(v[used], np.stack([remap[a[sel]], remap[b[sel]]], axis=1))
    return curves, pwl
