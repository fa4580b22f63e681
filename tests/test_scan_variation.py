"""Training-time scan variation: point counts in range, noise bounded, reproducible per seed."""

from __future__ import annotations

import numpy as np
import pytest

from nervecore.data import ScanVariation, Shape, augment
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def shape():
    part = plate_with_hole(n_points=8192)
    return Shape(points=part.points, curves=part.curves, kinds=part.kinds)


def test_point_counts_and_noise_are_bounded(shape):
    step = ScanVariation(min_points=1000, max_points=8192, max_noise=0.5, noise_probability=1.0, resolution=32)
    counts = []
    for seed in range(20):
        out = augment(shape, step, seed)
        counts.append(out.num_points)
        # every kept point is a noisy copy of an input point: within a few sigma (0.5 l)
        from scipy.spatial import cKDTree

        d, _ = cKDTree(shape.points).query(out.points)
        assert d.max() < 6 * 0.5 * (2 / 32)
        assert out.curves is shape.curves or all(np.array_equal(a, b) for a, b in zip(out.curves, shape.curves))
    assert min(counts) >= 1000 and max(counts) <= 8192 and len(set(counts)) > 10


def test_reproducible_per_seed(shape):
    step = ScanVariation()
    a, b = augment(shape, step, [3, 1, 4]), augment(shape, step, [3, 1, 4])
    assert np.array_equal(a.points, b.points)
    assert not np.array_equal(a.points, augment(shape, step, [3, 1, 5]).points)


def test_bad_options():
    with pytest.raises(ValueError, match="min_points"):
        ScanVariation(min_points=5000, max_points=100)
    with pytest.raises(ValueError, match="max_noise"):
        ScanVariation(max_noise=-1)
