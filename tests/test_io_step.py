"""STEP / IGES / BRep export: every curve kind read back by OpenCascade as the same exact
geometry (checked against ``Curve.sample``), shared junction vertices, one valid compound,
units written into the file without scaling the numbers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore import Curve
from nervecore.fitting import fit_bspline
from nervecore.io import save_curves, save_step

pytest.importorskip("OCP")

from OCP.BRepAdaptor import BRepAdaptor_Curve  # noqa: E402
from OCP.BRepCheck import BRepCheck_Analyzer  # noqa: E402
from OCP.GeomAbs import GeomAbs_BSplineCurve, GeomAbs_Circle, GeomAbs_Line  # noqa: E402
from OCP.GeomAPI import GeomAPI_ProjectPointOnCurve  # noqa: E402
from OCP.gp import gp_Pnt  # noqa: E402
from OCP.TopAbs import TopAbs_COMPOUND, TopAbs_EDGE, TopAbs_VERTEX  # noqa: E402
from OCP.TopExp import TopExp, TopExp_Explorer  # noqa: E402
from OCP.TopoDS import TopoDS  # noqa: E402

from nervecore.cad_export import curves_to_compound  # noqa: E402
from nervecore.quiet import QuietStdout  # noqa: E402

_TYPES = {GeomAbs_Line: "line", GeomAbs_Circle: "circle", GeomAbs_BSplineCurve: "bspline"}


def _curves():
    """Every kind: a square corner of lines, a circle, arcs both ways round, open and closed
    B-splines (as fitted), one of them ending on a line's end (a shared junction)."""
    t = np.linspace(0, 1, 25)
    spline = fit_bspline(np.stack([1 + t, t**2, np.sin(3 * t)], axis=1))
    return [
        Curve.line([0, 0, 0], [1, 0, 0]),
        Curve.line([1, 0, 0], [1, 1, 0]),
        Curve.line([1, 1, 0], [0, 1, 0]),
        Curve.circle([0.5, 0.5, 1], [0, 0, 1], 0.3, [1, 0, 0], theta0=0.7),
        Curve.arc([0, 1, 0], [0, 1, 0], 0.3, [1, 0, 0], 0.2, 2.0),
        Curve.arc([2, 0, 0], [1, 1, 1], 0.4, [1, -1, 0], 2.5, -1.0),  # clockwise
        spline,
        fit_bspline(np.stack([np.cos(6 * t[:-1]), np.sin(6 * t[:-1]), 0 * t[:-1] - 1], axis=1)[[*range(24), 0]],
                    closed=True),
        Curve.line(spline.end, [3, 3, 3]),  # starts where the spline ends
    ]


def _read(path):
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.IGESControl import IGESControl_Reader
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopoDS import TopoDS_Shape

    ext = path.suffix.lower()
    with QuietStdout():
        if ext == ".brep":
            shape = TopoDS_Shape()
            assert BRepTools.Read_s(shape, str(path), BRep_Builder())
            return shape
        reader = STEPControl_Reader() if ext in (".step", ".stp") else IGESControl_Reader()
        assert int(reader.ReadFile(str(path))) == 1  # IFSelect_RetDone
        reader.TransferRoots()
        return reader.OneShape()


def _edges(shape):
    out, ex = [], TopExp_Explorer(shape, TopAbs_EDGE)
    while ex.More():
        out.append(TopoDS.Edge(ex.Current()))
        ex.Next()
    return out


def _count(shape, kind) -> int:
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as TopTools_IndexedMapOfShape

    m = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, m)
    return m.Extent()


def _distance(edge, points) -> float:
    """Largest distance from ``points`` to the edge's curve, and how far its ends are from theirs."""
    from OCP.BRep import BRep_Tool

    geom = BRep_Tool.Curve_s(edge, 0.0, 1.0)
    worst = 0.0
    for q in points.tolist():
        proj = GeomAPI_ProjectPointOnCurve(gp_Pnt(*q), geom)
        worst = max(worst, proj.LowerDistance() if proj.NbPoints() else np.inf)
    return worst


def _edge_ends(edge) -> np.ndarray:
    a = BRepAdaptor_Curve(edge)
    p, q = a.Value(a.FirstParameter()), a.Value(a.LastParameter())
    return np.array([[p.X(), p.Y(), p.Z()], [q.X(), q.Y(), q.Z()]])


def _match(curves, shape, tol, iges=False):
    """Each curve's edge: same kind, every ``Curve.sample`` point on the edge, same end points."""
    edges = _edges(shape)
    assert len(edges) == len(curves)
    used = set()
    for i, c in enumerate(curves):
        pts = c.sample(40)
        best = min((j for j in range(len(edges)) if j not in used),
                   key=lambda j: np.abs(_edge_ends(edges[j]) - pts[[0, -1]]).max()
                   + np.abs(_edge_ends(edges[j]) - pts[[-1, 0]]).max() * 0.5)
        used.add(best)
        e = edges[best]
        kind = _TYPES.get(BRepAdaptor_Curve(e).GetType())
        assert kind == ("circle" if c.kind == "arc" else c.kind), f"curve {i}: {c.kind} came back as {kind}"
        # Curve.sample of a B-spline interpolates a dense polyline of it (24 points per control
        # point): its points are off the curve by that polyline's chord error
        chord = 1e-4 * c.length if c.kind == "bspline" else 0.0
        assert _distance(e, pts) < tol + chord, f"curve {i} ({c.kind}) is off its edge"
        ends = _edge_ends(e)
        assert min(np.abs(ends - pts[[0, -1]]).max(), np.abs(ends - pts[[-1, 0]]).max()) < tol
        if c.kind == "bspline":  # the fitted knots and control points, as they are
            g = BRepAdaptor_Curve(e).BSpline()
            k = c.params["degree"]
            cp = c.params["control_points"]
            # a closed spline (first control points repeated) may come back periodic: the same
            # poles less the repeated ones
            expect = cp[:-k] if g.IsPeriodic() else cp
            assert c.closed or not g.IsPeriodic()
            if iges and c.closed:  # IGES clamps a closed spline's ends: the same curve, other poles
                expect = None
            assert g.Degree() == k
            poles = np.array([[g.Pole(j).X(), g.Pole(j).Y(), g.Pole(j).Z()] for j in range(1, g.NbPoles() + 1)])
            if expect is not None and g.IsPeriodic():  # its poles may start at another control point
                shift = int(np.argmin(np.abs(expect - poles[0]).max(axis=1)))
                expect = np.roll(expect, -shift, axis=0)
            if expect is not None:
                assert g.NbPoles() == len(expect) and np.abs(poles - expect).max() < tol
            if expect is not None and not g.IsPeriodic():
                flat = np.array([g.Knot(j) for j in range(1, g.NbKnots() + 1) for _ in range(g.Multiplicity(j))])
                assert np.abs(flat - c.params["knots"]).max() < 1e-9
            u = np.linspace(g.FirstParameter(), g.LastParameter(), 33)  # the same parameters: the same points
            occ = np.array([[g.Value(x).X(), g.Value(x).Y(), g.Value(x).Z()] for x in u.tolist()])
            t = c.params["knots"]
            ours = c._eval((u - t[k]) / (t[len(cp)] - t[k]))
            assert np.abs(occ - ours).max() < tol


@pytest.mark.parametrize("ext", [".step", ".stp", ".iges", ".brep"])
def test_every_kind_reads_back_as_its_exact_geometry(tmp_path, ext):
    cs = _curves()
    path = save_step(tmp_path / f"part{ext}", cs)
    assert path.is_file() and sorted(p.name for p in tmp_path.iterdir()) == [f"part{ext}"]
    shape = _read(path)
    assert BRepCheck_Analyzer(shape).IsValid()
    _match(cs, shape, 1e-7, iges=ext == ".iges")
    # junctions: 4 square corners (the spline starts on one) + the spline's end, where the last
    # line starts + that line's end, one vertex per closed curve, 2 per free arc. BRep and STEP
    # files keep them as shared vertices; IGES (OpenCascade writes free edges as bare curves)
    # keeps the curves meeting at identical points.
    junctions = 4 + 1 + 1 + 2 + 2 + 2
    ends = np.concatenate([_edge_ends(e) for e in _edges(shape)])
    assert len(np.unique(np.round(ends, 6), axis=0)) == junctions
    assert _count(shape, TopAbs_VERTEX) == (16 if ext == ".iges" else junctions)


def _star():
    """Three lines and an arc meeting at the origin (ends off it by 1e-12 of the part), a
    T-junction on the far end of one line, a closed spline touching nothing."""
    t = np.linspace(0, 1, 13)
    eps = 1e-12
    return [
        Curve.line([0, 0, 0], [2, 0, 0]),
        Curve.line([eps, 0, 0], [0, 2, 0]),
        Curve.line([0, 0, 0], [0, 0, 2 + eps]),
        Curve.arc([1, 0, 0], [0, 0, 1], 1.0, [1, 0, 0], np.pi, 1.5 * np.pi),  # (0, 0, 0) -> (1, -1, 0)
        Curve.line([2, 0, 0], [2, 1, 0]),
        Curve.line([2, -1, 0], [2, 0, 0]),
        fit_bspline(np.stack([3 + np.cos(6 * t[:-1]), np.sin(6 * t[:-1]), 0 * t[:-1]], axis=1)[[*range(12), 0]],
                    closed=True),
    ]


@pytest.mark.parametrize("ext", [".step", ".brep"])
def test_junctions_read_back_as_one_vertex_each(tmp_path, ext):
    """A STEP file holds an edge-based wireframe: each junction is one VERTEX_POINT that its
    edges share, read back by OpenCascade as one TopoDS_Vertex; the geometry is unchanged."""
    cs = _star()
    path = save_step(tmp_path / f"star{ext}", cs, units="mm")
    shape = _read(path)
    assert BRepCheck_Analyzer(shape).IsValid()
    _match(cs, shape, 1e-7)
    # origin, (2,0,0), (0,2,0), (0,0,2), (1,-1,0), (2,1,0), (2,-1,0), the spline's one vertex
    assert _count(shape, TopAbs_VERTEX) == 8 and _count(shape, TopAbs_EDGE) == len(cs)
    if ext == ".step":
        text = path.read_text()
        assert "EDGE_BASED_WIREFRAME_SHAPE_REPRESENTATION" in text and "GEOMETRIC_CURVE_SET" not in text
        assert text.count("VERTEX_POINT(") == 8 and text.count("EDGE_CURVE(") == len(cs)
        assert "SI_UNIT(.MILLI.,.METRE.)" in text
    # every edge's ends are the shared vertices: 4 edges meet at the origin, 3 at (2, 0, 0)
    seen, uses = [], []
    for e in _edges(shape):
        ends = {0: TopExp.FirstVertex_s(e), 1: TopExp.LastVertex_s(e)}
        for v in ([ends[0]] if ends[0].IsSame(ends[1]) else list(ends.values())):
            k = next((i for i, w in enumerate(seen) if w.IsSame(v)), None)
            if k is None:
                seen.append(v)
                uses.append(0)
                k = len(seen) - 1
            uses[k] += 1
    assert sorted(uses) == [1, 1, 1, 1, 1, 1, 3, 4]


def test_iges_keeps_identical_points_not_shared_vertices(tmp_path):
    """OpenCascade's IGES writer has no topology for free edges (in BRep mode too: its vertex
    and edge lists, 502 / 504, are written only for loops of faces): each curve comes back
    with its own ends, at the junctions' points."""
    cs = _star()
    shape = _read(save_step(tmp_path / "star.igs", cs))
    _match(cs, shape, 1e-7, iges=True)
    ends = np.concatenate([_edge_ends(e) for e in _edges(shape)])
    assert len(np.unique(np.round(ends, 6), axis=0)) == 8


def test_the_compound_is_valid_and_shares_vertices():
    cs = _curves()
    shape = curves_to_compound(cs)
    assert shape.ShapeType() == TopAbs_COMPOUND and BRepCheck_Analyzer(shape).IsValid()
    assert len(_edges(shape)) == len(cs) and _count(shape, TopAbs_VERTEX) == 12


@pytest.mark.parametrize("units, label", [("mm", "SI_UNIT(.MILLI.,.METRE.)"), ("m", "SI_UNIT($,.METRE.)"),
                                          ("inch", "CONVERSION_BASED_UNIT('INCH'"),
                                          ("none", "SI_UNIT(.MILLI.,.METRE.)")])
def test_step_units_label_the_file_and_keep_the_numbers(tmp_path, units, label):
    cs = [Curve.line([0, 0, 0], [1.25, 2.5, 3.75])]
    path = save_step(tmp_path / "l.step", cs, units=units)
    text = path.read_text()
    assert label in text and "3.75" in text  # the numbers as given, not converted to millimetres
    from OCP.Interface import Interface_Static

    assert Interface_Static.CVal_s("write.step.unit") in ("", "MM")  # the global setting is restored


@pytest.mark.parametrize("units, flag", [("mm", "2HMM"), ("m", "1HM"), ("inch", "4HINCH")])
def test_iges_units(tmp_path, units, flag):
    path = save_step(tmp_path / "l.igs", [Curve.line([0, 0, 0], [1.25, 2.5, 3.75])], units=units)
    text = path.read_text()
    assert flag in text and "3.75" in text


@settings(max_examples=15)
@given(st.floats(-6, 6), st.integers(0, 2**31 - 1))
def test_any_unit_and_frame_round_trips(exp, seed):
    """The same curves at any scale from 1e-6 to 1e6 (and a random offset) come back the same."""
    import tempfile
    from pathlib import Path

    rng = np.random.default_rng(seed)
    s, off = 10.0**exp, rng.normal(size=3) * 10.0**exp
    cs = [c.transformed(lambda x: np.asarray(x) * s + off, s) for c in _curves()]
    with tempfile.TemporaryDirectory() as d:
        path = save_step(Path(d) / "p.step", cs)
        shape = _read(path)
        assert BRepCheck_Analyzer(shape).IsValid()
        _match(cs, shape, 1e-7 * max(s, 1.0))
        assert _count(shape, TopAbs_VERTEX) == 12  # shared junctions at every scale and offset


def test_save_curves_writes_cad_by_extension_and_errors_name_the_file(tmp_path):
    cs = _curves()
    assert save_curves(tmp_path / "a.step", cs).read_text().startswith("ISO-10303-21")
    with pytest.raises(ValueError, match="a.step.*units"):
        save_step(tmp_path / "b" / "a.step", cs, units="furlong")
    with pytest.raises(ValueError, match="tiny.step.*below OpenCascade's tolerance"):
        save_step(tmp_path / "tiny.step", [Curve.line([0, 0, 0], [1e-9, 0, 0])])
    assert not (tmp_path / "tiny.step").exists()


def test_units_in_a_fresh_process(tmp_path):
    """The first STEP written by a process gets its unit too (OpenCascade registers the
    settings only when its STEP controller starts)."""
    import subprocess
    import sys

    out = tmp_path / "l.step"
    code = ("import sys; from nervecore import Curve; from nervecore.io import save_step; "
            "save_step(sys.argv[1], [Curve.line([0, 0, 0], [1, 2, 3])], units='inch')")
    subprocess.run([sys.executable, "-c", code, str(out)], check=True, capture_output=True, timeout=120)
    assert "CONVERSION_BASED_UNIT('INCH'" in out.read_text()


def test_an_unexpected_step_form_still_writes_the_curves(tmp_path, monkeypatch):
    """Should OpenCascade's output ever differ from the form rewritten, the file is its output
    as it is (junctions as identical points), with a warning naming the file."""
    import nervecore.step_wireframe as sw

    def refuse(*a, **k):
        raise ValueError("unexpected form")

    monkeypatch.setattr(sw, "share_vertices", refuse)
    cs = _star()
    with pytest.warns(RuntimeWarning, match="star.step.*identical points.*unexpected form"):
        path = save_step(tmp_path / "star.step", cs)
    shape = _read(path)
    _match(cs, shape, 1e-7)
    assert "GEOMETRIC_CURVE_SET" in path.read_text()
