"""Synthetic parts: deterministic per seed, valid ground truth, retries on failed modelling steps."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("OCP")

from nervecore.data import CURVE_KINDS, synthetic_shape  # noqa: E402
from nervecore.data import synthetic as syn  # noqa: E402

SEEDS = [0, 1, 2, 7, 11]


@pytest.fixture(scope="module")
def shapes():
    return {s: synthetic_shape(s, n_points=2048) for s in SEEDS}


def test_invariants(shapes):
    for seed, shape in shapes.items():
        assert shape.points.shape == (2048, 3) and shape.points.dtype == np.float32
        assert shape.num_curves >= 3, seed
        assert set(shape.kinds) <= set(CURVE_KINDS)
        allp = np.concatenate([shape.points, shape.curve_points()])
        # normalised on the tessellation's vertices too: a curved face's extreme may lie
        # between samples, so the samples' own box matches only to the tessellation tolerance
        assert np.abs(allp).max() <= 0.95 + 1e-9
        assert np.isclose(np.abs(allp).max(), 0.95, atol=1e-3), seed
        np.testing.assert_allclose((allp.max(0) + allp.min(0)) / 2, 0, atol=1e-3)
        for c in shape.curves:
            assert np.linalg.norm(np.diff(c, axis=0), axis=1).max() <= 0.005 + 1e-12
        np.testing.assert_allclose(np.linalg.norm(shape.normals, axis=1), 1.0, atol=1e-4)
        assert shape.meta["seed"] == seed and shape.meta["family"] in syn.FAMILIES
        assert shape.name == f"synth_{seed:07d}"


def test_deterministic_per_seed(shapes):
    again = synthetic_shape(7, n_points=2048)
    ref = shapes[7]
    np.testing.assert_array_equal(again.points, ref.points)
    assert again.kinds == ref.kinds
    for a, b in zip(again.curves, ref.curves):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(shapes[0].points, shapes[1].points)


def test_failed_step_moves_to_next_variation(monkeypatch):
    calls = []

    def flaky(builder):
        def wrapped(rng):
            calls.append(1)
            if len(calls) == 1:
                raise syn._Failed("boolean refused")
            return builder(rng)
        return wrapped

    monkeypatch.setattr(syn, "_BUILDERS", {k: flaky(v) for k, v in syn._BUILDERS.items()})
    shape = synthetic_shape(5, n_points=512)
    assert shape.meta["variation"] == 1 and len(calls) == 2


def test_every_variation_failing_falls_back(monkeypatch):
    def broken(rng):
        raise syn._Failed("always")

    monkeypatch.setattr(syn, "_BUILDERS", {k: broken for k in syn._BUILDERS})
    shape = synthetic_shape(5, n_points=512)
    assert shape.meta["variation"] == -1 and shape.kinds == ["line"] * 12


def test_programming_errors_are_not_swallowed(monkeypatch):
    def buggy(rng):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(syn, "_BUILDERS", {k: buggy for k in syn._BUILDERS})
    with pytest.raises(ZeroDivisionError):
        synthetic_shape(5, n_points=512)


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed(seed):
    with pytest.raises(ValueError, match="seed"):
        synthetic_shape(seed)


NEW_FAMILIES = ["sheet", "turned", "freeform", "blended", "perforated"]


@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_new_families_give_valid_parts(family):
    """Every family builds (forced by name), with curves inside the grid and kinds it promises."""
    shapes = [synthetic_shape(s, n_points=1024, family=family) for s in (3, 4)]
    for shape in shapes:
        assert shape.meta["family"] == family and shape.meta["variation"] >= 0
        assert shape.num_curves >= 1 and set(shape.kinds) <= set(CURVE_KINDS)
        assert np.abs(shape.curve_points()).max() <= 0.95 + 1e-9
    assert not np.array_equal(shapes[0].points, shapes[1].points)


def test_freeform_parts_have_bspline_edges():
    kinds = [k for s in (0, 1, 2) for k in synthetic_shape(s, n_points=512, family="freeform").kinds]
    assert "bspline" in kinds


def test_thin_profile_strip_and_bend_sides():
    """The sheet profile is a strip of thickness t round its centre line, and each bend's inner
    vertex (filleted with r, the outer one with r + t) lies on the inside of the turn."""
    t = 2.0
    centre = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [4.0, 8.0]])  # two left turns
    poly, bends = syn._thin_profile(centre, t)
    assert poly.shape == (8, 2) and len(bends) == 2
    # the first segment's two sides lie t / 2 either side of y = 0
    assert np.allclose(sorted([poly[0, 1], poly[-1, 1]]), [-t / 2, t / 2])
    inside = centre[1:3].mean(0) + np.array([-3.0, 0.0])  # a point inside both turns
    for (inner, outer), corner in zip(bends, centre[1:3]):
        assert np.linalg.norm(poly[inner] - inside) < np.linalg.norm(poly[outer] - inside)
        assert np.isclose(np.linalg.norm(poly[inner] - corner), t / 2 * np.sqrt(2))
    right = syn._thin_profile(centre * np.array([1.0, -1.0]), t)[1]  # mirrored: right turns
    assert [b[0] for b in right] == [b[1] for b in bends]


def test_unknown_family():
    with pytest.raises(ValueError, match="unknown family 'gear'"):
        synthetic_shape(0, family="gear")
