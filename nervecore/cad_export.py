"""Feature curves as exact B-Rep edges for CAD: STEP, IGES and OpenCascade BRep files.

Each :class:`~nervecore.curves.Curve` becomes one edge on its own exact geometry: a line
segment, a full circle (``Geom_Circle`` on [0, 2 pi]), an arc (the same circle trimmed to the
arc's angle) or a ``Geom_BSplineCurve`` with the fitted degree, knots (as distinct values and
multiplicities) and control points. End points that coincide (to 1e-9 of the curves' size) are
one shared ``TopoDS_Vertex``, so curves meeting at a junction stay connected; all edges go into
one ``TopoDS_Compound`` (it passes ``BRepCheck_Analyzer``), in the caller's frame and numbers.
BRep and STEP files keep the shared vertices (STEP: OpenCascade's output rewritten as an
edge-based wireframe, see :mod:`nervecore.step_wireframe`); IGES keeps the edges meeting at
identical points (OpenCascade writes free edges as bare curves, also in IGES BRep mode, and
clamps a closed B-spline's ends: the same curve on other control points).

Units: OpenCascade would read the numbers as millimetres and convert them; here the numbers
are written unchanged and the file is labelled with ``units`` (``"mm"``, ``"m"``, ``"inch"``;
``"none"``: unchanged numbers under the formats' default label, millimetres). BRep files carry
no unit.

Needs OpenCascade (``pip install 'nervecore[cad]'``); imported only when called.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .quiet import QuietStdout

__all__ = ["CAD_FORMATS", "UNITS", "cad_format", "curves_to_compound", "write_cad"]

#: Extension -> format name.
CAD_FORMATS = {".step": "step", ".stp": "step", ".iges": "iges", ".igs": "iges", ".brep": "brep"}
#: ``units`` values -> (STEP / cascade unit name, IGES unit name, millimetres per unit).
UNITS = {"none": ("MM", "MM", 1.0), "mm": ("MM", "MM", 1.0), "m": ("M", "M", 1000.0),
         "inch": ("INCH", "IN", 25.4)}
# End points closer than this fraction of the curves' size share one vertex.
_SHARE = 1e-9
# OpenCascade's Precision::Confusion(): lengths below it are a point.
_CONFUSION = 1e-7


def _require_ocp():
    try:
        import OCP  # noqa: F401
    except ImportError as exc:
        raise ImportError("STEP/IGES/BRep export needs OpenCascade: pip install 'nervecore[cad]'") from exc


def cad_format(path) -> Optional[str]:
    """``"step"``, ``"iges"`` or ``"brep"`` for a CAD file name, else None."""
    return CAD_FORMATS.get(Path(path).suffix.lower())


def _size(curves) -> float:
    pts = []
    for c in curves:
        p = c.params
        if c.kind == "line":
            pts += [p["start"], p["end"]]
        elif c.kind in ("circle", "arc"):
            pts += [p["center"] - p["radius"], p["center"] + p["radius"]]
        else:
            pts += list(p["control_points"])
    if not pts:
        return 1.0
    a = np.asarray(pts, dtype=np.float64)
    return float(np.linalg.norm(a.max(0) - a.min(0))) or 1.0


def _end_vertices(curves, size: float) -> Tuple[np.ndarray, List[Tuple[int, int]], np.ndarray]:
    """Shared junction points: (points (V, 3), per curve (start id, end id), tolerance per vertex)."""
    from scipy.spatial import cKDTree

    ends = np.array([[c.start, c.end] for c in curves], dtype=np.float64).reshape(-1, 3)
    tol = _SHARE * size
    rep = np.arange(len(ends))
    if len(ends):
        for i, j in sorted(cKDTree(ends).query_pairs(tol)):
            ri, rj = rep[i], rep[j]
            while rep[ri] != ri:
                ri = rep[ri]
            while rep[rj] != rj:
                rj = rep[rj]
            if ri != rj:
                rep[max(ri, rj)] = min(ri, rj)
        for i in range(len(rep)):
            r = i
            while rep[r] != r:
                r = rep[r]
            rep[i] = r
    roots, ids = np.unique(rep, return_inverse=True)
    pts = ends[roots]
    err = np.zeros(len(roots))
    np.maximum.at(err, ids, np.linalg.norm(ends - pts[ids], axis=1))
    for k, c in enumerate(curves):  # a closed curve is one vertex
        if c.closed:
            ids[2 * k + 1] = ids[2 * k]
    pairs = [(int(ids[2 * k]), int(ids[2 * k + 1])) for k in range(len(curves))]
    return pts, pairs, np.maximum(_CONFUSION, 2.0 * err)


def _bspline_geom(c):
    from OCP.collections import Array1_double, Array1_gp_Pnt, Array1_int
    from OCP.Geom import Geom_BSplineCurve
    from OCP.gp import gp_Pnt

    p = c.params
    k, t, cp = int(p["degree"]), np.asarray(p["knots"], float), np.asarray(p["control_points"], float)
    if k == 1:  # a polyline: drop repeated vertices (their knot spans are empty)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(cp, axis=0), axis=1) > 0])
        if not keep.all():
            cp = cp[keep]
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cp, axis=0), axis=1))])
            u = s / s[-1]
            t = np.concatenate([[0.0], u, [1.0]])
    # distinct knots and multiplicities; values closer than OpenCascade tells apart are one knot
    span = t[-1] - t[0]
    values, mults = [t[0]], [1]
    for x in t[1:]:
        if x - values[-1] <= 1e-12 * span:
            mults[-1] += 1
        else:
            values.append(x)
            mults.append(1)
    if any(m > k for m in mults[1:-1]) or max(mults[0], mults[-1]) > k + 1:
        raise ValueError(f"B-spline of degree {k} has a knot repeated more than {k} times; no B-Rep edge")
    poles = Array1_gp_Pnt(1, len(cp))
    for i, q in enumerate(cp.tolist(), 1):
        poles.SetValue(i, gp_Pnt(*q))
    knots, mult = Array1_double(1, len(values)), Array1_int(1, len(values))
    for i, (x, m) in enumerate(zip(values, mults), 1):
        knots.SetValue(i, float(x))
        mult.SetValue(i, int(m))
    g = Geom_BSplineCurve(poles, knots, mult, k, False)
    return g, g.FirstParameter(), g.LastParameter()


def _circle_geom(c):
    """The circle of a circle / arc curve, parametrised so the curve is [0, span] on it."""
    from OCP.Geom import Geom_Circle
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    p = c.params
    t0, t1 = float(p["angles"][0]), float(p["angles"][1])
    n, x = np.asarray(p["normal"], float), np.asarray(p["x_axis"], float)
    y = np.cross(n, x)
    xs = math.cos(t0) * x + math.sin(t0) * y  # direction of the start point
    if t1 < t0:  # clockwise about n: counter-clockwise about -n
        n = -n
    span = abs(t1 - t0) if c.kind == "arc" else 2.0 * math.pi
    ax = gp_Ax2(gp_Pnt(*np.asarray(p["center"], float).tolist()), gp_Dir(*n.tolist()), gp_Dir(*xs.tolist()))
    return Geom_Circle(ax, float(p["radius"])), 0.0, span


def curves_to_compound(curves: Sequence):
    """One ``TopoDS_Compound`` of exact edges, junctions shared (see the module's text)."""
    return _build(curves)[0]


def _build(curves: Sequence):
    """(compound, junction points (V, 3), per edge (start, end) junction ids)."""
    _require_ocp()
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeVertex
    from OCP.gp import gp_Pnt
    from OCP.TopoDS import TopoDS_Compound

    from .curves import Curve

    curves = list(curves)
    for i, c in enumerate(curves):
        if not isinstance(c, Curve):
            raise ValueError(f"curve {i} is a {type(c).__name__}, not a nervecore Curve")
        if not c.length > _CONFUSION:
            raise ValueError(f"curve {i} ({c.kind}) is {c.length:.3g} long, below OpenCascade's tolerance "
                             f"{_CONFUSION:g}: scale the part up before export")
    builder = BRep_Builder()
    size = _size(curves)
    pts, pairs, tols = _end_vertices(curves, size)
    vertices = []
    for q, tol in zip(pts.tolist(), tols.tolist()):
        v = BRepBuilderAPI_MakeVertex(gp_Pnt(*q)).Vertex()
        builder.UpdateVertex(v, tol)
        vertices.append(v)
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    for i, (c, (a, b)) in enumerate(zip(curves, pairs)):
        if c.kind == "line":
            mk = BRepBuilderAPI_MakeEdge(vertices[a], vertices[b])
        else:
            geom, u0, u1 = _circle_geom(c) if c.kind in ("circle", "arc") else _bspline_geom(c)
            mk = BRepBuilderAPI_MakeEdge(geom, vertices[a], vertices[b], u0, u1)
        if not mk.IsDone():
            raise ValueError(f"curve {i} ({c.kind}): OpenCascade could not make an edge ({mk.Error()})")
        builder.Add(compound, mk.Edge())
    return compound, pts, pairs


def _write_step(shape, tmp: str, units: str) -> None:
    """OpenCascade's STEP writer, one representation for the whole compound (no assembly)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Controller, STEPControl_Writer

    STEPControl_Controller.Init_s()  # registers the write.step.* settings (else setting them does nothing)
    name = UNITS[units][0]
    keys = ("xstep.cascade.unit", "write.step.unit")
    saved = {k: Interface_Static.CVal_s(k) for k in keys}
    assembly = Interface_Static.IVal_s("write.step.assembly")
    try:
        for k in keys:  # the shape's numbers are in `name`, and so is the file: nothing is scaled
            Interface_Static.SetCVal_s(k, name)
        Interface_Static.SetIVal_s("write.step.assembly", 0)  # one curve set per edge, in order
        writer = STEPControl_Writer()
        if writer.Transfer(shape, STEPControl_AsIs) != IFSelect_RetDone or writer.Write(tmp) != IFSelect_RetDone:
            raise ValueError("OpenCascade could not write the STEP file")
    finally:
        Interface_Static.SetIVal_s("write.step.assembly", assembly)
        for k, v in saved.items():
            if v:
                Interface_Static.SetCVal_s(k, v)


def _write_iges(shape, tmp: str, units: str) -> None:
    from OCP.IGESControl import IGESControl_Writer

    _, name, mm = UNITS[units]
    writer = IGESControl_Writer(name, 0)
    section = writer.Model().GlobalSection()
    section.SetCascadeUnit(mm)  # the shape's numbers are in the file's unit: nothing is scaled
    writer.Model().SetGlobalSection(section)
    writer.AddShape(shape)
    writer.ComputeModel()
    if not writer.Write(tmp):
        raise ValueError("OpenCascade could not write the IGES file")


def _write_brep(shape, tmp: str, units: str) -> None:
    from OCP.BRepTools import BRepTools

    if not BRepTools.Write_s(shape, tmp):
        raise ValueError("OpenCascade could not write the BRep file")


def _shared_step(data: bytes, pts: np.ndarray, pairs, path: Path) -> bytes:
    """The STEP file's free edges as one edge-based wireframe on shared vertices; OpenCascade's
    own output (the same curves, meeting at identical points) with a warning should its form
    ever differ from the one rewritten."""
    import warnings

    from .step_wireframe import share_vertices

    size = float(np.linalg.norm(pts.max(0) - pts.min(0))) or 1.0
    tol = 1e-6 * size + 1e-9 * float(np.abs(pts).max())  # OpenCascade writes 12 digits
    try:
        return share_vertices(data.decode("ascii"), pts, pairs, tol).encode("ascii")
    except (ValueError, UnicodeDecodeError) as exc:
        warnings.warn(f"{path}: junctions written as identical points, not shared vertices ({exc})",
                      RuntimeWarning, stacklevel=3)
        return data


def write_cad(path, curves: Sequence, fmt: Optional[str] = None, units: str = "none") -> Path:
    """Write ``curves`` as STEP / IGES / BRep (by ``fmt`` or the extension), atomically.

    Raises ``ValueError`` (naming the file) for an unknown format or unit, or curves
    OpenCascade cannot represent; ``ImportError`` without OpenCascade.
    """
    from .io import atomic_write

    path = Path(path)
    fmt = fmt or cad_format(path)
    if fmt not in ("step", "iges", "brep"):
        raise ValueError(f"{path}: not a CAD file name (use {', '.join(CAD_FORMATS)})")
    if units not in UNITS:
        raise ValueError(f"{path}: unknown units {units!r}; use one of {', '.join(UNITS)}")
    try:
        shape, pts, pairs = _build(curves)
        with tempfile.TemporaryDirectory(prefix="nervecore-cad-") as d:
            tmp = os.path.join(d, "out." + fmt)
            with QuietStdout():
                {"step": _write_step, "iges": _write_iges, "brep": _write_brep}[fmt](shape, tmp, units)
            data = Path(tmp).read_bytes()
        if fmt == "step" and len(pairs):
            data = _shared_step(data, pts, pairs, path)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return path
