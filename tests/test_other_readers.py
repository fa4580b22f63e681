"""What other tools read from our curve files (skipped where the tool is missing).

- trimesh: a PLY loads as a ``Path3D``, one entity per curve with our vertices; an OBJ loads as
  its ``v`` records only (trimesh's OBJ reader has no ``l`` records: a ``PointCloud``).
- meshio: an OBJ gives the points without cells (no ``l`` records either); a PLY with an
  ``edge`` element is refused.
The OBJ is the standard form (``v`` records, one 1-based ``l`` polyline per curve, ``o`` names),
which Blender and our own reader take as lines; see the README's table of readers.
"""

from __future__ import annotations

import numpy as np
import pytest

from nervecore import Curve
from nervecore.io import save_curves


def _curves():
    """Two lines meeting at a corner, a full circle, a free arc."""
    return [Curve.line([0, 0, 0], [1, 0, 0]), Curve.line([1, 0, 0], [1, 1, 0]),
            Curve.circle([0.5, 0.5, 1], [0, 0, 1], 0.3, [1, 0, 0]),
            Curve.arc([3, 0, 0], [0, 0, 1], 1.0, [1, 0, 0], 0.0, 2.0)]


def _samples(path):
    """Our polylines as written (our own reader), one (n, 3) array per curve."""
    from nervecore.io import load_curves

    return [np.asarray(c.params["control_points"]) for c in load_curves(path)[0]]


def _obj_vertices(path) -> int:
    return sum(line.startswith("v ") for line in path.read_text().splitlines())


@pytest.mark.parametrize("binary", [False, True])
def test_trimesh_reads_our_ply_as_a_path_per_curve(tmp_path, binary):
    trimesh = pytest.importorskip("trimesh")
    path = save_curves(tmp_path / "c.ply", _curves(), binary=binary)
    ours = _samples(path)
    got = trimesh.load(str(path))
    assert isinstance(got, trimesh.path.Path3D)
    assert len(got.entities) == len(ours) and len(got.vertices) == sum(len(s) for s in ours)
    polylines = sorted((got.vertices[e.points] for e in got.entities), key=len)
    for a, b in zip(polylines, sorted(ours, key=len)):
        assert a.shape == b.shape and np.abs(a - b).max() < 1e-12


def test_trimesh_reads_our_obj_vertices_but_not_its_lines(tmp_path):
    """trimesh (up to 5.x) ignores OBJ ``l`` records, whatever their form: it keeps the
    vertices. Should a later trimesh read them, the polylines must be ours."""
    trimesh = pytest.importorskip("trimesh")
    path = save_curves(tmp_path / "c.obj", _curves())
    ours = _samples(path)
    got = trimesh.load(str(path))
    if isinstance(got, trimesh.path.Path3D):  # a trimesh that reads `l` records
        assert len(got.entities) == len(ours)
    else:
        assert isinstance(got, trimesh.PointCloud)
        assert len(got.vertices) == _obj_vertices(path)


def test_meshio_reads_our_obj_points_only(tmp_path):
    meshio = pytest.importorskip("meshio")
    path = save_curves(tmp_path / "c.obj", _curves())
    m = meshio.read(str(path))
    assert len(m.points) == _obj_vertices(path)
    assert all(c.type == "line" for c in m.cells)  # none today; lines if meshio learns `l`
