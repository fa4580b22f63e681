"""Reading and writing point clouds and samples; STEP files and ABC meshes as :class:`Shape`.

* ``read_points`` / ``write_points``: .ply (ascii, binary little/big endian), .xyz/.txt,
  .npy, .npz (key ``points``), .obj; a .ply / .obj with faces (and .stl / .off, read through
  trimesh when it is installed) is a mesh, whose surface is sampled (``read_mesh`` gives the
  mesh itself).
* ``save_sample`` / ``load_sample``: the project's compressed .npz sample (points, curves,
  kinds, normals, transform); ``load_sample`` also reads the dev set's files.
* ``from_step``: a STEP file through OpenCascade, with the ground truth of :mod:`.brep`.
* ``from_abc``: an ABC ``*_trimesh_*.obj`` mesh and its ``*_features_*.yml`` file.

Errors a user can fix raise ``FileNotFoundError`` or ``ValueError`` naming the file and the problem.
"""

from __future__ import annotations

import io
import json
import os
import re
import warnings
import zipfile
import zlib
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

from ..io import atomic_write
from ..quiet import QuietStdout
from ..safe_npz import inspect_npz, load_npy, load_npz
from ..grid import Normalization
from .brep import BRepOptions, require_ocp, sample_surface, shape_from_brep
from .shape import Shape, kind_code, kind_from_code, normalize_together

__all__ = [
    "MIN_POINTS",
    "POINT_FORMATS",
    "read_points",
    "write_points",
    "save_sample",
    "load_sample",
    "read_obj_mesh",
    "read_mesh",
    "MESH_FORMATS",
    "MESH_POINTS",
    "from_step",
    "from_abc",
]

#: Fewer points than this cannot describe a part's surface.
MIN_POINTS = 64
POINT_FORMATS = (".ply", ".xyz", ".txt", ".npy", ".npz", ".obj", ".stl", ".off")
#: Formats read as meshes (.ply / .obj only when they have faces); .stl / .off need trimesh.
MESH_FORMATS = (".ply", ".obj", ".stl", ".off")
#: Surface samples drawn from a mesh by default (the network's training clouds have 32768).
MESH_POINTS = 32768
SAMPLE_VERSION = 1


# ----------------------------------------------------------------------------- point clouds


def read_points(path, min_points: int = MIN_POINTS, mesh: str = "sample", n_points: int = MESH_POINTS,
                seed: int = 0, report=None) -> np.ndarray:
    """Points (N, 3) float64 from a .ply, .xyz/.txt, .npy, .npz (key ``points``), .obj, .stl or .off file.

    .xyz/.txt files hold 3 columns (x y z) or 6 (x y z nx ny nz; the normals are dropped).
    A file with faces (.ply / .obj with a face element, .stl, .off) is a mesh: with
    ``mesh="sample"`` (the default) its surface is sampled, ``n_points`` area-weighted
    points (``seed``), and ``report(message)`` is told so; ``mesh="vertices"`` returns its
    vertices. A point cloud stays a point cloud. .stl and .off files are read with trimesh.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a point-cloud file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if mesh not in ("sample", "vertices"):
        raise ValueError(f"mesh must be 'sample' or 'vertices', got {mesh!r}")
    suffix = path.suffix.lower()
    readers = {".ply": _read_ply, ".xyz": _read_xyz, ".txt": _read_xyz, ".npy": _read_npy,
               ".npz": _read_npz, ".obj": _read_obj_vertices}
    if suffix not in readers and suffix not in MESH_FORMATS:
        raise ValueError(f"{path}: unknown point-cloud format {suffix!r}; expected one of {POINT_FORMATS}")
    try:
        if suffix in MESH_FORMATS:
            verts, tris = read_mesh(path)
            if len(tris) == 0 or mesh == "vertices":
                pts = verts
            else:
                pts = _sample_mesh(verts, tris, int(n_points), seed, path)
                if report is not None:
                    report(f"{path}: a mesh of {len(verts)} vertices and {len(tris)} triangles; "
                           f"sampled {len(pts)} points of its surface (area-weighted)")
        else:
            pts = readers[suffix](path)
    except (ValueError, ImportError) as exc:
        if str(exc).startswith(str(path)):
            raise
        raise (ImportError if isinstance(exc, ImportError) else ValueError)(f"{path}: cannot read points ({exc})") from exc
    except Exception as exc:  # a corrupt file: say which and why, no deep traceback
        raise ValueError(f"{path}: cannot read points ({type(exc).__name__}: {exc})") from exc
    return _check_points(pts, path, min_points)


def _sample_mesh(verts: np.ndarray, tris: np.ndarray, n: int, seed: int, path) -> np.ndarray:
    if n < 1:
        raise ValueError(f"n_points must be positive, got {n}")
    if not np.all(np.isfinite(verts)):
        raise ValueError(f"{path}: mesh vertices contain NaN or inf")
    try:
        pts, _ = sample_surface(verts, tris, n, np.random.default_rng(seed))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return pts


def read_mesh(path) -> Tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (T, 3) of a .ply, .obj, .stl or .off file (T = 0 for a
    point cloud); polygons are fanned into triangles. .stl and .off need trimesh."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        return read_obj_mesh(path)
    if suffix == ".ply":
        return _read_ply(path, faces=True)
    if suffix in (".stl", ".off"):
        try:
            import trimesh
        except ImportError:
            raise ImportError(f"{path}: reading {suffix} files needs trimesh: pip install 'nervecore[mesh]'") from None
        try:
            m = trimesh.load(str(path), file_type=suffix[1:], force="mesh", process=False)
        except Exception as exc:
            raise ValueError(f"{path}: not a readable {suffix} mesh ({type(exc).__name__}: {exc})") from None
        return np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3), np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)
    raise ValueError(f"{path}: not a mesh format ({', '.join(MESH_FORMATS)})")


def _check_points(pts, path, min_points: int) -> np.ndarray:
    kind = getattr(pts, "dtype", np.dtype("f8")).kind
    if kind == "c":
        raise ValueError(f"{path}: points are complex numbers ({pts.dtype}); give real x, y, z coordinates")
    if kind not in "iuf":
        raise ValueError(f"{path}: points are not numbers (dtype {pts.dtype}); give x, y, z coordinates")
    try:
        arr = np.asarray(pts, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: points are not numeric ({exc})") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{path}: points must have 3 columns (x, y, z), got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise ValueError(f"{path}: {bad} points contain NaN or inf")
    if len(arr) < min_points:
        raise ValueError(f"{path}: {len(arr)} points, need at least {min_points}")
    return arr


def _unprefixed(path: Path, exc: ValueError) -> ValueError:
    """``PATH: cannot read points (why)`` from a ``PATH: why`` of :mod:`nervecore.safe_npz`."""
    msg = str(exc)
    return ValueError(f"{path}: cannot read points ({msg[len(str(path)) + 2:] if msg.startswith(str(path)) else msg})")


def _read_npy(path: Path) -> np.ndarray:
    try:
        return load_npy(path)
    except ValueError as exc:
        raise _unprefixed(path, exc) from None


def _read_npz(path: Path) -> np.ndarray:
    try:
        return load_npz(path, ["points"])["points"]
    except ValueError as exc:
        raise _unprefixed(path, exc) from None
    except KeyError:
        keys = inspect_npz(path)
        raise ValueError(f"{path}: no 'points' array (keys: {', '.join(keys) or 'none'})") from None


def _read_xyz(path: Path) -> np.ndarray:
    """np.loadtxt's C parser on the whole file (commas as separators allowed); the
    line-by-line reader below only runs to name the line of a malformed file."""
    arr = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty file: the checks below say so
        try:
            arr = np.loadtxt(path, comments="#", dtype=np.float64, ndmin=2, encoding="utf-8-sig")
        except (ValueError, UnicodeDecodeError):
            try:
                with open(path, "r", encoding="utf-8-sig", errors="strict") as fh:
                    text = fh.read()
            except UnicodeDecodeError:
                raise ValueError(f"{path}: not a text file of x y z rows (not UTF-8)") from None
            if "," in text:
                try:
                    arr = np.loadtxt(io.StringIO(text.replace(",", " ")), comments="#", dtype=np.float64, ndmin=2)
                except ValueError:
                    pass
    if arr is None or (arr.size and arr.shape[1] not in (3, 6)):
        try:
            with open(path, "r", encoding="utf-8-sig", errors="strict") as fh:
                text = fh.read()
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not a text file of x y z rows (not UTF-8)") from None
        return _read_xyz_lines(path, text.replace(",", " "))
    if arr.size == 0:
        return arr.reshape(-1, 3)
    return np.ascontiguousarray(arr[:, :3])


def _read_xyz_lines(path: Path, text: str) -> np.ndarray:
    rows = []
    ncols = None
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if ncols is None:
            ncols = len(fields)
            if ncols not in (3, 6):
                raise ValueError(
                    f"{path}: line {lineno} has {ncols} columns; expected 3 (x y z) or 6 (x y z nx ny nz)"
                )
        elif len(fields) != ncols:
            raise ValueError(f"{path}: line {lineno} has {len(fields)} columns, earlier lines {ncols}")
        try:
            rows.append([float(v) for v in fields[:ncols]])
        except ValueError:
            raise ValueError(f"{path}: line {lineno} is not numeric: {line[:60]!r}") from None
    return np.array(rows, dtype=np.float64).reshape(-1, ncols or 3)[:, :3]


def _read_obj_vertices(path: Path) -> np.ndarray:
    return read_obj_mesh(path, faces=False)[0]


def read_obj_mesh(path, faces: bool = True) -> Tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (T, 3) (polygons fanned) of a Wavefront .obj file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, "r", encoding="utf-8-sig", errors="replace") as fh:
        lines = fh.read().splitlines()
    vlines = [ln[2:] for ln in lines if ln.startswith("v ")]
    flines = [ln[2:] for ln in lines if ln.startswith("f ")] if faces else []
    try:  # the C parser first; the loop below names the line of a malformed file
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            v = np.loadtxt(vlines, dtype=np.float64, usecols=(0, 1, 2), ndmin=2).reshape(-1, 3)
        t = np.zeros((0, 3), dtype=np.int64)
        if flines:
            plain = [re.sub(r"/\S*", "", ln) for ln in flines]
            t = np.loadtxt(plain, dtype=np.int64, ndmin=2)
            if t.shape[1] != 3:
                raise ValueError("not all triangles")
            if not (t > 0).all():
                raise ValueError("relative (negative) indices depend on the order: the loop reads them")
            t = t - 1
    except ValueError:
        v, t = _read_obj_lines(path, lines, faces)
    if len(t) and (t.min() < 0 or t.max() >= len(v)):
        raise ValueError(f"{path}: a face refers to a vertex that does not exist")
    return v, t


def _read_obj_lines(path: Path, lines, faces: bool) -> Tuple[np.ndarray, np.ndarray]:
    verts, tris = [], []
    for lineno, line in enumerate(lines, 1):
        if line.startswith("v "):
            fields = line.split()
            if len(fields) < 4:
                raise ValueError(f"{path}: line {lineno}: a vertex needs x y z")
            try:
                verts.append((float(fields[1]), float(fields[2]), float(fields[3])))
            except ValueError:
                raise ValueError(f"{path}: line {lineno} is not numeric: {line.strip()[:60]!r}") from None
        elif faces and line.startswith("f "):
            try:
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: bad face {line.strip()[:60]!r}") from None
            n = len(verts)
            idx = [i - 1 if i > 0 else n + i for i in idx]
            for k in range(1, len(idx) - 1):
                tris.append((idx[0], idx[k], idx[k + 1]))
    v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    t = np.array(tris, dtype=np.int64).reshape(-1, 3)
    return v, t


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(path: Path, faces: bool = False):
    """Vertices of a PLY file; with ``faces``, ``(vertices, triangles)`` (T = 0 without a face
    element right after the vertices; polygons fanned)."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        if fh.readline().strip().removeprefix(b"\xef\xbb\xbf") != b"ply":
            raise ValueError(f"{path}: not a PLY file (no 'ply' magic line)")
        fmt, elements = None, []  # elements: [name, count, [(prop, numpy type or 'list:COUNT:INDEX')]]
        while True:
            raw = fh.readline()
            if not raw:
                raise ValueError(f"{path}: PLY header has no 'end_header'")
            words = raw.decode("ascii", errors="replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            line = " ".join(words)[:60]
            if words[0] == "format":
                fmt = words[1] if len(words) > 1 else None
            elif words[0] == "element":
                if len(words) != 3 or not words[2].isdigit():
                    raise ValueError(f"{path}: malformed PLY header line {line!r} (want: element NAME COUNT)")
                elements.append([words[1], int(words[2]), []])
            elif words[0] == "property":
                if not elements:
                    raise ValueError(f"{path}: PLY property before any element")
                if len(words) < 3 or (words[1] == "list" and len(words) < 5):
                    raise ValueError(f"{path}: malformed PLY header line {line!r} "
                                     "(want: property TYPE NAME or property list COUNT_TYPE TYPE NAME)")
                if words[1] == "list":
                    ct, it = _PLY_TYPES.get(words[2]), _PLY_TYPES.get(words[3])
                    elements[-1][2].append((words[4], f"list:{ct}:{it}"))
                else:
                    if words[1] not in _PLY_TYPES:
                        raise ValueError(f"{path}: unknown PLY property type {words[1]!r}")
                    elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
        if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
            raise ValueError(f"{path}: unknown PLY format {fmt!r}")
        vertex = next((e for e in elements if e[0] == "vertex"), None)
        if vertex is None:
            raise ValueError(f"{path}: PLY file has no vertex element")
        names = [p for p, _ in vertex[2]]
        if not all(c in names for c in "xyz"):
            raise ValueError(f"{path}: PLY vertices lack x, y or z (properties: {', '.join(names)})")
        at = elements.index(vertex)
        before = elements[:at]
        face = elements[at + 1] if faces and at + 1 < len(elements) and elements[at + 1][0] == "face" else None
        if any(t.startswith("list") for _, t in vertex[2]):
            raise ValueError(f"{path}: list properties on PLY vertices are not supported")
        # every row takes at least its binary size, or 2 bytes a value in ASCII: a header that
        # promises more rows than the file can hold is refused before anything is allocated
        body = size - fh.tell()
        for e in elements[: at + 1]:
            lists = any(t.startswith("list") for _, t in e[2])
            row = (max(len(e[2]) * 2, 1) if fmt == "ascii" else
                   sum(1 if t.startswith("list") else np.dtype(t).itemsize for _, t in e[2]))
            if e[1] * max(row, 1 if lists else 0) > body:
                raise ValueError(f"{path}: the PLY header promises {e[1]} {e[0]} rows, more than the "
                                 f"{body} bytes after it can hold (truncated or corrupt)")
        if fmt == "ascii":
            skip = sum(e[1] for e in before)
            for _ in range(skip):
                fh.readline()
            lines = [fh.readline() for _ in range(vertex[1])]
            try:  # np.loadtxt's C parser; a malformed block falls through to the shape check
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    data = np.loadtxt(io.StringIO(b"".join(lines).decode("ascii", errors="replace")),
                                      dtype=np.float64, ndmin=2)
            except ValueError:
                data = np.zeros((0, 0))
            if data.shape != (vertex[1], len(names)):
                raise ValueError(f"{path}: PLY vertex data is truncated or malformed")
            verts = data[:, [names.index(c) for c in "xyz"]]
            if not faces:
                return verts
            tris = _ply_faces_ascii(path, fh, face) if face else np.zeros((0, 3), np.int64)
        else:
            endian = "<" if fmt == "binary_little_endian" else ">"
            for e in before:
                if any(t.startswith("list") for _, t in e[2]):
                    raise ValueError(f"{path}: PLY element {e[0]!r} with lists before the vertices is not supported")
                fh.seek(e[1] * np.dtype([(p, endian + t) for p, t in e[2]]).itemsize, os.SEEK_CUR)
            dtype = np.dtype([(p, endian + t) for p, t in vertex[2]])
            buf = fh.read(dtype.itemsize * vertex[1])
            if len(buf) < dtype.itemsize * vertex[1]:
                raise ValueError(f"{path}: PLY vertex data is truncated")
            rec = np.frombuffer(buf, dtype=dtype)
            verts = np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)
            if not faces:
                return verts
            tris = _ply_faces_binary(path, fh.read(), face, endian) if face else np.zeros((0, 3), np.int64)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(verts)):
        raise ValueError(f"{path}: a PLY face refers to a vertex that does not exist")
    return verts, tris


def _fan(polys) -> np.ndarray:
    tris = [(p[0], p[k], p[k + 1]) for p in polys for k in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _face_list(path, face) -> int:
    lists = [i for i, (_, t) in enumerate(face[2]) if t.startswith("list")]
    if len(lists) != 1 or face[2][lists[0]][0] not in ("vertex_indices", "vertex_index"):
        raise ValueError(f"{path}: PLY face element needs one vertex_indices list")
    return lists[0]


def _ply_faces_ascii(path, fh, face) -> np.ndarray:
    li = _face_list(path, face)
    lines = [fh.readline() for _ in range(face[1])]
    rows = [ln.split() for ln in lines]
    if len(rows) < face[1] or not all(rows[-1:]):
        raise ValueError(f"{path}: PLY face data is truncated")
    polys = []
    for r in rows:
        # properties before the list are one value each; the list is a count and that many indices
        n = int(r[li])
        polys.append([int(x) for x in r[li + 1: li + 1 + n]])
    return _fan(polys)


def _ply_faces_binary(path, buf: bytes, face, endian: str) -> np.ndarray:
    li = _face_list(path, face)
    _, ct, it = face[2][li][1].split(":")
    if ct == "None" or it == "None":
        raise ValueError(f"{path}: unknown PLY list types in the face element")
    fields = []
    for i, (name, t) in enumerate(face[2]):
        fields.append((name, endian + t) if i != li else ("n", endian + ct))
    # fast path: every face has as many corners as the first one
    head = np.dtype(fields[: li + 1])
    if len(buf) < head.itemsize:
        raise ValueError(f"{path}: PLY face data is truncated")
    k = int(np.frombuffer(buf, dtype=head, count=1)["n"][0])
    full = np.dtype(fields[: li + 1] + [("idx", endian + it, (k,))] + fields[li + 1:])
    if len(buf) >= full.itemsize * face[1]:
        rec = np.frombuffer(buf, dtype=full, count=face[1])
        if np.all(rec["n"] == k) and k >= 3:
            idx = rec["idx"].astype(np.int64).reshape(-1, k)
            return idx[:, [0, 1, 2]] if k == 3 else _fan(idx.tolist())
    # mixed polygons: walk the records
    pre, post = np.dtype(fields[:li + 1]), np.dtype(fields[li + 1:]) if li + 1 < len(fields) else None
    size_it = np.dtype(endian + it).itemsize
    at, polys = 0, []
    for _ in range(face[1]):
        if at + pre.itemsize > len(buf):
            raise ValueError(f"{path}: PLY face data is truncated")
        n = int(np.frombuffer(buf, dtype=pre, count=1, offset=at)["n"][0])
        at += pre.itemsize
        if at + n * size_it > len(buf):
            raise ValueError(f"{path}: PLY face data is truncated")
        polys.append(np.frombuffer(buf, dtype=endian + it, count=n, offset=at).tolist())
        at += n * size_it + (post.itemsize if post is not None else 0)
    return _fan(polys)


def write_points(path, points, binary: bool = True) -> Path:
    """Write points (N, 3) as .ply (binary by default), .xyz/.txt, .npy, .npz or .obj, atomically.

    float32 input is written as float32, anything else as float64, so nothing is rounded.
    """
    path = Path(path)
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    pts = pts.astype(np.float32 if pts.dtype == np.float32 else np.float64)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        kind = "float" if pts.dtype == np.float32 else "double"
        fmt = "binary_little_endian" if binary else "ascii"
        header = (f"ply\nformat {fmt} 1.0\ncomment written by nervecore\nelement vertex {len(pts)}\n"
                  f"property {kind} x\nproperty {kind} y\nproperty {kind} z\nend_header\n")
        with atomic_write(path, "wb") as fh:
            fh.write(header.encode("ascii"))
            if binary:
                fh.write(pts.astype(pts.dtype.newbyteorder("<")).tobytes())
            else:
                np.savetxt(fh, pts, fmt="%.9g" if pts.dtype == np.float32 else "%.17g")
    elif suffix in (".xyz", ".txt"):
        with atomic_write(path, "wb") as fh:
            np.savetxt(fh, pts, fmt="%.9g" if pts.dtype == np.float32 else "%.17g")
    elif suffix == ".obj":
        with atomic_write(path, "wb") as fh:
            np.savetxt(fh, pts, fmt="v %.17g %.17g %.17g")
    elif suffix == ".npy":
        with atomic_write(path, "wb") as fh:
            np.save(fh, pts)
    elif suffix == ".npz":
        with atomic_write(path, "wb") as fh:
            np.savez_compressed(fh, points=pts)
    else:
        raise ValueError(f"{path}: unknown point-cloud format {suffix!r}; expected one of {POINT_FORMATS}")
    return path


# ----------------------------------------------------------------------------- samples


def save_sample(path, shape: Shape) -> Path:
    """Write a :class:`Shape` as one compressed .npz (atomically).

    Keys: ``points`` (N,3) f4, ``normals`` (N,3) f4 (optional), ``curve_points`` (M,3) f4,
    ``curve_offsets`` (C+1,) i8, ``curve_type`` (C,) i1 (dev-set codes, 5 = ellipse),
    ``center`` (3,), ``scale`` (), ``rotation`` (3,3) (optional), ``name``, ``meta`` (JSON),
    ``format_version``.
    """
    path = Path(path)
    lengths = [len(c) for c in shape.curves]
    arrays = {
        "format_version": np.int64(SAMPLE_VERSION),
        "points": shape.points.astype(np.float32),
        "curve_points": shape.curve_points().astype(np.float32),
        "curve_offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        "curve_type": np.array([kind_code(k) for k in shape.kinds], dtype=np.int8),
        "center": shape.transform.center.astype(np.float64),
        "scale": np.float64(shape.transform.scale),
        "name": np.array(shape.name),
        "meta": np.array(json.dumps(shape.meta, sort_keys=True, default=_json_default)),
    }
    if shape.normals is not None:
        arrays["normals"] = shape.normals.astype(np.float32)
    if shape.rotation is not None:
        arrays["rotation"] = shape.rotation.astype(np.float64)
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def load_sample(path) -> Shape:
    """A :class:`Shape` from the project's .npz sample, a dev-set .npz (``points``, ``curves``
    (C, k, 3), ``curve_type``), or any .npz with just ``points`` (no curves)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        inspect_npz(path)  # sizes and dtypes from the headers: a one-line error before anything is loaded
        data = np.load(path, allow_pickle=False)
        files = set(data.files)
    except Exception as exc:
        why = str(exc).removeprefix(f"{path}: ") if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
        raise ValueError(f"{path}: not a readable .npz file ({why})") from exc
    with data:
        if "shard" in files and "point_offsets" in files:
            raise ValueError(f"{path}: a packed shard of many shapes, not one sample; read it with "
                             "nervecore.data.Dataset (or give it to train/eval as the data)")
        if "points" not in files:
            raise ValueError(f"{path}: no 'points' array (keys: {', '.join(sorted(files)) or 'none'})")
        try:
            points = _check_points(data["points"], path, 1)
            name = str(data["name"]) if "name" in files else path.stem
            if "curve_offsets" in files:
                flat = np.asarray(data["curve_points"], dtype=np.float64)
                off = np.asarray(data["curve_offsets"], dtype=np.int64)
                if off.ndim != 1 or off[0] != 0 or off[-1] != len(flat) or np.any(np.diff(off) < 0):
                    raise ValueError(f"{path}: curve_offsets do not match curve_points")
                curves = [flat[a:b] for a, b in zip(off[:-1], off[1:])]
                kinds = [kind_from_code(c) for c in data["curve_type"]]
                transform = Normalization(center=data["center"], scale=float(data["scale"]))
                rotation = data["rotation"] if "rotation" in files else None
                meta = json.loads(str(data["meta"])) if "meta" in files else {}
            elif "curves" in files:  # the dev set
                arr = np.asarray(data["curves"], dtype=np.float64)
                if arr.ndim != 3 or arr.shape[2] != 3:
                    raise ValueError(f"{path}: 'curves' must be (C, k, 3), got shape {arr.shape}")
                curves = list(arr)
                codes = data["curve_type"] if "curve_type" in files else np.full(len(arr), 1)
                kinds = [kind_from_code(c) for c in codes]
                transform, rotation, meta = Normalization(), None, {"source": "npz"}
            else:
                curves, kinds, transform, rotation, meta = [], [], Normalization(), None, {"source": "npz"}
            normals = data["normals"] if "normals" in files else None
            return Shape(points=points.astype(np.float32), curves=curves, kinds=kinds, normals=normals,
                         transform=transform, rotation=rotation, name=name, meta=meta)
        except (KeyError, TypeError, IndexError, json.JSONDecodeError, zipfile.BadZipFile, zlib.error, EOFError,
                OSError) as exc:
            raise ValueError(f"{path}: malformed sample ({type(exc).__name__}: {exc})") from exc
        except ValueError as exc:
            msg = str(exc)
            raise ValueError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from exc


# ----------------------------------------------------------------------------- STEP and ABC


def from_step(path, n_points: int = 32768, seed: int = 0, options: Optional[BRepOptions] = None) -> Shape:
    """A :class:`Shape` from a STEP file: sharp B-Rep edges as curves, surface samples as points."""
    require_ocp()
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    opts = options or BRepOptions()
    if opts.n_points != n_points:
        opts = BRepOptions(**{**opts.__dict__, "n_points": int(n_points)})
    reader = STEPControl_Reader()
    with QuietStdout():
        status = reader.ReadFile(str(path))
        if status != IFSelect_RetDone:
            raise ValueError(f"{path}: not a readable STEP file")
        reader.TransferRoots()
        solid = reader.OneShape()
    if solid is None or solid.IsNull():
        raise ValueError(f"{path}: the STEP file holds no shape")
    try:
        return shape_from_brep(solid, seed=seed, options=opts, name=path.stem,
                               meta={"source": "step", "file": path.name})
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


_ABC_KINDS = {"line": "line", "circle": "circle", "ellipse": "ellipse"}


def from_abc(obj_path, features_path, n_points: int = 32768, seed: int = 0, points: str = "surface",
             spacing: float = 0.005, extent: float = 0.95) -> Shape:
    """A :class:`Shape` from the ABC dataset's ``*_trimesh_*.obj`` mesh and ``*_features_*.yml``.

    Every curve marked ``sharp`` becomes a ground-truth polyline through its ``vert_indices``
    (ordered by ``vert_parameters`` when given; closed when its ends are adjacent), resampled
    at most ``spacing`` apart. ``points="surface"``: ``n_points`` area-weighted samples of the
    mesh; ``points="vertices"``: the mesh vertices themselves, as the paper used.
    """
    obj_path, features_path = Path(obj_path), Path(features_path)
    if points not in ("surface", "vertices"):
        raise ValueError(f"points must be 'surface' or 'vertices', got {points!r}")
    vertices, triangles = read_obj_mesh(obj_path)
    if len(vertices) < 3 or len(triangles) == 0:
        raise ValueError(f"{obj_path}: the mesh has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"{obj_path}: mesh vertices contain NaN or inf")
    feats = _read_yaml(features_path)
    entries = feats.get("curves") if isinstance(feats, dict) else None
    if entries is None:
        raise ValueError(f"{features_path}: no 'curves' list")
    curves, kinds = [], []
    for i, c in enumerate(entries):
        if not isinstance(c, dict) or not c.get("sharp", False):
            continue
        idx = np.asarray(c.get("vert_indices", []), dtype=np.int64).reshape(-1)
        if len(idx) < 2:
            continue
        if idx.min() < 0 or idx.max() >= len(vertices):
            raise ValueError(f"{features_path}: curve {i} refers to vertex {int(idx.max())}, "
                             f"the mesh has {len(vertices)}")
        params = c.get("vert_parameters")
        if params is not None and len(params) == len(idx):
            idx = idx[np.argsort(np.asarray(params, dtype=np.float64), kind="stable")]
        poly = vertices[idx]
        steps = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        if not steps.sum() > 0:
            continue
        already = idx[0] == idx[-1]
        closed = already or np.linalg.norm(poly[-1] - poly[0]) <= 2.0 * max(float(np.median(steps)), 1e-12)
        kind = _ABC_KINDS.get(str(c.get("type", "")).lower(), "bspline")
        if closed and not already and len(poly) > 2:
            poly = np.vstack([poly, poly[:1]])
        if kind == "circle" and not closed:
            kind = "arc"
        curves.append(poly)
        kinds.append(kind)
    rng = np.random.default_rng(seed)
    if points == "surface":
        pts, nrm = sample_surface(vertices, triangles, n_points, rng)
    else:
        used = np.unique(triangles)
        pts, nrm = vertices[used], None
    norm = normalize_together(pts, curves, extent, extra=vertices)
    from ..metrics import resample

    curves = [resample(norm.to_grid(c), 0.999 * spacing) for c in curves]
    keep = [i for i, c in enumerate(curves) if len(c) >= 2]
    return Shape(
        points=norm.to_grid(pts).astype(np.float32),
        curves=[curves[i] for i in keep],
        kinds=[kinds[i] for i in keep],
        normals=None if nrm is None else nrm.astype(np.float32),
        transform=norm,
        name=obj_path.stem.replace("_trimesh", ""),
        meta={"source": "abc", "obj": obj_path.name, "features": features_path.name, "points": points},
    )


def _read_yaml(path: Path):
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        import yaml
    except ImportError as exc:
        raise ImportError("reading ABC feature files needs PyYAML: pip install 'nervecore[cad]'") from exc
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        with open(path, "r", encoding="utf-8") as fh:
            return yaml.load(fh, Loader=loader)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not a readable YAML file ({exc})") from exc
