"""Curve: construction checks, sampling, lengths, dict round trips (property tests)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nervecore import Curve
from nervecore.fitting import fit_bspline

finite = st.floats(-5, 5, allow_nan=False, allow_infinity=False)
vec = st.tuples(finite, finite, finite).map(np.array)
unit = vec.filter(lambda v: np.linalg.norm(v) > 1e-2).map(lambda v: v / np.linalg.norm(v))


@st.composite
def circles_and_arcs(draw):
    normal = draw(unit)
    x = draw(unit)
    x = x - (x @ normal) * normal
    if np.linalg.norm(x) < 1e-3:
        x = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    radius = draw(st.floats(0.01, 3.0))
    centre = draw(vec)
    if draw(st.booleans()):
        return Curve.circle(centre, normal, radius, x, draw(st.floats(-3, 3)))
    t0 = draw(st.floats(-3, 3))
    span = draw(st.floats(0.05, 6.2)) * draw(st.sampled_from([1, -1]))
    return Curve.arc(centre, normal, radius, x, t0, t0 + span)


@st.composite
def any_curve(draw):
    kind = draw(st.sampled_from(["line", "circ", "spline"]))
    if kind == "line":
        a = draw(vec)
        return Curve.line(a, a + draw(vec.filter(lambda v: np.linalg.norm(v) > 1e-3)))
    if kind == "circ":
        return draw(circles_and_arcs())
    n = draw(st.integers(5, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    pts = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    return fit_bspline(pts, closed=draw(st.booleans()) and n > 6, degree=draw(st.sampled_from([1, 2, 3])))


@given(any_curve(), st.integers(2, 300))
def test_sample_shape_ends_and_spacing(c, n):
    s = c.sample(n)
    assert s.shape == (n, 3) and np.all(np.isfinite(s))
    if c.closed:
        assert np.array_equal(s[0], s[-1])
    steps = np.linalg.norm(np.diff(s, axis=0), axis=1)
    # equal arc-length steps: no chord longer than the arc step (+ dense-sampling slack)
    assert steps.max() <= c.length / (n - 1) * 1.02 + 1e-9


@given(any_curve())
def test_length_matches_dense_polyline(c):
    s = c.sample(4000)
    poly = np.linalg.norm(np.diff(s, axis=0), axis=1).sum()
    assert poly == pytest.approx(c.length, rel=2e-3, abs=1e-9)


@given(circles_and_arcs(), st.integers(2, 50))
def test_circle_points_lie_on_circle(c, n):
    p = c.params
    q = c.sample(n) - p["center"]
    assert np.allclose(q @ p["normal"], 0.0, atol=1e-9)
    assert np.allclose(np.linalg.norm(q, axis=1), p["radius"], rtol=1e-9)
    expected = 2 * np.pi * p["radius"] if c.kind == "circle" else p["radius"] * abs(np.diff(p["angles"])[0])
    assert c.length == pytest.approx(expected)


@given(any_curve())
def test_dict_round_trip_through_json(c):
    d = json.loads(json.dumps(c.to_dict()))
    back = Curve.from_dict(d)
    assert back.kind == c.kind and back.closed == c.closed
    assert np.allclose(back.sample(17), c.sample(17), atol=1e-12)


@given(any_curve())
def test_sample_spacing_bound(c):
    s = c.sample_spacing(0.05)
    assert np.linalg.norm(np.diff(s, axis=0), axis=1).max() <= 0.05 + 1e-9


def test_line_basics():
    c = Curve.line([0, 0, 0], [3, 4, 0])
    assert c.length == 5 and not c.closed
    assert np.allclose(c.sample(3), [[0, 0, 0], [1.5, 2, 0], [3, 4, 0]])
    assert np.allclose(c.start, [0, 0, 0]) and np.allclose(c.end, [3, 4, 0])


def test_transformed_is_a_similarity():
    c = Curve.arc([1, 0, 0], [0, 0, 1], 2.0, [1, 0, 0], 0.0, 1.0)
    f = c.transformed(lambda x: np.asarray(x) * 3 + 1, 3.0)
    assert f.length == pytest.approx(3 * c.length)
    assert np.allclose(f.sample(9), c.sample(9) * 3 + 1)


@pytest.mark.parametrize(
    "kind, params, match",
    [
        ("spline", {}, "kind"),
        ("line", {"start": [0, 0], "end": [1, 1, 1]}, "start"),
        ("line", {"start": [0, 0, np.nan], "end": [1, 1, 1]}, "start"),
        ("circle", {"center": [0, 0, 0], "normal": [0, 0, 0], "radius": 1, "x_axis": [1, 0, 0], "angles": [0, 1]}, "normal"),
        ("arc", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": -1, "x_axis": [1, 0, 0], "angles": [0, 1]}, "radius"),
        ("arc", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1, "x_axis": [0, 0, 1], "angles": [0, 1]}, "x_axis"),
        ("arc", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1, "x_axis": [1, 0, 0], "angles": [0, 7]}, "2 pi"),
        ("bspline", {"degree": 2, "knots": [0, 0, 0, 1, 1], "control_points": np.zeros((3, 3))}, "knots"),
        ("bspline", {"degree": 0, "knots": [0, 1], "control_points": np.zeros((1, 3))}, "degree"),
    ],
)
def test_bad_parameters_raise_value_error(kind, params, match):
    with pytest.raises(ValueError, match=match):
        Curve(kind, params)


def test_from_dict_rejects_garbage():
    for bad in [None, [], {"kind": "line"}, {"kind": "line", "params": {"start": [0, 0, 0]}}, {"params": {}}]:
        with pytest.raises(ValueError):
            Curve.from_dict(bad)


def test_sample_needs_two_points():
    with pytest.raises(ValueError, match="n >= 2"):
        Curve.line([0, 0, 0], [1, 0, 0]).sample(1)
