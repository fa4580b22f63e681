"""Ground truth from B-Reps: sharp edges only (no seams, no tangent edges), dense sampling,
kinds from curve types, points on the true surface, joint normalisation; STEP files."""

from __future__ import annotations

import math

import numpy as np
import pytest

OCP = pytest.importorskip("OCP")

from nervecore.data import BRepOptions, from_step, shape_from_brep  # noqa: E402
from nervecore.data import synthetic as syn  # noqa: E402

OPTS = BRepOptions(n_points=4096)


def _spacing_ok(shape, spacing=0.005):
    return all(np.linalg.norm(np.diff(c, axis=0), axis=1).max() <= spacing + 1e-12 for c in shape.curves)


def test_box_has_twelve_sharp_lines_normalised():
    shape = shape_from_brep(syn._box(0, 0, 0, 4, 2, 1), seed=0, options=OPTS)
    assert shape.kinds == ["line"] * 12
    lengths = np.sort(shape.curve_lengths())
    np.testing.assert_allclose(lengths, np.repeat([0.475, 0.95, 1.9], 4), atol=1e-9)
    allp = np.concatenate([shape.points, shape.curve_points()])
    np.testing.assert_allclose(np.abs(allp).max(), 0.95, atol=1e-7)
    np.testing.assert_allclose((allp.max(0) + allp.min(0)) / 2, 0.0, atol=1e-6)
    assert _spacing_ok(shape)
    assert shape.points.dtype == np.float32 and shape.points.shape == (4096, 3)
    # every point is on a face of the box
    assert np.isclose(np.abs(shape.points) / np.array([0.95, 0.475, 0.2375]), 1.0, atol=1e-5).any(axis=1).all()


def test_cylinder_seam_is_not_sharp_and_points_lie_on_it():
    shape = shape_from_brep(syn._cylinder((0, 0, 0), 1.0, 1.0), seed=0, options=OPTS)
    assert shape.kinds == ["circle", "circle"]  # the seam line is not a feature
    for c in shape.curves:
        np.testing.assert_allclose(c[0], c[-1], atol=1e-9)  # closed: repeats its first point
    src = shape.shape_to_source(shape.points)
    side = (src[:, 2] > 1e-6) & (src[:, 2] < 1 - 1e-6)
    radial = np.abs(np.hypot(src[side, 0], src[side, 1]) - 1.0) * shape.transform.scale
    assert radial.max() < 1e-3  # within 1e-3 of the true surface in the normalised frame
    outward = np.einsum("ij,ij->i", shape.normals[side][:, :2], src[side][:, :2])
    assert np.all(outward > 0)
    np.testing.assert_allclose(np.linalg.norm(shape.normals, axis=1), 1.0, atol=1e-5)


def test_fillet_boundaries_are_tangent_not_sharp():
    box = syn._box(0, 0, 0, 4, 2, 1)
    vertical = syn._lines_along(box, 2)
    filleted = syn._fillet(box, vertical[:1], 0.4)
    shape = shape_from_brep(filleted, seed=0, options=OPTS)
    # one vertical edge replaced by a quarter cylinder: its two arcs are sharp, its sides are not
    assert sorted(shape.kinds) == ["arc", "arc"] + ["line"] * 11
    assert _spacing_ok(shape)


def test_chamfer_edges_are_sharp():
    box = syn._box(0, 0, 0, 4, 2, 1)
    shape = shape_from_brep(syn._chamfer(box, syn._lines_along(box, 2)[:1], 0.4), seed=0, options=OPTS)
    assert shape.kinds == ["line"] * 15  # 45-degree faces on both sides of the chamfer


def _wedge(turn_deg: float):
    """A prism whose profile turns by ``turn_deg`` at one vertical edge."""
    a = math.radians(turn_deg)
    prof = [(0, 0), (10, 0), (10 + 10 * math.cos(a), 10 * math.sin(a)), (0, 10)]
    pts = [(x, y, 0.0) for x, y in prof]
    face = syn._face([syn._edge(pts[i], pts[(i + 1) % 4]) for i in range(4)])
    return syn._prism(face, (0, 0, 3))


@pytest.mark.parametrize("angle, expected", [(30.0, 11), (15.0, 12)])
def test_sharp_angle_threshold(angle, expected):
    shape = shape_from_brep(_wedge(20.0), seed=0, options=BRepOptions(n_points=512, sharp_angle=angle))
    assert len(shape.curves) == expected  # the 20-degree edge counts only below the threshold


def _faces(**counts):
    from nervecore.data.brep import FACE_TYPES

    return {k: counts.get(k, 0) for k in FACE_TYPES}


def test_rejected_edges_and_face_types_in_meta(tmp_path):
    from nervecore.data import load_sample, save_sample

    cyl = shape_from_brep(syn._cylinder((0, 0, 0), 1.0, 1.0), seed=0, options=OPTS, meta={"family": "x"})
    assert cyl.kinds == ["circle", "circle"]
    assert cyl.meta["rejected_edges"] == {"seam": 1, "tangent": 0, "degenerate": 0, "other": 0}
    assert cyl.meta["faces"] == _faces(plane=2, cylinder=1) and cyl.meta["family"] == "x"
    box = syn._box(0, 0, 0, 4, 2, 1)
    plain = shape_from_brep(box, seed=0, options=OPTS)
    assert sum(plain.meta["rejected_edges"].values()) == 0 and plain.meta["faces"] == _faces(plane=6)
    filleted = shape_from_brep(syn._fillet(box, syn._lines_along(box, 2)[:1], 0.4), seed=0, options=OPTS)
    # the quarter cylinder's two straight boundaries are tangent to the box faces
    assert filleted.meta["rejected_edges"] == {"seam": 0, "tangent": 2, "degenerate": 0, "other": 0}
    assert filleted.meta["shallow_edges"] == 0 and filleted.meta["faces"] == _faces(plane=6, cylinder=1)
    # a 20-degree edge is rejected as tangent at 30 degrees, and counted as shallow
    wedge = shape_from_brep(_wedge(20.0), seed=0, options=BRepOptions(n_points=512, sharp_angle=30.0))
    assert wedge.meta["rejected_edges"]["tangent"] == 1 and wedge.meta["shallow_edges"] == 1
    assert shape_from_brep(_wedge(20.0), seed=0, options=BRepOptions(n_points=512, sharp_angle=15.0)
                           ).meta["rejected_edges"]["tangent"] == 0
    back = load_sample(save_sample(tmp_path / "cyl.npz", cyl))
    assert back.meta == cyl.meta


def test_kinds_from_curve_types():
    cut = syn._cut(syn._box(-50, -50, 0, 100, 100, 10), syn._cylinder((50, 50, -1), 20, 12))  # quarter arcs
    shape = shape_from_brep(cut, seed=0, options=OPTS)
    assert sorted(set(shape.kinds)) == ["arc", "line"]
    spline = syn._prism(syn._face([syn._edge((0, 0, 0), (10, 0, 0)), syn._spline([(10, 0, 0), (6, 4, 0), (0, 8, 0)]),
                                   syn._edge((0, 8, 0), (0, 0, 0))]), (0, 0, 2))
    shape = shape_from_brep(spline, seed=0, options=OPTS)
    assert shape.kinds.count("bspline") == 2 and _spacing_ok(shape)
    lengths = [np.linalg.norm(np.diff(c, axis=0), axis=1) for c, k in zip(shape.curves, shape.kinds) if k == "bspline"]
    assert all(d.max() / d.min() < 1.05 for d in lengths)  # uniform in arc length


def test_deterministic_per_seed():
    solid = syn._cut(syn._box(0, 0, 0, 4, 2, 1), syn._cylinder((2, 1, -1), 0.5, 3))
    a, b = shape_from_brep(solid, seed=3, options=OPTS), shape_from_brep(solid, seed=3, options=OPTS)
    c = shape_from_brep(solid, seed=4, options=OPTS)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)
    assert a.kinds == c.kinds


def test_synthetic_points_on_true_surface():
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape

    solid, _, _ = syn.synthetic_solid(3)
    shape = shape_from_brep(solid, seed=0, options=OPTS)
    src = shape.shape_to_source(shape.points[:40])
    for p in src:
        vertex = BRepBuilderAPI_MakeVertex(syn._pnt(*p)).Vertex()
        dist = BRepExtrema_DistShapeShape(vertex, solid)
        assert dist.IsDone()
        assert dist.Value() * shape.transform.scale < 1e-3


def _write_step(solid, path):
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    from nervecore.quiet import QuietStdout

    writer = STEPControl_Writer()
    with QuietStdout():
        writer.Transfer(solid, STEPControl_AsIs)
        assert writer.Write(str(path)) == IFSelect_RetDone
    return path


def test_from_step_matches_direct_extraction(tmp_path):
    solid = syn._cut(syn._box(0, 0, 0, 40, 20, 4), syn._cylinder((20, 10, -1), 5, 6))
    path = _write_step(solid, tmp_path / "part.step")
    direct = shape_from_brep(solid, seed=0, options=OPTS)
    read = from_step(path, n_points=4096, seed=0)
    assert sorted(read.kinds) == sorted(direct.kinds) == ["circle"] * 2 + ["line"] * 12
    assert read.name == "part" and read.meta["source"] == "step"
    np.testing.assert_allclose(np.sort(read.curve_lengths()), np.sort(direct.curve_lengths()), atol=1e-6)


def test_from_step_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        from_step(tmp_path / "none.step")
    bad = tmp_path / "bad.step"
    bad.write_text("this is not ISO-10303-21\n")
    with pytest.raises(ValueError, match="bad.step"):
        from_step(bad)


def test_options_are_validated():
    with pytest.raises(ValueError, match="sharp_angle"):
        BRepOptions(sharp_angle=200)
    with pytest.raises(ValueError, match="spacing"):
        BRepOptions(spacing=0)


def test_missing_pcurves_fall_back_to_projection(monkeypatch):
    """Imperfect STEP data may lack an edge's curve on a face: normals then come from projection."""
    import OCP.BRepAdaptor

    solid = syn._cut(syn._box(0, 0, 0, 4, 2, 1), syn._cylinder((2, 1, -1), 0.5, 3))
    solid = syn._fillet(solid, syn._lines_along(solid, 2)[:1], 0.3)  # tangent edges to tell apart
    ref = shape_from_brep(solid, seed=0, options=OPTS)

    def no_pcurve(*args):
        raise RuntimeError("no pcurve")

    monkeypatch.setattr(OCP.BRepAdaptor, "BRepAdaptor_Curve2d", no_pcurve)
    got = shape_from_brep(solid, seed=0, options=OPTS)
    assert got.kinds == ref.kinds and sorted(ref.kinds) == ["arc"] * 2 + ["circle"] * 2 + ["line"] * 11
