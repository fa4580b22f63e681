"""Curve-instance matching (``nervecore.metrics.match_curves``): one-to-one, CD below a threshold."""

from __future__ import annotations

from itertools import permutations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from nervecore.metrics import MATCH_CD, match_curves, resample

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def curve_sets(draw, min_curves=1, max_curves=5):
    """Protocol samples (every 0.01) of a few random polylines, each in its own unit box
    [-1, 1]^3 + (4 i, 0, 0): no two curves of a set can match (CD >= 2 * 2^2)."""
    out = []
    for i in range(draw(st.integers(min_curves, max_curves))):
        n = draw(st.integers(2, 4))
        poly = np.array([[draw(coord) for _ in range(3)] for _ in range(n)]) + [4.0 * i, 0.0, 0.0]
        out.append(resample(poly, 0.01))
    return out


def segment(y, z=0.0, x0=0.0, x1=0.5):
    return resample(np.array([[x0, y, z], [x1, y, z]]), 0.01)


@given(curve_sets())
def test_identical_sets_match_completely(curves):
    m = match_curves(curves, [c.copy() for c in curves])
    assert m.matches == len(curves)
    assert m.precision == m.recall == m.f1 == 1.0


@given(curve_sets(), st.integers(0, 10_000))
def test_an_extra_far_away_prediction_lowers_precision_only(curves, seed):
    far = curves[seed % len(curves)] + [0.0, 10.0, 0.0]  # CD to every curve >= 2 * 8^2
    m = match_curves(curves + [far], curves)
    assert m.matches == len(curves)
    assert m.recall == 1.0
    assert m.precision == pytest.approx(len(curves) / (len(curves) + 1))
    assert m.f1 < 1.0


@given(curve_sets(min_curves=2), st.integers(0, 10_000))
def test_a_missed_gt_curve_lowers_recall_only(curves, seed):
    k = seed % len(curves)
    m = match_curves(curves[:k] + curves[k + 1:], curves)  # the prediction lacks GT curve k
    assert m.matches == len(curves) - 1
    assert m.precision == 1.0
    assert m.recall == pytest.approx((len(curves) - 1) / len(curves))
    assert m.f1 < 1.0


@given(curve_sets(), st.integers(0, 10_000))
def test_matching_is_one_to_one(curves, seed):
    k = seed % len(curves)
    m = match_curves([curves[k], curves[k].copy()], curves)  # two copies of one GT curve
    assert m.matches == 1
    assert m.precision == 0.5 and m.recall == pytest.approx(1 / len(curves))
    assert len({i for i, _ in m.pairs}) == len({j for _, j in m.pairs}) == m.matches


def _brute_force_matches(pred, gt, threshold):
    """The largest number of one-to-one pairs with CD < threshold, by trying every assignment."""
    ok = np.zeros((len(pred), len(gt)), bool)
    for i, p in enumerate(pred):
        for j, g in enumerate(gt):
            d = cdist(p, g)
            ok[i, j] = np.mean(d.min(1) ** 2) + np.mean(d.min(0) ** 2) < threshold
    if len(pred) > len(gt):
        ok = ok.T
    return max((sum(ok[i, j] for i, j in enumerate(perm)) for perm in permutations(range(ok.shape[1]), ok.shape[0])),
               default=0)


@given(st.integers(1, 4), st.integers(1, 4), st.integers(0, 10_000))
def test_the_most_matches_as_brute_force(n, m, seed):
    # Segments close to one another so that several pairs compete for the same curves.
    rng = np.random.default_rng(seed)
    pred = [segment(y) for y in rng.uniform(0.0, 0.12, n)]
    gt = [segment(y) for y in rng.uniform(0.0, 0.12, m)]
    match = match_curves(pred, gt, 0.005)
    assert match.matches == _brute_force_matches(pred, gt, 0.005)
    assert all(cd < 0.005 for cd in match.cds)


def test_optimal_where_greedy_would_lose_a_match():
    # Parallel segments of one length: CD = 2 d^2. A is nearest G1 (0.0008) but also matches G2
    # (0.0032); B matches G1 only (0.0032). Greedy by CD takes A-G1 and leaves B unmatched.
    g1, g2 = segment(0.0), segment(0.06)
    a, b = segment(0.02), segment(-0.04)
    m = match_curves([a, b], [g1, g2], 0.005)
    assert sorted(m.pairs) == [(0, 1), (1, 0)]
    np.testing.assert_allclose(sorted(m.cds), [0.0032, 0.0032], rtol=1e-9)
    assert m.precision == m.recall == m.f1 == 1.0


def test_threshold_and_empty_sets():
    g = segment(0.0)
    assert MATCH_CD == 0.005
    assert match_curves([segment(0.04)], [g]).matches == 1  # CD 0.0032 < 0.005
    assert match_curves([segment(0.04)], [g], threshold=0.002).matches == 0
    none = match_curves([], [g])
    assert (none.precision, none.recall, none.f1) == (0.0, 0.0, 0.0)
    assert match_curves([g], []).f1 == 0.0
    assert match_curves([], []).f1 == 1.0
    with pytest.raises(ValueError, match="threshold"):
        match_curves([g], [g], threshold=0.0)
    with pytest.raises(ValueError, match="empty"):
        match_curves([np.zeros((0, 3))], [g])
