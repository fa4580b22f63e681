"""Augmentations: noise in cube units, resampling, random rotation with re-normalisation; seeded."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore import Normalization
from nervecore.data import Compose, Noise, Normalize, Resample, Rotate, Shape, augment, random_rotation


def _shape(seed: int = 0, n: int = 4096) -> Shape:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.95, 0.95, (n, 3)) * np.array([1.0, 0.5, 0.1])
    pts[0] = [-0.95, -0.2, 0.0]
    pts[1] = [0.95, 0.2, 0.0]
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    curves = [np.linspace([-0.95, -0.4, 0], [0.95, -0.4, 0], 50), np.linspace([0, 0.3, 0.05], [0, -0.3, 0.05], 20)]
    return Shape(points=pts, curves=curves, kinds=["line", "line"], normals=nrm,
                 transform=Normalization(center=[10.0, -3.0, 2.0], scale=0.02), name="t")


def test_noise_sigma_in_cube_units():
    shape = _shape()
    for sigma, r in [(0.25, 32), (0.5, 64)]:
        noisy = Noise(sigma, resolution=r)(shape, np.random.default_rng(1))
        d = (noisy.points.astype(np.float64) - shape.points).ravel()
        assert abs(d.std() - sigma * 2.0 / r) < 0.05 * sigma * 2.0 / r
        assert abs(d.mean()) < 0.1 * sigma * 2.0 / r
        for a, b in zip(noisy.curves, shape.curves):
            np.testing.assert_array_equal(a, b)  # curves are the ground truth: never noised
    assert Noise(0.0)(shape, np.random.default_rng(0)) is shape
    with pytest.raises(ValueError):
        Noise(-1.0)


@pytest.mark.parametrize("n", [16384, 8192, 4096, 100])
def test_resample_counts_and_subset(n):
    shape = _shape()
    out = Resample(n)(shape, np.random.default_rng(0))
    assert out.num_points == n and out.normals.shape == (n, 3)
    rows = {tuple(p) for p in shape.points.tolist()}
    assert all(tuple(p) in rows for p in out.points.tolist())
    if n <= shape.num_points:
        assert len({tuple(p) for p in out.points.tolist()}) == n  # without replacement
    with pytest.raises(ValueError):
        Resample(0)


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_rotation_is_a_rotation(seed):
    q = random_rotation(np.random.default_rng(seed))
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(q), 1.0)


@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), twice=st.booleans())
def test_rotate_keeps_geometry_and_maps_back(seed, twice):
    shape = _shape()
    steps = [Rotate(), Rotate()] if twice else [Rotate()]
    out = augment(shape, steps, seed=seed)
    allp = np.concatenate([out.points, out.curve_points()])
    assert np.isclose(np.abs(allp - (allp.max(0) + allp.min(0)) / 2).max(), 0.95, atol=1e-6)
    assert np.all((allp.max(0) + allp.min(0)) / 2 < 1e-6)
    # rigid up to one scale factor: distance ratios are preserved
    i, j = np.array([0, 5, 17]), np.array([1, 9, 33])
    before = np.linalg.norm(shape.points[i] - shape.points[j], axis=1)
    after = np.linalg.norm(out.points[i].astype(np.float64) - out.points[j], axis=1)
    np.testing.assert_allclose(after / before, (after / before)[0], rtol=1e-4)
    # normals rotate with the shape and stay unit
    np.testing.assert_allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-5)
    # both frames map back to the same source coordinates
    np.testing.assert_allclose(out.shape_to_source(out.curves[0]), shape.shape_to_source(shape.curves[0]), atol=1e-6)
    np.testing.assert_allclose(out.shape_to_source(out.points[:50]), shape.shape_to_source(shape.points[:50]),
                               atol=1e-3)  # float32 points


def test_compose_is_seeded_and_deterministic():
    shape = _shape()
    chain = Compose([Rotate(), Resample(1000), Noise(0.5, 32)])
    a = augment(shape, chain, seed=7)
    b = augment(shape, chain, seed=7)
    c = augment(shape, chain, seed=8)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.curves[0], b.curves[0])
    assert not np.array_equal(a.points, c.points)
    assert a.num_points == 1000


def test_normalize_maps_back():
    shape = _shape()
    big = shape.replace(curves=[c * 1.2 for c in shape.curves])  # curves past the grid
    out = Normalize(0.95)(big)
    allp = np.concatenate([out.points, out.curve_points()])
    assert np.isclose(np.abs(allp).max(), 0.95)
    np.testing.assert_allclose(out.shape_to_source(out.curves[1]), big.shape_to_source(big.curves[1]), atol=1e-9)
