"""Interop: the README's `nervecore.io` / `nervecore.data` from `import nervecore`, py.typed,
short reprs, Result.to_trimesh() and Result.to_open3d()."""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import nervecore
from nervecore.evaluation import gt_predictor
from nervecore.pipeline import from_grid
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def result():
    part = plate_with_hole(n_points=4000, seed=1)
    return from_grid(gt_predictor(32)(part.points, part.curves))


def test_io_and_data_come_with_import_nervecore():
    code = ("import nervecore, sys\n"
            "assert 'nervecore.data' not in sys.modules  # loaded on first use, not at import\n"
            "print(nervecore.io.save_curves.__name__, nervecore.data.read_points.__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["save_curves", "read_points"]
    assert "io" in dir(nervecore) and "data" in nervecore.__all__
    with pytest.raises(AttributeError):
        nervecore.no_such_thing  # noqa: B018


def test_py_typed_ships():
    assert (Path(nervecore.__file__).parent / "py.typed").is_file()


def test_short_reprs(result):
    for obj in (result, result.grid, result.pwl, result.curves[0]):
        text = repr(obj)
        assert len(text) < 200 and "array" not in text and "\n" not in text, text
    assert repr(result.pwl) == f"PWL({result.pwl.num_vertices} vertices, {result.pwl.num_edges} edges)"
    assert repr(result.grid).startswith("NerveGrid(resolution=32, occupied=")
    assert repr(result).startswith("Result(14 curves (2 circle, 12 line)")


def test_to_trimesh(result):
    trimesh = pytest.importorskip("trimesh")
    path = result.to_trimesh()
    assert isinstance(path, trimesh.path.Path3D) and len(path.entities) == len(result.curves)
    assert path.metadata["kinds"] == [c.kind for c in result.curves]
    for entity, curve in zip(path.entities, result.curves):
        pts = path.vertices[entity.points]
        assert np.allclose(pts[0], curve.start) and np.allclose(pts[-1], curve.end)
        assert entity.closed == curve.closed
    lo, hi = result.pwl.vertices.min(0), result.pwl.vertices.max(0)
    assert np.all(path.vertices >= lo - 0.1) and np.all(path.vertices <= hi + 0.1)  # the input's frame


def test_to_open3d_with_a_stand_in_module(result, monkeypatch):
    """Open3D is a large install: a stand-in with its LineSet API checks what is handed over."""
    class LineSet:
        points = lines = colors = None

    fake = types.SimpleNamespace(geometry=types.SimpleNamespace(LineSet=LineSet),
                                 utility=types.SimpleNamespace(Vector3dVector=np.asarray, Vector2iVector=np.asarray))
    monkeypatch.setitem(sys.modules, "open3d", fake)
    ls = result.to_open3d()
    pts, lines, colors = np.asarray(ls.points), np.asarray(ls.lines), np.asarray(ls.colors)
    assert lines.dtype == np.int32 and lines.max() < len(pts) and len(colors) == len(lines)
    segments = np.linalg.norm(pts[lines[:, 0]] - pts[lines[:, 1]], axis=1)
    assert segments.sum() == pytest.approx(sum(c.length for c in result.curves), rel=1e-3)
    assert {tuple(c) for c in colors.round(3)} == {(0.122, 0.467, 0.706), (1.0, 0.498, 0.055)}  # line, circle


def test_without_the_packages_an_import_error_says_what_to_install(result, monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", None)
    monkeypatch.setitem(sys.modules, "trimesh", None)
    monkeypatch.setitem(sys.modules, "trimesh.path", None)
    with pytest.raises(ImportError, match="pip install open3d"):
        result.to_open3d()
    with pytest.raises(ImportError, match="trimesh"):
        result.to_trimesh()
