"""The arc fit of a vertex range: the least-squares circle through both end vertices (plane
through the chord, algebraic fit with the ends as constraints), or a circle for a range back
to its start; and the flat-arc rule.

:func:`arc_fit` is the one arc fit; ``version`` picks its kernel: ``"floats"`` (Python
floats vertex by vertex, stopping at the first vertex beyond ``mx``), ``"array"`` (NumPy) or
``"auto"`` (floats up to :data:`SMALL_ARC` vertices, measured crossover ~30-32). A range
back to its start always takes the array code. Tested against each other.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .fit import Fit
from .kernels import MAX, SUM, chord_offsets, chord_plane_of_scatter, cross, spread

__all__ = ["arc_fit", "arc_fit_floats", "with_arrays", "flat_arc", "SMALL_ARC", "NO_CHORD"]


def arc_fit(pts: np.ndarray, tol: float = np.inf, mx: float = np.inf, arrays: bool = True,
            version: str = "auto") -> Optional[Fit]:
    """Arc (or, for a loop back to its start, circle) through pts[0] and pts[-1]; see fit_arc.
    Returns None early when the residuals miss ``tol`` / ``mx`` (saves the angle checks).

    The hot path of the segmentation: scalars are Python floats (``math``), and the per-vertex
    work is a handful of NumPy calls (one projection, one rotation, the residuals, the angles).
    ``arrays=False``: a short range's ``center``, ``normal`` and ``x_axis`` may come as float
    tuples (only :class:`~nervecore.fitting.chain.ChainFits` asks for that: it tests many ranges
    and keeps few, and hands out its fits through :func:`with_arrays`). ``version``:
    ``"auto"``, ``"floats"`` or ``"array"`` (see the module docstring).
    """
    n = len(pts)
    if version not in ("auto", "floats", "array"):
        raise ValueError(f"arc_fit: version must be 'auto', 'floats' or 'array', got {version!r}")
    if n < 3:
        return None
    if version == "floats" or (version == "auto" and n <= SMALL_ARC):
        got = arc_fit_floats(pts, tol, mx, arrays)
        if got is not NO_CHORD:
            return got
    a = pts[0]
    got = chord_offsets(pts)
    if got is None:
        return None
    P, (c0, c1, c2), L, S, size = got
    if L > 1e-9 * size:
        e1 = (c0 / L, c1 / L, c2 / L)
        m, nrm = chord_plane_of_scatter(S, e1)
        normal = np.array(nrm)
        # coordinates along the chord (x), across it in the plane (y) and out of it (h)
        x, y, h = np.array([e1, m, nrm]).dot(P.T)
        syy = float(y.dot(y))
        if not syy > 1e-18 * size * size * n and not spread(syy, P, n):
            return None
        # Circle through (0, 0) and (L, 0): centre (L/2, k); algebraic residual is linear in k.
        w = x - L
        w *= x
        w += y * y
        k = float(y.dot(w)) / (2.0 * syy)
        cx, cy = 0.5 * L, k
    else:
        c0 = P.mean(axis=0)
        w, vec = np.linalg.eigh((P - c0).T @ (P - c0))
        e1, m = vec[:, 2], vec[:, 1]
        normal = cross(e1, m)
        x, y, h = P @ e1, P @ m, P @ normal
        # Circle through the origin: x^2 + y^2 + D x + E y = 0, least squares in (D, E).
        A = np.stack([x, y], axis=1)
        try:
            sol = np.linalg.solve(A.T @ A, -A.T @ (x * x + y * y))
        except np.linalg.LinAlgError:
            return None
        cx, cy = -0.5 * float(sol[0]), -0.5 * float(sol[1])
        e1, m = tuple(e1.tolist()), tuple(m.tolist())
    radius = math.hypot(cx, cy)
    if not (math.isfinite(radius) and radius > 0):
        return None
    dx, dy = x - cx, y - cy
    t = np.hypot(dx, dy)
    t -= radius
    t *= t
    r2 = h * h
    r2 += t
    if mx < np.inf and float(MAX(r2)) > mx * mx:
        return None
    if tol < np.inf and float(SUM(r2)) > tol * tol * n:
        return None
    # unwrapped polar angle of every vertex relative to the first one (th[0] = 0)
    ang = np.arctan2(dy, dx)
    th = ang[1:] - ang[:-1]
    th += np.pi
    np.remainder(th, 2.0 * np.pi, out=th)
    th -= np.pi
    th = np.add.accumulate(th)  # (np.cumsum without its wrappers)
    end = float(th[-1])
    res = np.sqrt(r2)
    a0, a1, a2 = a.tolist()
    cc = (a0 + cx * e1[0] + cy * m[0], a1 + cx * e1[1] + cy * m[1], a2 + cx * e1[2] + cy * m[2])
    center = np.array(cc)
    x_axis = np.array([(a0 - cc[0]) / radius, (a1 - cc[1]) / radius, (a2 - cc[2]) / radius])
    if L <= 1e-9 * size:
        if abs(abs(end) - 2 * np.pi) > 0.5 * np.pi:
            return None  # the loop does not go once around its centre
        if end < 0:
            normal = -normal
        return Fit("circle", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                              "angles": [0.0, 2 * np.pi]}, res)
    if not (0 < abs(end) < 2 * np.pi - 1e-6):
        return None
    # vertices must progress along the arc, not double back past its ends
    lo, hi = min(0.0, float(np.minimum.reduce(th))), max(0.0, float(MAX(th)))
    smin, smax = (lo, hi) if end > 0 else (-hi, -lo)
    if smin < -0.25 * abs(end) or smax > 1.25 * abs(end):
        return None
    return Fit("arc", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                       "angles": [0.0, end]}, res)


# Below this many vertices the arc fit runs on Python floats (measured crossover ~30-32,
# counting its stop at the first vertex beyond mx).
SMALL_ARC = 30


NO_CHORD = object()  # the range returns to its start: the loop case, left to the array code


def arc_fit_floats(pts: np.ndarray, tol: float, mx: float, arrays: bool = True):
    """:func:`arc_fit` of a short range in Python floats (the same formulas, vertex by
    vertex; stops at the first vertex farther than ``mx``). Returns ``NO_CHORD`` for a range
    back to its start, which the array code handles; with ``arrays=False`` the 3-vectors of
    the parameters are float tuples."""
    n = len(pts)
    got = chord_offsets(pts)
    if got is None:
        return None
    P, (c0, c1, c2), L, S, size = got
    if not L > 1e-9 * size:
        return NO_CHORD
    e1 = (c0 / L, c1 / L, c2 / L)
    m, normal = chord_plane_of_scatter(S, e1)
    # along the chord (X), across it in the plane (Y), out of the plane (H)
    X, Y, H = np.array((e1, m, normal)).dot(P.T).tolist()
    syy = num = 0.0
    for x, y in zip(X, Y):
        syy += y * y
        num += y * (x * x - L * x + y * y)
    if not syy > 1e-18 * size * size * n and not spread(syy, P, n):
        return None
    cx, cy = 0.5 * L, num / (2.0 * syy)
    radius = math.hypot(cx, cy)
    if not (math.isfinite(radius) and radius > 0):
        return None
    # The first vertex, the chord's start, is at (0, 0, 0): residual 0.0 exactly (its
    # distance from the centre is the radius's hypot) and angle step 0.0.
    mx2, total = mx * mx, 0.0
    r2s = [0.0]
    th = lo = hi = 0.0
    pi, tau, atan2, hypot = math.pi, 2.0 * math.pi, math.atan2, math.hypot
    prev = atan2(Y[0] - cy, X[0] - cx)
    for x, y, h in zip(X[1:], Y[1:], H[1:]):
        dx, dy = x - cx, y - cy
        t = hypot(dx, dy) - radius
        r2 = h * h + t * t
        if r2 > mx2:
            return None
        total += r2
        r2s.append(r2)
        ang = atan2(dy, dx)
        th += (ang - prev + pi) % tau - pi
        if th < lo:  # (lo <= 0 <= hi: at most one of them moves)
            lo = th
        elif th > hi:
            hi = th
        prev = ang
    if total > tol * tol * n:
        return None
    end = th
    if not (0 < abs(end) < 2 * np.pi - 1e-6):
        return None
    smin, smax = (lo, hi) if end > 0 else (-hi, -lo)
    if smin < -0.25 * abs(end) or smax > 1.25 * abs(end):
        return None
    ax, ay, az = pts[0].tolist()
    center = (ax + cx * e1[0] + cy * m[0], ay + cx * e1[1] + cy * m[1], az + cx * e1[2] + cy * m[2])
    x_axis = ((ax - center[0]) / radius, (ay - center[1]) / radius, (az - center[2]) / radius)
    if arrays:
        center, normal, x_axis = np.array(center), np.array(normal), np.array(x_axis)
    return Fit("arc", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                       "angles": [0.0, end]}, np.sqrt(np.array(r2s)))


def with_arrays(fit: Fit) -> Fit:
    """An arc or circle fit with its ``center``, ``normal`` and ``x_axis`` as arrays (they
    may be float tuples in a ``arc_fit(..., arrays=False)`` result); other fits as they are."""
    p = fit.params
    if fit.kind not in ("arc", "circle") or type(p["center"]) is np.ndarray:
        return fit
    return fit._replace(params=dict(p, center=np.array(p["center"]), normal=np.array(p["normal"]),
                                    x_axis=np.array(p["x_axis"])))


def flat_arc(params: dict, mx: float, turn: float) -> Optional[bool]:
    """The flat-arc rule: for an arc turning by at most ``turn`` radians, does it bow from its
    chord by at most ``mx`` (True: a line) or more (False: no primitive)? None for arcs that
    turn more (a real arc)."""
    angle = abs(float(params["angles"][1] - params["angles"][0]))
    if angle > turn:
        return None
    return float(params["radius"]) * (1.0 - math.cos(angle / 2.0)) <= mx
