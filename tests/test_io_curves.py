"""save_curves / load_curves: JSON round trips exactly, OBJ and PLY keep the polylines; writes
are atomic; bad files give a ValueError naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hypothesis import given, settings
from hypothesis import strategies as st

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


# ---------------------------------------------------------------------- output size and schema
def _validate(doc, schema, root=None, where="$"):
    """A minimal JSON Schema check (the keywords nervecore's schema uses); raises AssertionError."""
    root = root or schema
    if "$ref" in schema:
        node = root
        for key in schema["$ref"].lstrip("#/").split("/"):
            node = node[key]
        return _validate(doc, node, root, where)
    types = {"object": dict, "array": list, "number": (int, float), "integer": int, "boolean": bool,
             "null": type(None), "string": str}
    if "type" in schema:
        names = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        ok = any(isinstance(doc, types[n]) and not (n in ("number", "integer") and isinstance(doc, bool))
                 for n in names)
        assert ok, f"{where}: {type(doc).__name__} is not {names}"
    if "const" in schema:
        assert doc == schema["const"] and type(doc) is type(schema["const"]), f"{where}: not {schema['const']!r}"
    if "enum" in schema:
        assert doc in schema["enum"], f"{where}: {doc!r} not in {schema['enum']}"
    if isinstance(doc, (int, float)) and not isinstance(doc, bool):
        if "minimum" in schema:
            assert doc >= schema["minimum"], f"{where}: below the minimum"
        if "exclusiveMinimum" in schema:
            assert doc > schema["exclusiveMinimum"], f"{where}: not above {schema['exclusiveMinimum']}"
    if isinstance(doc, dict):
        for key in schema.get("required", []):
            assert key in doc, f"{where}: missing {key!r}"
        for key, sub in schema.get("properties", {}).items():
            if key in doc:
                _validate(doc[key], sub, root, f"{where}.{key}")
    if isinstance(doc, list):
        assert len(doc) >= schema.get("minItems", 0), f"{where}: too few items"
        assert len(doc) <= schema.get("maxItems", len(doc)), f"{where}: too many items"
        if "items" in schema:
            for i, item in enumerate(doc):
                _validate(item, schema["items"], root, f"{where}[{i}]")
    if "oneOf" in schema:
        passed = 0
        for sub in schema["oneOf"]:
            try:
                _validate(doc, sub, root, where)
                passed += 1
            except AssertionError:
                pass
        assert passed == 1, f"{where}: matches {passed} of the oneOf branches, not one"


def _schema():
    from nervecore.io import JSON_SCHEMA

    return json.loads(JSON_SCHEMA.read_text())


@pytest.mark.parametrize("pwl, samples", [(True, True), (False, True), (True, False)])
def test_written_json_matches_the_shipped_schema(tmp_path, pwl, samples):
    p = save_curves(tmp_path / "c.json", _curves(), _pwl() if pwl else None, samples=samples)
    doc = json.loads(p.read_text())
    _validate(doc, _schema())
    assert all(("points" in c) == samples for c in doc["curves"])


@pytest.mark.parametrize("edit", [
    lambda d: d.update(format="other"),
    lambda d: d.update(version=2),
    lambda d: d["curves"][0].update(kind="ellipse"),
    lambda d: d["curves"][1]["params"].update(radius=-1),
    lambda d: d["curves"][1]["params"].pop("normal"),
    lambda d: d["curves"][3]["params"].update(degree=0),
    lambda d: d["curves"][0]["params"].update(start=[0, 0]),
    lambda d: d["pwl"].update(edges=[[0, -1]]),
    lambda d: d["curves"][0].update(points=[[0, 0, 0]]),
    lambda d: d.pop("curves"),
])
def test_the_schema_rejects_broken_files(tmp_path, edit):
    doc = json.loads(save_curves(tmp_path / "c.json", _curves(), _pwl()).read_text())
    _validate(doc, _schema())
    edit(doc)
    with pytest.raises(AssertionError):
        _validate(doc, _schema())


def test_the_schema_ships_in_the_package():
    import importlib.resources

    text = importlib.resources.files("nervecore").joinpath("curves.schema.json").read_text()
    assert json.loads(text)["title"] == "nervecore.curves"


def test_no_samples_keeps_the_parametric_data(tmp_path):
    cs = _curves()
    full = save_curves(tmp_path / "a.json", cs, _pwl())
    bare = save_curves(tmp_path / "b.json", cs, _pwl(), samples=False)
    assert bare.stat().st_size < full.stat().st_size / 3
    back, _ = load_curves(bare)
    for a, b in zip(back, cs):
        assert np.array_equal(a.sample(17), b.sample(17))
    for ext in ("obj", "ply"):
        with pytest.raises(ValueError, match="dense samples only"):
            save_curves(tmp_path / f"c.{ext}", cs, samples=False)


def test_binary_ply_reads_back_as_the_ascii_one(tmp_path):
    cs, g = _curves(), _pwl()
    a = save_curves(tmp_path / "a.ply", cs, g)
    b = save_curves(tmp_path / "b.ply", cs, g, binary=True)
    assert b"binary_little_endian" in b.read_bytes()[:80] and b.stat().st_size < a.stat().st_size
    (ca, ga), (cb, gb) = load_curves(a), load_curves(b)
    for x, y in zip(ca, cb):
        assert np.array_equal(x.params["control_points"], y.params["control_points"]) and x.closed == y.closed
    assert np.array_equal(ga.vertices, gb.vertices) and np.array_equal(ga.edges, gb.edges)
    b.write_bytes(b.read_bytes()[:-20])
    with pytest.raises(ValueError, match="b.ply.*truncated"):
        load_curves(b)


def test_spacing_is_a_fraction_of_the_diagonal_with_a_cap(tmp_path):
    from nervecore.io import sample_counts

    line = Curve.line([0, 0, 0], [3, 4, 0])  # 5 long: its own diagonal
    assert sample_counts([line]) == [201]  # 0.005 of the diagonal
    assert sample_counts([line], spacing=0.1) == [11]
    assert sample_counts([line], spacing=0.1, size=50.0) == [2]
    assert sample_counts([line], spacing=1e-6) == [1000]  # the cap per curve
    assert sample_counts([line], spacing=1e-6, max_samples=50) == [50]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="spacing"):
            sample_counts([line], spacing=bad)
    with pytest.raises(ValueError, match="c.json.*spacing"):
        save_curves(tmp_path / "c.json", [line], spacing=-1)


@settings(max_examples=25)
@given(st.floats(-6, 6), st.sampled_from(["json", "obj", "ply"]))
def test_outputs_do_not_depend_on_the_units(exp, ext):
    """The same curves in any unit from 1e-6 to 1e6: the same samples (scaled) and files of
    about the same size (only the numbers' digits differ)."""
    import tempfile
    from pathlib import Path

    s = 10.0**exp
    cs = _curves()
    scaled = [c.transformed(lambda x: np.asarray(x) * s, s) for c in cs]
    g = _pwl()
    gs = PWL(g.vertices * s, g.edges)
    with tempfile.TemporaryDirectory() as d:
        a = save_curves(Path(d) / f"a.{ext}", cs, g)
        b = save_curves(Path(d) / f"b.{ext}", scaled, gs)
        (ca, _), (cb, _) = load_curves(a), load_curves(b)
        for x, y in zip(ca, cb):
            pa, pb = x.sample(9), y.sample(9)
            assert np.allclose(pa * s, pb, rtol=1e-6, atol=1e-6 * s)
        if ext == "json":
            na = [len(c["points"]) for c in json.loads(a.read_text())["curves"]]
            assert na == [len(c["points"]) for c in json.loads(b.read_text())["curves"]]
        assert 0.7 < b.stat().st_size / a.stat().st_size < 1.4
