"""The line, arc and circle fits behind the segmentation (:mod:`nervecore.fitting.segmentation`).

A fit is ``(kind, params, residuals)`` with ``params`` as :class:`nervecore.curves.Curve`
wants them: a line is the chord of a range, an arc the least-squares circle through both
ends (plane through the chord, algebraic fit with the ends as constraints), a loop's circle
the PCA plane + algebraic (Kasa) 2D circle of the paper, and an arc piece's centre the same
free circle. Tolerances: RMS distance below ``tol`` and every vertex within ``mx``.

The segmentation runs these thousands of times per part on a few to a few dozen vertices,
where NumPy's fixed cost per call (about a microsecond, tens of calls per fit) dominates. So
short ranges (below measured crossovers of ~22-35 vertices) take a Python-float path with the
same formulas, stopping at the first vertex beyond ``mx``; 3x3 eigenproblems and solves are in
closed form; longer ranges use a few array calls each. Property tests compare both paths.
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple

import numpy as np

__all__: List[str] = []  # internal: used by nervecore.fitting.segmentation and nervecore.fitting.extraction

# A fit is (kind, params, residuals); params as Curve wants them. Curves are built only for
# accepted pieces, because building one validates its parameters (slow in the inner loops).
_Fit = Tuple[str, dict, np.ndarray]


# ---------------------------------------------------------------------- residual helpers
def _ok(d: np.ndarray, tol: float, mx: float) -> bool:
    """RMS of the residuals <= tol and every residual <= mx."""
    if len(d) == 0:
        return True
    return float(d.max()) <= mx and float(d @ d) <= tol * tol * len(d)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _line_fit(pts: np.ndarray) -> _Fit:
    a, b = pts[0], pts[-1]
    d = b - a
    L2 = float(d @ d)
    P = pts - a
    s = np.minimum(np.maximum(P @ d / L2, 0.0), 1.0) if L2 > 0 else np.zeros(len(pts))
    r = P - s[:, None] * d
    return "line", {"start": a, "end": b}, np.sqrt(np.einsum("ij,ij->i", r, r))


_MAX, _SUM = np.maximum.reduce, np.add.reduce  # the ufunc reductions, without ndarray's wrappers


# Below this many vertices the line test runs on Python floats: NumPy's fixed cost per call
# (~1 us, ten calls) outweighs the per-vertex loop (measured crossover ~35 vertices; most
# tests in the segmentation are on 4-16 vertices).
_SMALL_LINE = 28


def _line_ok(pts: np.ndarray, tol: float, mx: float) -> bool:
    """The line test alone: every vertex within ``mx`` of the chord segment pts[0] -> pts[-1]
    and their RMS distance within ``tol`` (``_line_fit`` + ``_ok`` without the residuals;
    the segmentation runs it thousands of times per part)."""
    n = len(pts)
    if n <= _SMALL_LINE:
        return _line_ok_floats(pts.tolist(), tol, mx)
    if not _line_ok_floats(pts[list(_line_samples(0, n))].tolist(), np.inf, mx):
        return False
    return _line_ok_array(pts, tol, mx)


def _line_samples(a: int, n: int) -> Tuple[int, int, int, int, int]:
    """Where :func:`_line_ok` looks first on a long range of ``n`` vertices from ``a``.

    Most long ranges tested fail (probes past a line's end), nearly always with a vertex far
    off the chord near the quarter points: those three (with the chord's ends), in floats,
    settle most of them for a fraction of the array code's cost (one vertex beyond mx fails
    the test)."""
    return a, a + n // 4, a + n // 2, a + (3 * n) // 4, a + n - 1


def _line_ok_array(pts: np.ndarray, tol: float, mx: float) -> bool:
    """:func:`_line_ok` in array code, on all vertices."""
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
    r2 = P.dot(_ONES3)
    return bool(_MAX(r2) <= mx * mx and _SUM(r2) <= tol * tol * n)


_ONES3 = np.ones(3)
_ONES3.flags.writeable = False  # a constant: r2 = (P * P) @ 1 sums each row


def _line_ok_floats(p: List[List[float]], tol: float, mx: float) -> bool:
    """:func:`_line_ok` on a short list of points, in Python floats (stops at the first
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


def _chord_plane(P: np.ndarray, e1: Vec3) -> Tuple[Vec3, Vec3]:
    """The plane through the chord (unit ``e1``) best fitting the vertex offsets ``P`` (from
    the chord's start): its in-plane direction ``m`` across the chord and its ``normal``
    (e1 x m), Python floats. ``m`` is the dominant direction of the offsets across the chord
    (a 2x2 eigenproblem in closed form), whose gram matrix comes from the 3x3 scatter matrix
    of the offsets (one array product, no per-vertex work)."""
    return _chord_plane_of_scatter(_scatter(P), e1)


def _scatter(P: np.ndarray) -> Tuple[float, float, float, float, float, float]:
    """The entries (s00, s01, s02, s11, s12, s22) of the 3x3 scatter matrix P^T P."""
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = P.T.dot(P).tolist()
    return s00, s01, s02, s11, s12, s22


def _chord_plane_of_scatter(S: Tuple[float, float, float, float, float, float], e1: Vec3
                            ) -> Tuple[Vec3, Vec3]:
    """:func:`_chord_plane` from the offsets' scatter matrix entries ``S`` (:func:`_scatter`)."""
    s00, s01, s02, s11, s12, s22 = S
    u2, u3 = _perp_basis_floats(e1)
    w2 = (s00 * u2[0] + s01 * u2[1] + s02 * u2[2], s01 * u2[0] + s11 * u2[1] + s12 * u2[2],
          s02 * u2[0] + s12 * u2[1] + s22 * u2[2])
    w3 = (s00 * u3[0] + s01 * u3[1] + s02 * u3[2], s01 * u3[0] + s11 * u3[1] + s12 * u3[2],
          s02 * u3[0] + s12 * u3[1] + s22 * u3[2])
    g22, g23, g33 = _dot3(u2, w2), _dot3(u3, w2), _dot3(u3, w3)  # of (y2, y3) = P (u2, u3)
    phi = 0.5 * math.atan2(2.0 * g23, g22 - g33)
    cp, sp = math.cos(phi), math.sin(phi)
    m = (cp * u2[0] + sp * u3[0], cp * u2[1] + sp * u3[1], cp * u2[2] + sp * u3[2])
    return m, _cross_floats(e1, m)  # (the normal = cp u3 - sp u2: out of the plane)


def _size_bound(S: Tuple[float, float, float, float, float, float]) -> float:
    """An upper bound of the largest |coordinate| of the offsets whose scatter is ``S``
    (every x_k^2 <= sum_k x_k^2 = s00; the margin covers the sum's rounding for any range
    this module fits), or 0.0 where the squares may have lost precision (under- or
    overflow): the caller then takes the exact maximum."""
    big = max(S[0], S[3], S[5])
    if not 1e-280 < big < 1e280:
        return 0.0
    return math.sqrt(big) * (1.0 + 1e-9)


def _arc_fit(pts: np.ndarray, tol: float = np.inf, mx: float = np.inf, arrays: bool = True) -> Optional[_Fit]:
    """Arc (or, for a loop back to its start, circle) through pts[0] and pts[-1]; see fit_arc.
    Returns None early when the residuals miss ``tol`` / ``mx`` (saves the angle checks).

    The hot path of the segmentation: scalars are Python floats (``math``), and the per-vertex
    work is a handful of NumPy calls (one projection, one rotation, the residuals, the angles).
    ``arrays=False``: a short range's ``center``, ``normal`` and ``x_axis`` may come as float
    tuples (the segmentation tests many ranges and keeps few; :func:`_with_arrays`).
    """
    n = len(pts)
    if n < 3:
        return None
    if n <= _SMALL_ARC:
        got = _arc_fit_floats(pts, tol, mx, arrays)
        if got is not _NO_CHORD:
            return got
    a = pts[0]
    got = _chord_offsets(pts)
    if got is None:
        return None
    P, (c0, c1, c2), L, S, size = got
    if L > 1e-9 * size:
        e1 = (c0 / L, c1 / L, c2 / L)
        m, nrm = _chord_plane_of_scatter(S, e1)
        normal = np.array(nrm)
        # coordinates along the chord (x), across it in the plane (y) and out of it (h)
        x, y, h = np.array([e1, m, nrm]).dot(P.T)
        syy = float(y.dot(y))
        if not syy > 1e-18 * size * size * n and not _spread(syy, P, n):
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
        normal = _cross(e1, m)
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
    if mx < np.inf and float(_MAX(r2)) > mx * mx:
        return None
    if tol < np.inf and float(_SUM(r2)) > tol * tol * n:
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
        return "circle", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                          "angles": [0.0, 2 * np.pi]}, res
    if not (0 < abs(end) < 2 * np.pi - 1e-6):
        return None
    # vertices must progress along the arc, not double back past its ends
    lo, hi = min(0.0, float(np.minimum.reduce(th))), max(0.0, float(_MAX(th)))
    smin, smax = (lo, hi) if end > 0 else (-hi, -lo)
    if smin < -0.25 * abs(end) or smax > 1.25 * abs(end):
        return None
    return "arc", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                   "angles": [0.0, end]}, res


# Below this many vertices the arc fit runs on Python floats (measured crossover ~30-32,
# counting its stop at the first vertex beyond mx).
_SMALL_ARC = 30
_NO_CHORD = object()  # the range returns to its start: the loop case, left to the array code


def _arc_fit_floats(pts: np.ndarray, tol: float, mx: float, arrays: bool = True):
    """:func:`_arc_fit` of a short range in Python floats (the same formulas, vertex by
    vertex; stops at the first vertex farther than ``mx``). Returns ``_NO_CHORD`` for a range
    back to its start, which the array code handles; with ``arrays=False`` the 3-vectors of
    the parameters are float tuples."""
    n = len(pts)
    got = _chord_offsets(pts)
    if got is None:
        return None
    P, (c0, c1, c2), L, S, size = got
    if not L > 1e-9 * size:
        return _NO_CHORD
    e1 = (c0 / L, c1 / L, c2 / L)
    m, normal = _chord_plane_of_scatter(S, e1)
    # along the chord (X), across it in the plane (Y), out of the plane (H)
    X, Y, H = np.array((e1, m, normal)).dot(P.T).tolist()
    syy = num = 0.0
    for x, y in zip(X, Y):
        syy += y * y
        num += y * (x * x - L * x + y * y)
    if not syy > 1e-18 * size * size * n and not _spread(syy, P, n):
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
    return "arc", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                   "angles": [0.0, end]}, np.sqrt(np.array(r2s))


def _with_arrays(fit: _Fit) -> _Fit:
    """An arc or circle fit with its ``center``, ``normal`` and ``x_axis`` as arrays (they
    may be float tuples in a ``_arc_fit(..., arrays=False)`` result); other fits as they are."""
    kind, p, res = fit
    if kind not in ("arc", "circle") or type(p["center"]) is np.ndarray:
        return fit
    return kind, dict(p, center=np.array(p["center"]), normal=np.array(p["normal"]),
                      x_axis=np.array(p["x_axis"])), res


def flat_arc(params: dict, mx: float, turn: float) -> Optional[bool]:
    """The flat-arc rule: for an arc turning by at most ``turn`` radians, does it bow from its
    chord by at most ``mx`` (True: a line) or more (False: no primitive)? None for arcs that
    turn more (a real arc)."""
    angle = abs(float(params["angles"][1] - params["angles"][0]))
    if angle > turn:
        return None
    return float(params["radius"]) * (1.0 - math.cos(angle / 2.0)) <= mx


def _chord_offsets(pts: np.ndarray):
    """What both arc fits start from: the offsets ``P`` from the first vertex, the chord
    (P's last row, as floats), its length, the offsets' scatter (:func:`_scatter`) and their
    size for the degeneracy tests - a bound of the largest |coordinate|, the exact maximum
    only where the bound does not settle whether there is a chord. None when all the
    vertices coincide."""
    P = pts - pts[0]
    c = tuple(P[-1].tolist())
    L = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    S = _scatter(P)
    size = _size_bound(S)
    if not L > 1e-9 * size:
        size = _exact_size(P)
        if not size > 0:
            return None
    return P, c, L, S, size


def _exact_size(P: np.ndarray) -> float:
    """The largest |coordinate| of the offsets ``P``."""
    return float(_MAX(np.abs(P), axis=None))


def _spread(syy: float, P: np.ndarray, n: int) -> bool:
    """The arc fits' test that the offsets spread across the chord, ``syy`` against the
    exact size of the range (where its bound did not settle it)."""
    size = _exact_size(P)
    return syy > 1e-18 * size * size * n


def _cross_floats(a, b) -> Tuple[float, float, float]:
    """Cross product of two 3-vectors given as Python floats."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _perp_basis_floats(d) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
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
    return e2, _cross_floats(d, e2)


def _pca_frame(Q: np.ndarray) -> np.ndarray:
    """Columns (u, v, n) of an orthonormal frame of centred points Q (k, 3): n is the
    direction of least spread (the PCA plane's normal), u and v span the plane.

    Closed form for the symmetric 3x3 scatter matrix (trigonometric eigenvalues, the normal
    from cross products of the rows of C - lambda_min I) in Python floats: several times
    cheaper than ``np.linalg.eigh`` on one small matrix. Falls back to ``eigh`` when the
    spread has no clear least direction (isotropic, or a line of points)."""
    (c00, c01, c02), (_, c11, c12), (_, _, c22) = (Q.T @ Q).tolist()
    frame = _frame_of_scatter(c00, c01, c02, c11, c12, c22)
    if frame is not None:
        u, v, n = frame
        return np.array([[u[0], v[0], n[0]], [u[1], v[1], n[1]], [u[2], v[2], n[2]]])
    w, vec = np.linalg.eigh(Q.T @ Q)
    return np.stack([vec[:, 2], vec[:, 1], _cross(vec[:, 2], vec[:, 1])], axis=1)


def _frame_of_scatter(c00: float, c01: float, c02: float, c11: float, c12: float, c22: float):
    """(u, v, n) float triples of :func:`_pca_frame` from the scatter matrix's entries, or
    None when the least direction is not well defined."""
    q = (c00 + c11 + c22) / 3.0
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    p2 = (c00 - q) ** 2 + (c11 - q) ** 2 + (c22 - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    if p > 0:
        b00, b11, b22, b01, b02, b12 = (c00 - q) / p, (c11 - q) / p, (c22 - q) / p, c01 / p, c02 / p, c12 / p
        r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
        phi = math.acos(min(1.0, max(-1.0, r))) / 3.0
        lam = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)  # the smallest eigenvalue
        r0, r1, r2 = (c00 - lam, c01, c02), (c01, c11 - lam, c12), (c02, c12, c22 - lam)
        best, bn = None, 0.0
        for x, y in ((r0, r1), (r0, r2), (r1, r2)):
            c = _cross_floats(x, y)
            cn = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
            if cn > bn:
                best, bn = c, cn
        # the null vector is well defined when the two larger eigenvalues stand clear of it
        if best is not None and bn > 1e-20 * (c00 + c11 + c22) ** 4:
            s = math.sqrt(bn)
            n = (best[0] / s, best[1] / s, best[2] / s)
            u, v = _perp_basis_floats(n)
            return u, v, n
    return None


def _kasa_moments(sxx: float, sxy: float, syy: float, sxz: float, syz: float, sz: float, n: float
                  ) -> Optional[Tuple[float, float, float]]:
    """Cramer-rule solution of the Kasa normal equations of centred points (sx = sy = 0):
    the centre (cx, cy) and squared radius, or None when singular."""
    # A [D, E, F] = -[sxz, syz, sz] with A = [[sxx, sxy, 0], [sxy, syy, 0], [0, 0, n]]
    det = sxx * syy - sxy * sxy
    if not (math.isfinite(det) and det != 0.0 and n > 0):
        return None
    D = -(sxz * syy - sxy * syz) / det
    E = -(sxx * syz - sxy * sxz) / det
    F = -sz / n
    cx, cy = -0.5 * D, -0.5 * E
    return cx, cy, cx * cx + cy * cy - F


def _kasa(x: np.ndarray, y: np.ndarray) -> Optional[Tuple[float, float, float]]:
    """Algebraic (Kasa) circle x^2 + y^2 + D x + E y + F = 0 through 2D points: its centre
    (cx, cy) and squared radius, or None when the normal equations are singular. The points
    are centred first (well-conditioned, decoupled normal equations) and the 3x3 system is
    solved in Python floats (``np.linalg.solve`` costs more than the rest of the fit)."""
    n = len(x)
    xm, ym = float(_SUM(x)) / n, float(_SUM(y)) / n
    M = np.array([x - xm, y - ym])
    z = M[0] * M[0]
    z += M[1] * M[1]
    (sxx, sxy), (_, syy) = M.dot(M.T).tolist()
    sxz, syz = M.dot(z).tolist()
    got = _kasa_moments(sxx, sxy, syy, sxz, syz, float(_SUM(z)), float(n))
    return None if got is None else (got[0] + xm, got[1] + ym, got[2])


# Loops up to _SMALL_LOOP vertices and arc middles up to _SMALL_CIRCLE vertices get their
# PCA plane and Kasa circle in Python floats (measured crossovers with the array code: ~38
# and ~27 vertices; small holes are ~13-vertex loops at 64^3, most loops 20-60).
_SMALL_LOOP = 32
_SMALL_CIRCLE = 24
_FALLBACK = object()


# Up to this many points the PCA plane of _plane_circle_floats is found vertex by vertex;
# beyond, one array call each for the centring, scatter matrix and projection is cheaper.
_TINY_PLANE = 12


def _plane_circle_floats(pts: np.ndarray):
    """PCA plane and Kasa circle of a few points (k, 3): (centroid, (u, v, n) frame,
    [(x, y, h)] plane coordinates, cx, cy, r2) as Python floats; None when the circle is
    singular, ``_FALLBACK`` when the plane is not well defined (the array code decides).
    The Kasa moments (third powers) are summed vertex by vertex."""
    k = len(pts)
    if k <= _TINY_PLANE:
        p = pts.tolist()
        c0 = (sum(q[0] for q in p) / k, sum(q[1] for q in p) / k, sum(q[2] for q in p) / k)
        mx_, my_, mz_ = c0
        Q = [(x - mx_, y - my_, z - mz_) for x, y, z in p]
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0
        for x, y, z in Q:
            c00 += x * x
            c01 += x * y
            c02 += x * z
            c11 += y * y
            c12 += y * z
            c22 += z * z
        frame = _frame_of_scatter(c00, c01, c02, c11, c12, c22)
        if frame is None:
            return _FALLBACK
        u, v, nn = frame
        X = [(x * u[0] + y * u[1] + z * u[2], x * v[0] + y * v[1] + z * v[2], x * nn[0] + y * nn[1] + z * nn[2])
             for x, y, z in Q]
    else:
        c = _SUM(pts, axis=0) / k
        Qa = pts - c
        frame = _frame_of_scatter(*_scatter(Qa))
        if frame is None:
            return _FALLBACK
        c0 = tuple(c.tolist())
        X = list(zip(*np.array(frame).dot(Qa.T).tolist()))
    xm = sum(q[0] for q in X) / k
    ym = sum(q[1] for q in X) / k
    sxx = sxy = syy = sxz = syz = sz = 0.0
    for x, y, _ in X:
        x, y = x - xm, y - ym
        zz = x * x + y * y
        sxx += x * x
        sxy += x * y
        syy += y * y
        sxz += x * zz
        syz += y * zz
        sz += zz
    got = _kasa_moments(sxx, sxy, syy, sxz, syz, sz, float(k))
    if got is None:
        return None
    return c0, frame, X, got[0] + xm, got[1] + ym, got[2]


def _circle_fit_floats(pts: np.ndarray, q: np.ndarray):
    """:func:`_circle_fit` of a short loop in Python floats (``q``: the loop without its
    repeated last point); ``_FALLBACK`` when the array code should decide."""
    got = _plane_circle_floats(q)
    if got is None or got is _FALLBACK:
        return got
    c0, (u, v, nn), X, cx, cy, r2 = got
    if not (math.isfinite(r2) and r2 > 0):
        return None
    radius = math.sqrt(r2)
    res = []
    turn = 0.0
    prev = None
    for x, y, h in X:
        dx, dy = x - cx, y - cy
        t = math.hypot(dx, dy) - radius
        res.append(math.sqrt(h * h + t * t))
        ang = math.atan2(dy, dx)
        if prev is not None:
            turn += (ang - prev + math.pi) % (2.0 * math.pi) - math.pi
        prev = ang
    if abs(turn) < math.pi:
        return None  # the loop does not wind around its centre
    center = tuple(c0[i] + cx * u[i] + cy * v[i] for i in range(3))
    q0 = q[0].tolist()
    w = (q0[0] - center[0], q0[1] - center[1], q0[2] - center[2])
    d = w[0] * nn[0] + w[1] * nn[1] + w[2] * nn[2]
    w = (w[0] - d * nn[0], w[1] - d * nn[1], w[2] - d * nn[2])
    nx = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if not nx > 0:
        return None
    normal = np.array(nn) if turn >= 0 else -np.array(nn)
    if len(q) < len(pts):
        res.append(res[0])
    return "circle", {"center": np.array(center), "normal": normal, "radius": radius,
                      "x_axis": np.array(w) / nx, "angles": [0.0, 2 * np.pi]}, np.array(res)


def _circle_fit(pts: np.ndarray) -> Optional[_Fit]:
    """Free circle through a closed loop (last point = first); see fit_circle."""
    q = pts[:-1] if len(pts) > 1 and np.array_equal(pts[0], pts[-1]) else pts
    if len(q) < 3:
        return None
    if len(q) <= _SMALL_LOOP:
        got = _circle_fit_floats(pts, q)
        if got is not _FALLBACK:
            return got
    c0 = _SUM(q, axis=0) / len(q)  # (q.mean(axis=0) without its wrappers)
    Q = q - c0
    frame = _pca_frame(Q)
    e1, e2, normal = frame[:, 0], frame[:, 1], frame[:, 2]
    X = Q @ frame
    x, y, h = X[:, 0], X[:, 1], X[:, 2]
    got = _kasa(x, y)
    if got is None:
        return None
    cx, cy, r2 = got
    if not (math.isfinite(r2) and r2 > 0):
        return None
    radius = math.sqrt(r2)
    dx, dy = x - cx, y - cy
    t = np.hypot(dx, dy) - radius
    res = np.sqrt(h * h + t * t)
    ang = np.arctan2(dy, dx)
    turn = float(_SUM((ang[1:] - ang[:-1] + np.pi) % (2.0 * np.pi) - np.pi))
    if abs(turn) < np.pi:
        return None  # the loop does not wind around its centre
    center = c0 + cx * e1 + cy * e2
    x_axis = q[0] - center
    x_axis = x_axis - (x_axis @ normal) * normal
    nx = math.sqrt(float(x_axis @ x_axis))
    if not nx > 0:
        return None
    if turn < 0:
        normal = -normal
    return "circle", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis / nx,
                      "angles": [0.0, 2 * np.pi]}, np.concatenate([res, res[:1]]) if len(q) < len(pts) else res


def _centre_2d_fit(pts: np.ndarray) -> Optional[np.ndarray]:
    """Centre of the free least-squares circle (PCA plane, Kasa fit) of an arc's points."""
    if len(pts) < 3:
        return None
    if len(pts) <= _SMALL_CIRCLE:
        got = _plane_circle_floats(pts)
        if got is None:
            return None
        if got is not _FALLBACK:
            c0, (u, v, _), _, cx, cy, _ = got
            if not (math.isfinite(cx) and math.isfinite(cy)):
                return None
            return np.array([c0[i] + cx * u[i] + cy * v[i] for i in range(3)])
    c0 = _SUM(pts, axis=0) / len(pts)  # (pts.mean(axis=0) without its wrappers)
    Q = pts - c0
    frame = _pca_frame(Q)
    X = Q @ frame[:, :2]
    got = _kasa(X[:, 0], X[:, 1])
    if got is None or not (math.isfinite(got[0]) and math.isfinite(got[1])):
        return None
    return c0 + got[0] * frame[:, 0] + got[1] * frame[:, 1]


Vec3 = Tuple[float, float, float]


def _floats3(x) -> List[float]:
    """A 3-vector parameter as Python floats (``np.asarray(x, float64).tolist()``, without
    the conversion call for the fits' own float64 arrays)."""
    if type(x) is np.ndarray and x.dtype == _F64:
        return x.tolist()
    return np.asarray(x, dtype=np.float64).tolist()


_F64 = np.dtype(np.float64)


def _dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
