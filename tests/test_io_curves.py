"""save_curves / load_curves: JSON round trips exactly, OBJ and PLY keep the polylines; writes
are atomic; bad files give a ValueError naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nervecore import PWL, Curve
from nervecore.fitting import fit_bspline
from nervecore.io import DEFAULT_SPACING, curves_diagonal, load_curves, save_curves


def _curves():
    t = np.linspace(0, 1, 25)
    return [
        Curve.line([0, 0, 0], [1, 0, 0]),
        Curve.circle([0, 0, 0], [0, 0, 1], 0.5, [1, 0, 0]),
        Curve.arc([0, 1, 0], [0, 1, 0], 0.3, [1, 0, 0], 0.2, 2.0),
        fit_bspline(np.stack([t, t**2, np.sin(3 * t)], axis=1)),
        fit_bspline(np.stack([np.cos(6 * t[:-1]), np.sin(6 * t[:-1]), 0 * t[:-1]], axis=1)[[*range(24), 0]], closed=True),
    ]


def _pwl():
    return PWL(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 2, 2.0]]), np.array([[0, 1], [1, 2]]))


def test_json_round_trip_exact(tmp_path):
    cs, g = _curves(), _pwl()
    p = save_curves(tmp_path / "c.json", cs, g)
    doc = json.loads(p.read_text())
    assert doc["format"] == "nervecore.curves" and doc["version"] == 1
    assert doc["spacing"] == pytest.approx(DEFAULT_SPACING * curves_diagonal(cs, g))
    for rec, c in zip(doc["curves"], cs):
        pts = np.asarray(rec["points"])
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= doc["spacing"] * (1 + 1e-9)
        assert rec["kind"] == c.kind and rec["closed"] == c.closed
    back, g2 = load_curves(p)
    assert [c.kind for c in back] == [c.kind for c in cs]
    for a, b in zip(back, cs):
        assert np.array_equal(a.sample(33), b.sample(33))
    assert np.array_equal(g2.vertices, g.vertices) and np.array_equal(g2.edges, g.edges)


def test_json_without_pwl(tmp_path):
    p = save_curves(tmp_path / "c.json", _curves()[:1])
    assert json.loads(p.read_text())["pwl"] is None
    assert load_curves(p)[1] is None


@pytest.mark.parametrize("ext", ["obj", "ply", "OBJ"])
def test_polyline_formats_keep_the_samples(tmp_path, ext):
    cs, g = _curves(), _pwl()
    p = save_curves(tmp_path / f"c.{ext}", cs, g)
    back, g2 = load_curves(p)
    assert len(back) == len(cs)
    for a, b in zip(back, cs):
        assert a.length == pytest.approx(b.length, rel=1e-3)
        assert a.closed == b.closed
        dense = b.sample(2)
        assert np.allclose(a.start, dense[0], atol=1e-6) and np.allclose(a.end, dense[-1], atol=1e-6)
    assert g2.num_edges == 2 and np.allclose(np.sort(g2.vertices, axis=0), np.sort(g.vertices[:3], axis=0))


def test_empty_curve_list(tmp_path):
    for ext in ("json", "obj", "ply"):
        assert load_curves(save_curves(tmp_path / f"e.{ext}", []))[0] == []


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="unknown curve file type"):
        save_curves(tmp_path / "c.txt", _curves())
    with pytest.raises(FileNotFoundError):
        load_curves(tmp_path / "nope.json")


def test_failed_write_leaves_the_old_file(tmp_path):
    p = save_curves(tmp_path / "c.json", _curves()[:1])
    before = p.read_bytes()
    with pytest.raises(ValueError):
        save_curves(p, [_curves()[0], "not a curve"])
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["c.json"]  # no temporary left over


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("a.json", "{not json", "not valid JSON"),
        ("b.json", '{"format": "other"}', "not a nervecore.curves"),
        ("c.json", '{"format": "nervecore.curves", "version": 9, "curves": []}', "version"),
        ("d.json", '{"format": "nervecore.curves", "version": 1, "curves": [{"kind": "line", "params": {}}]}', "start"),
        ("e.obj", "v 0 0 0\nl 1 7\n", "missing vertices"),
        ("f.obj", "v 0 0 x\n", "bad number"),
        ("g.ply", "hello\n", "magic"),
        ("h.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown PLY format"),
        ("i.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n", "promises 3"),
    ],
)
def test_bad_files_raise_value_error_naming_the_file(tmp_path, name, text, match):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_curves(p)
    assert name in str(info.value)
