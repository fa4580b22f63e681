"""Small shared kernels of the fits: 3-vector helpers in Python floats, the offsets' scatter
matrix and the plane through a chord.

The fits run thousands of times per part on a few to a few dozen vertices, where NumPy's
fixed cost per call (about a microsecond) dominates; these helpers work on Python floats
(``math``) or with one array product each.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np

__all__ = ["Vec3", "MAX", "SUM", "ONES3", "F64", "cross", "cross_floats", "dot3", "floats3", "perp_basis_floats",
           "scatter", "size_bound", "chord_plane", "chord_plane_of_scatter", "chord_offsets", "exact_size", "spread"]

Vec3 = Tuple[float, float, float]


MAX, SUM = np.maximum.reduce, np.add.reduce  # the ufunc reductions, without ndarray's wrappers


ONES3 = np.ones(3)


ONES3.flags.writeable = False  # a constant: r2 = (P * P) @ 1 sums each row


F64 = np.dtype(np.float64)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def cross_floats(a, b) -> Tuple[float, float, float]:
    """Cross product of two 3-vectors given as Python floats."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def floats3(x) -> List[float]:
    """A 3-vector parameter as Python floats (``np.asarray(x, float64).tolist()``, without
    the conversion call for the fits' own float64 arrays)."""
    if type(x) is np.ndarray and x.dtype == F64:
        return x.tolist()
    return np.asarray(x, dtype=np.float64).tolist()


def perp_basis_floats(d) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
    """Two unit vectors orthogonal to unit ``d`` and to each other, in Python floats
    (crossed with the axis ``d`` is least aligned with; ties go to the first, as np.argmin)."""
    d0, d1, d2 = d
    a0, a1, a2 = abs(d0), abs(d1), abs(d2)
    if a0 <= a1 and a0 <= a2:  # d x (1, 0, 0)
        e2 = (0.0, d2, -d1)
    elif a1 <= a2:  # d x (0, 1, 0)
        e2 = (-d2, 0.0, d0)
    else:  # d x (0, 0, 1)
        e2 = (d1, -d0, 0.0)
    s = math.sqrt(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2])
    e2 = (e2[0] / s, e2[1] / s, e2[2] / s)
    return e2, cross_floats(d, e2)


def scatter(P: np.ndarray) -> Tuple[float, float, float, float, float, float]:
    """The entries (s00, s01, s02, s11, s12, s22) of the 3x3 scatter matrix P^T P."""
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = P.T.dot(P).tolist()
    return s00, s01, s02, s11, s12, s22


def size_bound(S: Tuple[float, float, float, float, float, float]) -> float:
    """An upper bound of the largest |coordinate| of the offsets whose scatter is ``S``
    (every x_k^2 <= sum_k x_k^2 = s00; the margin covers the sum's rounding for any range
    this module fits), or 0.0 where the squares may have lost precision (under- or
    overflow): the caller then takes the exact maximum."""
    big = max(S[0], S[3], S[5])
    if not 1e-280 < big < 1e280:
        return 0.0
    return math.sqrt(big) * (1.0 + 1e-9)


def chord_plane(P: np.ndarray, e1: Vec3) -> Tuple[Vec3, Vec3]:
    """The plane through the chord (unit ``e1``) best fitting the vertex offsets ``P`` (from
    the chord's start): its in-plane direction ``m`` across the chord and its ``normal``
    (e1 x m), Python floats. ``m`` is the dominant direction of the offsets across the chord
    (a 2x2 eigenproblem in closed form), whose gram matrix comes from the 3x3 scatter matrix
    of the offsets (one array product, no per-vertex work)."""
    return chord_plane_of_scatter(scatter(P), e1)


def chord_plane_of_scatter(S: Tuple[float, float, float, float, float, float], e1: Vec3
                            ) -> Tuple[Vec3, Vec3]:
    """:func:`chord_plane` from the offsets' scatter matrix entries ``S`` (:func:`scatter`)."""
    s00, s01, s02, s11, s12, s22 = S
    u2, u3 = perp_basis_floats(e1)
    w2 = (s00 * u2[0] + s01 * u2[1] + s02 * u2[2], s01 * u2[0] + s11 * u2[1] + s12 * u2[2],
          s02 * u2[0] + s12 * u2[1] + s22 * u2[2])
    w3 = (s00 * u3[0] + s01 * u3[1] + s02 * u3[2], s01 * u3[0] + s11 * u3[1] + s12 * u3[2],
          s02 * u3[0] + s12 * u3[1] + s22 * u3[2])
    g22, g23, g33 = dot3(u2, w2), dot3(u3, w2), dot3(u3, w3)  # of (y2, y3) = P (u2, u3)
    phi = 0.5 * math.atan2(2.0 * g23, g22 - g33)
    cp, sp = math.cos(phi), math.sin(phi)
    m = (cp * u2[0] + sp * u3[0], cp * u2[1] + sp * u3[1], cp * u2[2] + sp * u3[2])
    return m, cross_floats(e1, m)  # (the normal = cp u3 - sp u2: out of the plane)


def chord_offsets(pts: np.ndarray):
    """What both arc fits start from: the offsets ``P`` from the first vertex, the chord
    (P's last row, as floats), its length, the offsets' scatter (:func:`scatter`) and their
    size for the degeneracy tests - a bound of the largest |coordinate|, the exact maximum
    only where the bound does not settle whether there is a chord. None when all the
    vertices coincide."""
    P = pts - pts[0]
    c = tuple(P[-1].tolist())
    L = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    S = scatter(P)
    size = size_bound(S)
    if not L > 1e-9 * size:
        size = exact_size(P)
        if not size > 0:
            return None
    return P, c, L, S, size


def exact_size(P: np.ndarray) -> float:
    """The largest |coordinate| of the offsets ``P``."""
    return float(MAX(np.abs(P), axis=None))


def spread(syy: float, P: np.ndarray, n: int) -> bool:
    """The arc fits' test that the offsets spread across the chord, ``syy`` against the
    exact size of the range (where its bound did not settle it)."""
    size = exact_size(P)
    return syy > 1e-18 * size * size * n
