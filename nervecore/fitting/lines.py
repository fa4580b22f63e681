"""The line fit and the line test of a vertex range (the chord from its first to its last
vertex, as a segment).

:func:`line_ok` is the one line test; ``version`` picks its kernel: ``"floats"`` (Python
floats vertex by vertex, stopping at the first vertex beyond ``mx``: fastest on short
ranges), ``"array"`` (NumPy on all vertices) or ``"auto"`` (floats up to
:data:`SMALL_LINE` vertices; beyond, five sample vertices in floats, then the array code).
All give the same answer (tested against each other and against :func:`line_fit` + ``ok``).
"""

from __future__ import annotations

from typing import List, Tuple

import numpy as np

from .fit import Fit
from .kernels import MAX, ONES3, SUM

__all__ = ["line_fit", "line_ok", "line_ok_floats", "line_ok_array", "line_samples", "SMALL_LINE"]


def line_fit(pts: np.ndarray) -> Fit:
    """The chord pts[0] -> pts[-1] and every vertex's distance to it (as a segment)."""
    a, b = pts[0], pts[-1]
    d = b - a
    L2 = float(d @ d)
    P = pts - a
    s = np.minimum(np.maximum(P @ d / L2, 0.0), 1.0) if L2 > 0 else np.zeros(len(pts))
    r = P - s[:, None] * d
    return Fit("line", {"start": a, "end": b}, np.sqrt(np.einsum("ij,ij->i", r, r)))


# Below this many vertices the line test runs on Python floats: NumPy's fixed cost per call
# (~1 us, ten calls) outweighs the per-vertex loop (measured crossover ~35 vertices; most
# tests in the segmentation are on 4-16 vertices).
SMALL_LINE = 28


def line_ok(pts: np.ndarray, tol: float, mx: float, version: str = "auto") -> bool:
    """The line test alone: every vertex within ``mx`` of the chord segment pts[0] -> pts[-1]
    and their RMS distance within ``tol`` (``line_fit`` + ``ok`` without the residuals;
    the segmentation runs it thousands of times per part). ``version``: ``"auto"``,
    ``"floats"`` or ``"array"`` (see the module docstring)."""
    n = len(pts)
    if version == "floats":
        return line_ok_floats(pts.tolist(), tol, mx)
    if version == "array":
        return line_ok_array(pts, tol, mx)
    if version != "auto":
        raise ValueError(f"line_ok: version must be 'auto', 'floats' or 'array', got {version!r}")
    if n <= SMALL_LINE:
        return line_ok_floats(pts.tolist(), tol, mx)
    if not line_ok_floats(pts[list(line_samples(0, n))].tolist(), np.inf, mx):
        return False
    return line_ok_array(pts, tol, mx)


def line_samples(a: int, n: int) -> Tuple[int, int, int, int, int]:
    """Where :func:`line_ok` looks first on a long range of ``n`` vertices from ``a``.

    Most long ranges tested fail (probes past a line's end), nearly always with a vertex far
    off the chord near the quarter points: those three (with the chord's ends), in floats,
    settle most of them for a fraction of the array code's cost (one vertex beyond mx fails
    the test)."""
    return a, a + n // 4, a + n // 2, a + (3 * n) // 4, a + n - 1


def line_ok_array(pts: np.ndarray, tol: float, mx: float) -> bool:
    """:func:`line_ok` in array code, on all vertices."""
    n = len(pts)
    P = pts - pts[0]
    d = P[-1]
    L2 = float(d.dot(d))
    if L2 > 0:
        s = P.dot(d)
        s *= 1.0 / L2
        np.maximum(s, 0.0, out=s)
        np.minimum(s, 1.0, out=s)
        P -= np.multiply.outer(s, d)  # (d, P's last row, is read before the update)
    np.multiply(P, P, out=P)
    r2 = P.dot(ONES3)
    return bool(MAX(r2) <= mx * mx and SUM(r2) <= tol * tol * n)


def line_ok_floats(p: List[List[float]], tol: float, mx: float) -> bool:
    """:func:`line_ok` on a short list of points, in Python floats (stops at the first
    vertex farther than ``mx``)."""
    ax, ay, az = p[0]
    bx, by, bz = p[-1]
    dx, dy, dz = bx - ax, by - ay, bz - az
    L2 = dx * dx + dy * dy + dz * dz
    inv = 1.0 / L2 if L2 > 0 else 0.0
    mx2, total = mx * mx, 0.0
    for x, y, z in p[1:]:  # (the first vertex is the chord's start: distance 0.0 exactly)
        px, py, pz = x - ax, y - ay, z - az
        t = (px * dx + py * dy + pz * dz) * inv
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        rx, ry, rz = px - t * dx, py - t * dy, pz - t * dz
        r2 = rx * rx + ry * ry + rz * rz
        if r2 > mx2:
            return False
        total += r2
    return total <= tol * tol * len(p)
