"""The paper's metrics: CD/HD definitions, arc-length resampling, grid metrics under masks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

import nervecore
from nervecore import metrics

from .strategies import curve_sets, polylines


@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 10_000))
def test_cd_hd_match_brute_force(n, m, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    d = cdist(a, b)
    cd = np.mean(d.min(1) ** 2) + np.mean(d.min(0) ** 2)
    hd = (d.min(1).max() + d.min(0).max()) / 2
    assert np.isclose(metrics.chamfer_distance(a, b), cd)
    assert np.isclose(metrics.hausdorff_distance(a, b), hd)
    assert np.allclose(metrics.curve_distances(a, b), (cd, hd))
    assert np.isclose(metrics.chamfer_distance(b, a), cd)  # symmetric


def test_cd_hd_hand_example():
    a = np.zeros((1, 3))
    b = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0]])
    assert np.isclose(metrics.chamfer_distance(a, b), 0.25 + (0.25 + 1.0) / 2)
    assert np.isclose(metrics.hausdorff_distance(a, b), (0.5 + 1.0) / 2)
    with pytest.raises(ValueError, match="empty"):
        metrics.chamfer_distance(a, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="NaN"):
        metrics.hausdorff_distance(a, np.full((1, 3), np.nan))


@given(polylines(), st.floats(0.005, 0.5))
def test_resample_spacing_and_end_points(poly, h):
    out = metrics.resample(poly, h)
    assert np.array_equal(out[0], poly[0]) and np.array_equal(out[-1], poly[-1])
    length = np.linalg.norm(np.diff(poly, axis=0), axis=1).sum()
    assert len(out) == max(int(np.ceil(length / h - 1e-12)), 0) + 1 if length > 0 else len(out) == 1
    # consecutive samples are at most h apart (chords are shorter than arcs)
    if len(out) > 1:
        assert np.linalg.norm(np.diff(out, axis=0), axis=1).max() <= h + 1e-9


def test_resample_straight_line_is_uniform():
    out = metrics.resample(np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0, 0], [1.0, 0, 0]]), 0.1)
    np.testing.assert_allclose(out[:, 0], np.linspace(0, 1, 11), atol=1e-12)


@given(curve_sets(max_curves=3))
def test_grid_metrics_of_a_perfect_prediction(case):
    r, curves = case
    gt = nervecore.encode(curves, r)
    m = metrics.grid_metrics(gt, gt)
    assert m.recall == m.precision == m.orientation_correct == 1.0 and m.point_distance == 0.0


def test_grid_metrics_hand_example():
    r = 8
    gt = nervecore.encode([np.array([[-0.9, 0.05, 0.05], [0.9, 0.05, 0.05]])], r)
    pred = nervecore.NerveGrid.empty(r)
    occ = gt.occupied_indices()
    keep = occ[: len(occ) // 2]
    pred.occupancy[tuple(keep.T)] = True
    pred.occupancy[0, 0, 0] = True  # a false positive
    pred.points[:] = gt.points
    pred.points[tuple(keep[0])] += 0.01
    m = metrics.grid_metrics(pred, gt)
    assert m.recall == pytest.approx(len(keep) / len(occ))
    assert m.precision == pytest.approx(len(keep) / (len(keep) + 1))
    # C_e and D_p are taken where GT and prediction are both occupied (the kept half). No flags
    # predicted: only a cube whose GT has no flags is right - the line's first cube.
    assert m.orientation_correct == pytest.approx(1 / len(keep))
    assert m.point_distance == pytest.approx(0.01 * np.sqrt(3) / len(keep))
    # M_o from input points: cubes far from the points do not count
    pts = gt.occupied_points()[:2]
    m2 = metrics.grid_metrics(pred, gt, points=pts)
    assert m2.precision == pytest.approx(1.0)
    with pytest.raises(ValueError, match="resolutions differ"):
        metrics.grid_metrics(nervecore.NerveGrid.empty(4), gt)


def test_surface_mask_dilates_by_face_neighbours():
    r = 8
    p = np.array([[0.01, 0.01, 0.01]])  # cube (4,4,4)
    mask = metrics.surface_mask(p, r)
    assert mask.sum() == 7 and mask[4, 4, 4] and mask[3, 4, 4] and mask[4, 5, 4]
    corner = metrics.surface_mask(np.array([[-1.0, -1.0, -1.0]]), r)
    assert corner.sum() == 4 and not corner[r - 1, 0, 0]  # no wrap-around
