"""File output shared by the whole package: atomic writes that never leave a half-written file,
and feature curves to / from JSON, OBJ and PLY (:func:`save_curves`, :func:`load_curves`)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, TYPE_CHECKING, Iterator, List, Optional, Tuple

if TYPE_CHECKING:  # imported lazily at run time: io stays importable on its own
    from .curves import Curve
    from .pwl import PWL

__all__ = ["atomic_write", "save_curves", "load_curves", "CURVE_FORMATS"]

#: File extensions :func:`save_curves` / :func:`load_curves` understand.
CURVE_FORMATS = (".json", ".obj", ".ply")
_JSON_FORMAT = "nervecore.curves"
_JSON_VERSION = 1
# Dense samples written for every curve are at most this far apart (file units).
_SAMPLE_SPACING = 0.005


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it over ``path`` only if the block succeeds.

    A crash or an exception inside the block leaves an existing ``path`` untouched.
    """
    path = Path(path)
    if "w" not in mode:
        raise ValueError(f"atomic_write needs a write mode, got {mode!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, _final_mode(path))  # mkstemp makes 0600; give the file normal permissions
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _final_mode(path: Path) -> int:
    """The replaced file's permissions, or the default ``0o666 & ~umask`` for a new file."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


# ---------------------------------------------------------------------- curves
def _curve_format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in CURVE_FORMATS:
        raise ValueError(f"{path}: unknown curve file type {ext!r}; use one of {', '.join(CURVE_FORMATS)}")
    return ext


def save_curves(path: str | os.PathLike, curves: "List[Curve]", pwl: "Optional[PWL]" = None) -> Path:
    """Write curves (and optionally the PWL graph they came from) atomically; the extension
    picks the format:

    - ``.json``: ``{"format": "nervecore.curves", "version": 1, "pwl": {"vertices", "edges"},
      "curves": [{"kind", "closed", "params", "points"}]}`` - parameters plus dense samples
      (<= 0.005 apart); ``pwl`` is null when not given. Reads back exactly.
    - ``.obj``: ``v`` records and one ``l`` polyline record per curve (object ``curve_<i>``),
      the PWL edges as two-vertex ``l`` records in object ``pwl``.
    - ``.ply`` (ASCII): a vertex element and an edge element whose ``curve`` property numbers
      the curve of each polyline edge (-1 for PWL edges).

    OBJ and PLY keep the dense polylines only; :func:`load_curves` returns them as degree-1
    B-splines. Returns the path written.
    """
    from .curves import Curve

    path = Path(path)
    fmt = _curve_format(path)
    curves = list(curves)
    for i, c in enumerate(curves):
        if not isinstance(c, Curve):
            raise ValueError(f"{path}: curve {i} is a {type(c).__name__}, not a nervecore Curve")
    samples = [c.sample_spacing(_SAMPLE_SPACING) for c in curves]
    if fmt == ".json":
        import json

        doc = {
            "format": _JSON_FORMAT,
            "version": _JSON_VERSION,
            "pwl": None if pwl is None else {"vertices": pwl.vertices.tolist(), "edges": pwl.edges.tolist()},
            "curves": [dict(c.to_dict(), points=s.tolist()) for c, s in zip(curves, samples)],
        }
        with atomic_write(path, "w") as fh:
            json.dump(doc, fh, allow_nan=False)
        return path
    lines: List[str] = []
    if fmt == ".obj":
        lines.append("# nervecore feature curves: one polyline per curve, PWL edges in object 'pwl'")
        base = 1
        for i, s in enumerate(samples):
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
    else:
        verts: List[List[float]] = []
        edges: List[Tuple[int, int, int]] = []
        for i, s in enumerate(samples):
            start = len(verts)
            verts.extend(s.tolist())
            for k in range(len(s) - 1):
                edges.append((start + k, start + k + 1, i))
        if pwl is not None:
            start = len(verts)
            verts.extend(pwl.vertices.tolist())
            edges.extend((a + start, b + start, -1) for a, b in pwl.edges.tolist())
        lines += ["ply", "format ascii 1.0", "comment nervecore feature curves (edge curve = -1: PWL edge)",
                  f"element vertex {len(verts)}", "property float64 x", "property float64 y", "property float64 z",
                  f"element edge {len(edges)}", "property int32 vertex1", "property int32 vertex2",
                  "property int32 curve", "end_header"]
        lines.extend(f"{x:.17g} {y:.17g} {z:.17g}" for x, y, z in verts)
        lines.extend(f"{a} {b} {c}" for a, b, c in edges)
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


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
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file") from None
    try:
        if fmt == ".json":
            return _load_json(text)
        if fmt == ".obj":
            return _load_obj(text)
        return _load_ply(text)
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
    from .pwl import PWL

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

    from .pwl import PWL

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


def _load_ply(text: str):
    import numpy as np

    from .pwl import PWL

    lines = text.splitlines()
    if not lines or lines[0].strip() != "ply":
        raise ValueError("not a PLY file (no 'ply' magic line)")
    elements: List[Tuple[str, int, List[str]]] = []
    body = None
    for n, raw in enumerate(lines[1:], 2):
        parts = raw.split()
        if not parts:
            continue
        if parts[0] == "format" and parts[1:2] != ["ascii"]:
            raise ValueError(f"only ASCII PLY is supported, got format {' '.join(parts[1:])!r}")
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise ValueError(f"line {n}: property before any element")
            elements[-1][2].append(parts[-1])
        elif parts[0] == "end_header":
            body = n
            break
    if body is None:
        raise ValueError("PLY header has no end_header")
    rows = [r.split() for r in lines[body:] if r.strip()]
    data = {}
    at = 0
    for name, count, props in elements:
        block = rows[at : at + count]
        if len(block) < count:
            raise ValueError(f"PLY element {name!r} promises {count} rows, file has {len(block)}")
        data[name] = (props, np.asarray([_floats(r[: len(props)], f"PLY {name} row") for r in block]).reshape(count, len(props)))
        at += count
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
        cid = ed[:, ep.index("curve")].astype(np.int64) if "curve" in ep else np.full(len(a), -1)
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
