"""B-spline fits never swing away from their polyline (a bridged gap, clustered vertices)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from nervecore.curves import Curve
from nervecore.fitting import fit_bspline, spline_stays_near


def _gappy_loop(seed: int, n: int = 50, gap: float = 0.44) -> np.ndarray:
    """A wobbly closed loop of ~l-spaced vertices with one long bridged gap and a few
    near-duplicate vertices: the shape of a network graph's chain that made a periodic
    least-squares spline swing 60x the part's size."""
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    ang[1:] = ang[0] + np.cumsum(np.full(n - 1, (2 * np.pi - gap / 0.6) / (n - 1)))
    r = 0.6 + rng.normal(0, 0.01, n)
    pts = np.stack([r * np.cos(ang), r * np.sin(ang), 0.2 + rng.normal(0, 0.005, n)], 1)
    dup = rng.choice(n - 2, 3, replace=False) + 1
    pts[dup] = pts[dup - 1] + 1e-4 * rng.normal(size=(3, 3))
    return np.concatenate([pts, pts[:1]])


@given(seed=st.integers(0, 2**31 - 1), closed=st.booleans())
def test_fits_stay_near_their_polyline(seed, closed):
    pts = _gappy_loop(seed)
    if not closed:
        pts = pts[:-1]
    c = fit_bspline(pts, closed=closed)
    assert spline_stays_near(c, pts)
    assert np.abs(c.sample(400)).max() < 1.0  # the loop has radius 0.6
    assert np.allclose(c.sample(2)[0], pts[0]) and np.allclose(c.sample(2)[-1], pts[-1])


def test_the_check_rejects_a_swinging_spline():
    pts = np.stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)], 1)
    ctrl = np.stack([np.linspace(0, 1, 6), [0, 0, 5.0, 0, 0, 0], np.zeros(6)], 1)  # a bump 5 high
    wild = Curve.bspline(2, np.r_[0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1], ctrl)
    assert not spline_stays_near(wild, pts)
    tame = Curve.bspline(2, np.r_[0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1], ctrl * [1, 0, 1])
    assert spline_stays_near(tame, pts)
