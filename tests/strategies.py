"""Hypothesis strategies for curves in the grid frame: segments, polylines, circles, helices,
random splines, with coordinates optionally snapped exactly onto grid planes, edges and corners."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from scipy.interpolate import make_interp_spline

resolutions = st.one_of(st.sampled_from([8, 16, 32, 64, 128]), st.integers(8, 128))
coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=64)
point = st.tuples(coord, coord, coord).map(np.array)


def _fit_inside(p: np.ndarray) -> np.ndarray:
    """Scale a curve about the origin so it lies inside [-1, 1]^3."""
    m = np.abs(p).max()
    return p / m * 0.999 if m > 0.999 else p


@st.composite
def segments(draw) -> np.ndarray:
    return np.stack([draw(point), draw(point)])


@st.composite
def polylines(draw) -> np.ndarray:
    n = draw(st.integers(2, 8))
    return np.stack([draw(point) for _ in range(n)])


@st.composite
def circles(draw) -> np.ndarray:
    centre = np.array([draw(st.floats(-0.5, 0.5)) for _ in range(3)])
    radius = draw(st.floats(0.01, 0.45))
    normal = np.array([draw(st.floats(-1, 1)) for _ in range(3)])
    if np.linalg.norm(normal) < 1e-3:
        normal = np.array([0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    n = draw(st.integers(4, 120))
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    p = centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    p[-1] = p[0]  # closed: exactly repeated first point
    return _fit_inside(p)


@st.composite
def helices(draw) -> np.ndarray:
    radius = draw(st.floats(0.05, 0.6))
    turns = draw(st.floats(0.3, 4.0))
    height = draw(st.floats(0.0, 1.6))
    n = draw(st.integers(8, 200))
    t = np.linspace(0.0, 2.0 * np.pi * turns, n)
    p = np.stack([radius * np.cos(t), radius * np.sin(t), np.linspace(-height / 2, height / 2, n)], axis=1)
    return _fit_inside(p + np.array([draw(st.floats(-0.3, 0.3)) for _ in range(3)]))


@st.composite
def splines(draw) -> np.ndarray:
    k = draw(st.integers(4, 7))
    ctrl = np.stack([draw(point) * 0.9 for _ in range(k)])
    n = draw(st.integers(10, 150))
    spl = make_interp_spline(np.linspace(0, 1, k), ctrl, k=3)
    return _fit_inside(spl(np.linspace(0, 1, n)))


any_curve = st.one_of(segments(), polylines(), circles(), helices(), splines())


def snap(curve: np.ndarray, resolution: int, mask: np.ndarray) -> np.ndarray:
    """Move the masked coordinates exactly onto their nearest grid plane (edges and corners
    appear where two or three coordinates of a point are snapped)."""
    l = 2.0 / resolution
    snapped = np.clip(np.round((curve + 1.0) / l) * l - 1.0, -1.0, 1.0)
    return np.where(mask, snapped, curve)


@st.composite
def curve_sets(draw, max_curves: int = 4):
    """(resolution, list of curves), some coordinates snapped onto grid planes."""
    r = draw(resolutions)
    curves = []
    for _ in range(draw(st.integers(1, max_curves))):
        c = draw(any_curve)
        mode = draw(st.sampled_from(["none", "some", "all", "points"]))
        if mode == "some":
            rng = np.random.default_rng(draw(st.integers(0, 2**31)))
            c = snap(c, r, rng.random(c.shape) < 0.5)
        elif mode == "all":
            c = snap(c, r, np.ones(c.shape, bool))
        elif mode == "points":  # whole vertices on grid corners
            rng = np.random.default_rng(draw(st.integers(0, 2**31)))
            c = snap(c, r, (rng.random(len(c)) < 0.5)[:, None] & np.ones((1, 3), bool))
        if draw(st.booleans()) and len(c) > 1:
            c = np.repeat(c, 2, axis=0)  # repeated points: zero-length segments
        curves.append(c)
    return r, curves
