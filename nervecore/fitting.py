"""Fitting primitives to PWL paths, and splitting paths where the CAD primitive changes.

Every fit holds the path's end points exactly (junctions are shared by the curves that meet
there): a line is the chord, an arc is the least-squares circle through both ends (plane
through the chord, algebraic fit with the ends as constraints), a B-spline is a least-squares
``make_lsq_spline`` fit with its end control points pinned. Closed loops of degree-2 vertices
first try a free 3D circle (PCA plane + algebraic 2D circle, as the paper).

Tolerances are in units of the cube edge ``l``: a fit is accepted when the RMS distance of the
path's vertices to it is below ``fit_tol * l`` and the largest below ``fit_max * l``.
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse import csr_matrix, identity
from scipy.sparse.linalg import spsolve

from .curves import Curve
from .chain_fits import ChainFits

__all__ = [
    "FIT_DEFAULTS",
    "fit_line",
    "fit_arc",
    "fit_circle",
    "fit_bspline",
    "corner_indices",
    "fit_path",
]

#: Defaults of the fitting options (distances in units of l, angles in degrees).
FIT_DEFAULTS = {
    # A cube point of an exact grid lies on its curve; learned or jittered points scatter by a
    # fraction of a cube (the benchmark jitters by 0.15 l, ~0.12 l across the curve). A quarter
    # cube RMS accepts twice that scatter; a fit missing any vertex by 3/4 of a cube is wrong.
    "fit_tol": 0.25,
    "fit_max": 0.75,
    # Sharp corner: the curve turns by more than this between chords 2 l long either side
    # (the same 45 degrees the paper's reconnection test sqrt(2) allows on average). 2 l chords
    # average out point noise; a circle must be smaller than ~2.5 l radius to turn that much.
    "corner_angle": 45.0,
    "corner_window": 2.0,
    # A primitive piece of a tangent-continuous chain needs this many vertices (shorter ones
    # mean the chain is freeform and becomes one B-spline).
    "min_piece": 4,
    # Joints between the line / arc pieces of a corner-free chain must be tangent-continuous
    # (fillets, slots) within this angle, half the corner angle (the end tangent of a short
    # arc fitted to jittered points is off by ~10 degrees); a chain whose pieces meet at kinks
    # is a freeform curve cut into primitives by the greedy fit, and becomes one B-spline.
    "smooth_angle": 22.5,
    # An arc turning by less than this and bowing from its chord by less than fit_max is a
    # line: learned grids bend long straight edges by ~half a cube, i.e. turns of a few
    # degrees (4 degrees over 28 cubes); real fillets and arcs turn far more.
    "flat_turn": 20.0,
    "degree": 2,  # B-spline degree (the paper's "order 3")
    # False: one curve per path (line / circle / arc / B-spline), no primitive splitting -
    # the plain path search of the paper, kept as a baseline.
    "split": True,
}


# ---------------------------------------------------------------------- residual helpers
def _ok(d: np.ndarray, tol: float, mx: float) -> bool:
    """RMS of the residuals <= tol and every residual <= mx."""
    if len(d) == 0:
        return True
    return float(d.max()) <= mx and float(d @ d) <= tol * tol * len(d)


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x)
    return x / n if n > 0 else x


_AXES = np.eye(3)


def _perp_basis(d: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to unit ``d`` and to each other."""
    e2 = _cross(d, _AXES[int(np.argmin(np.abs(d)))])
    e2 = e2 / np.sqrt(e2 @ e2)
    return e2, _cross(d, e2)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _angles(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Unwrapped polar angles of (dx, dy) relative to the first one."""
    ang = np.arctan2(dy, dx)
    d = np.diff(ang)
    d = (d + np.pi) % (2.0 * np.pi) - np.pi
    return np.concatenate([[0.0], np.cumsum(d)])


# A fit is (kind, params, residuals); params as Curve wants them. Curves are built only for
# accepted pieces, because building one validates its parameters (slow in the inner loops).
_Fit = Tuple[str, dict, np.ndarray]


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
    if len(pts) <= _SMALL_LINE:
        return _line_ok_floats(pts.tolist(), tol, mx)
    a = pts[0]
    d = pts[-1] - a
    P = pts - a
    L2 = d.dot(d)
    if L2 > 0:
        s = P.dot(d)
        s *= 1.0 / L2
        np.maximum(s, 0.0, out=s)
        np.minimum(s, 1.0, out=s)
        P = P - np.multiply.outer(s, d)
    r2 = np.einsum("ij,ij->i", P, P)
    return bool(_MAX(r2) <= mx * mx and _SUM(r2) <= tol * tol * len(pts))


def _line_ok_floats(p: List[List[float]], tol: float, mx: float) -> bool:
    """:func:`_line_ok` on a short list of points, in Python floats (stops at the first
    vertex farther than ``mx``)."""
    ax, ay, az = p[0]
    bx, by, bz = p[-1]
    dx, dy, dz = bx - ax, by - ay, bz - az
    L2 = dx * dx + dy * dy + dz * dz
    inv = 1.0 / L2 if L2 > 0 else 0.0
    mx2, total = mx * mx, 0.0
    for x, y, z in p:
        px, py, pz = x - ax, y - ay, z - az
        t = (px * dx + py * dy + pz * dz) * inv
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        rx, ry, rz = px - t * dx, py - t * dy, pz - t * dz
        r2 = rx * rx + ry * ry + rz * rz
        if r2 > mx2:
            return False
        total += r2
    return total <= tol * tol * len(p)


def _arc_fit(pts: np.ndarray, tol: float = np.inf, mx: float = np.inf) -> Optional[_Fit]:
    """Arc (or, for a loop back to its start, circle) through pts[0] and pts[-1]; see fit_arc.
    Returns None early when the residuals miss ``tol`` / ``mx`` (saves the angle checks).

    The hot path of the segmentation: scalars are Python floats (``math``), and the per-vertex
    work is a handful of NumPy calls (one projection, one rotation, the residuals, the angles).
    """
    n = len(pts)
    if n < 3:
        return None
    if n <= _SMALL_ARC:
        got = _arc_fit_floats(pts, tol, mx)
        if got is not _NO_CHORD:
            return got
    a = pts[0]
    P = pts - a
    c0, c1, c2 = P[-1].tolist()
    L = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    size = float(_MAX(np.abs(P), axis=None))
    if not size > 0:
        return None
    if L > 1e-9 * size:
        e1 = (c0 / L, c1 / L, c2 / L)
        u2, u3 = _perp_basis_floats(e1)
        # coordinates along the chord (x) and across it (y2, y3)
        X = P.dot(np.array([[e1[0], u2[0], u3[0]], [e1[1], u2[1], u3[1]], [e1[2], u2[2], u3[2]]]))
        x, Y = X[:, 0], X[:, 1:]
        # Plane through the chord best fitting the vertices: the dominant direction of the
        # vertices' offsets across the chord (2x2 eigenproblem in closed form).
        (g22, g23), (_, g33) = Y.T.dot(Y).tolist()
        phi = 0.5 * math.atan2(2.0 * g23, g22 - g33)
        cp, sp = math.cos(phi), math.sin(phi)
        YH = Y.dot(np.array([[cp, -sp], [sp, cp]]))
        y, h = YH[:, 0], YH[:, 1]  # in the plane across the chord, and out of it
        m = (cp * u2[0] + sp * u3[0], cp * u2[1] + sp * u3[1], cp * u2[2] + sp * u3[2])
        normal = np.array(_cross_floats(e1, m))
        syy = float(y.dot(y))
        if not syy > 1e-18 * size * size * n:
            return None
        # Circle through (0, 0) and (L, 0): centre (L/2, k); algebraic residual is linear in k.
        k = float(y.dot(x * x - L * x + y * y)) / (2.0 * syy)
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
    t = np.hypot(dx, dy) - radius
    r2 = h * h + t * t
    if mx < np.inf and float(_MAX(r2)) > mx * mx:
        return None
    if tol < np.inf and float(_SUM(r2)) > tol * tol * n:
        return None
    # unwrapped polar angle of every vertex relative to the first one (th[0] = 0)
    ang = np.arctan2(dy, dx)
    th = np.cumsum((ang[1:] - ang[:-1] + np.pi) % (2.0 * np.pi) - np.pi)
    end = float(th[-1])
    res = np.sqrt(r2)
    a0, a1, a2 = a.tolist()
    center = np.array([a0 + cx * e1[0] + cy * m[0], a1 + cx * e1[1] + cy * m[1], a2 + cx * e1[2] + cy * m[2]])
    x_axis = (a - center) / radius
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


# Below this many vertices the arc fit runs on Python floats (measured crossover ~22).
_SMALL_ARC = 18
_NO_CHORD = object()  # the range returns to its start: the loop case, left to the array code


def _arc_fit_floats(pts: np.ndarray, tol: float, mx: float):
    """:func:`_arc_fit` of a short range in Python floats (the same formulas, vertex by
    vertex; stops at the first vertex farther than ``mx``). Returns ``_NO_CHORD`` for a range
    back to its start, which the array code handles."""
    p = pts.tolist()
    n = len(p)
    ax, ay, az = p[0]
    P = []
    size = 0.0
    for x, y, z in p:
        u, v, w = x - ax, y - ay, z - az
        P.append((u, v, w))
        size = max(size, abs(u), abs(v), abs(w))
    c0, c1, c2 = P[-1]
    L = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if not size > 0:
        return None
    if not L > 1e-9 * size:
        return _NO_CHORD
    e1 = (c0 / L, c1 / L, c2 / L)
    u2, u3 = _perp_basis_floats(e1)
    X = []
    g22 = g23 = g33 = 0.0
    for u, v, w in P:
        y2 = u * u2[0] + v * u2[1] + w * u2[2]
        y3 = u * u3[0] + v * u3[1] + w * u3[2]
        X.append((u * e1[0] + v * e1[1] + w * e1[2], y2, y3))
        g22 += y2 * y2
        g23 += y2 * y3
        g33 += y3 * y3
    phi = 0.5 * math.atan2(2.0 * g23, g22 - g33)
    cp, sp = math.cos(phi), math.sin(phi)
    syy = num = 0.0
    YH = []
    for x, y2, y3 in X:
        y = cp * y2 + sp * y3
        YH.append((x, y, cp * y3 - sp * y2))
        syy += y * y
        num += y * (x * x - L * x + y * y)
    if not syy > 1e-18 * size * size * n:
        return None
    cx, cy = 0.5 * L, num / (2.0 * syy)
    radius = math.hypot(cx, cy)
    if not (math.isfinite(radius) and radius > 0):
        return None
    mx2, total = mx * mx, 0.0
    r2s = []
    th = lo = hi = 0.0
    prev = None
    for x, y, h in YH:
        dx, dy = x - cx, y - cy
        t = math.hypot(dx, dy) - radius
        r2 = h * h + t * t
        if r2 > mx2:
            return None
        total += r2
        r2s.append(r2)
        ang = math.atan2(dy, dx)
        if prev is not None:
            th += (ang - prev + math.pi) % (2.0 * math.pi) - math.pi
            lo, hi = min(lo, th), max(hi, th)
        prev = ang
    if total > tol * tol * n:
        return None
    end = th
    if not (0 < abs(end) < 2 * np.pi - 1e-6):
        return None
    smin, smax = (lo, hi) if end > 0 else (-hi, -lo)
    if smin < -0.25 * abs(end) or smax > 1.25 * abs(end):
        return None
    m = (cp * u2[0] + sp * u3[0], cp * u2[1] + sp * u3[1], cp * u2[2] + sp * u3[2])
    center = np.array([ax + cx * e1[0] + cy * m[0], ay + cx * e1[1] + cy * m[1], az + cx * e1[2] + cy * m[2]])
    x_axis = (pts[0] - center) / radius
    return "arc", {"center": center, "normal": np.array(_cross_floats(e1, m)), "radius": radius,
                   "x_axis": x_axis, "angles": [0.0, end]}, np.sqrt(np.array(r2s))


def _cross_floats(a, b) -> Tuple[float, float, float]:
    """Cross product of two 3-vectors given as Python floats."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _perp_basis_floats(d) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
    """:func:`_perp_basis` on Python floats: two unit vectors orthogonal to unit ``d``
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
    M = np.stack([x - xm, y - ym])
    z = np.einsum("ij,ij->j", M, M)
    (sxx, sxy), (_, syy) = M.dot(M.T).tolist()
    sxz, syz = M.dot(z).tolist()
    got = _kasa_moments(sxx, sxy, syy, sxz, syz, float(_SUM(z)), float(n))
    return None if got is None else (got[0] + xm, got[1] + ym, got[2])


# Loops and arc middles up to this many vertices get their PCA plane and Kasa circle in
# Python floats (small holes are ~13-vertex loops at 64^3).
_SMALL_CIRCLE = 16
_FALLBACK = object()


def _plane_circle_floats(p: List[List[float]]):
    """PCA plane and Kasa circle of a short list of points in Python floats: (centroid,
    (u, v, n) frame, [(x, y, h)] plane coordinates, cx, cy, r2); None when the circle is
    singular, ``_FALLBACK`` when the plane is not well defined (the array code decides)."""
    k = len(p)
    mx_ = sum(q[0] for q in p) / k
    my_ = sum(q[1] for q in p) / k
    mz_ = sum(q[2] for q in p) / k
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
    return (mx_, my_, mz_), frame, X, got[0] + xm, got[1] + ym, got[2]


def _circle_fit_floats(pts: np.ndarray, q: np.ndarray):
    """:func:`_circle_fit` of a short loop in Python floats (``q``: the loop without its
    repeated last point); ``_FALLBACK`` when the array code should decide."""
    got = _plane_circle_floats(q.tolist())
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
    if len(q) <= _SMALL_CIRCLE:
        got = _circle_fit_floats(pts, q)
        if got is not _FALLBACK:
            return got
    c0 = q.mean(axis=0)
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
    turn = float(np.sum((ang[1:] - ang[:-1] + np.pi) % (2.0 * np.pi) - np.pi))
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


def _curve(fit: _Fit) -> Curve:
    return Curve(fit[0], fit[1])


def fit_line(pts: np.ndarray) -> Tuple[Curve, np.ndarray]:
    """The chord pts[0] -> pts[-1] and every vertex's distance to it (as a segment)."""
    f = _line_fit(np.asarray(pts, dtype=np.float64))
    return _curve(f), f[2]


def fit_arc(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Least-squares circle arc from pts[0] to pts[-1] through both exactly.

    The plane contains the chord and best fits the vertices; in it the centre lies on the
    chord's bisector, at the offset k minimising the algebraic residual (closed form). When
    both ends coincide (a loop from a junction back to itself) the plane is the PCA plane and
    the result is a circle through that point. Returns (None, inf) for degenerate input.
    """
    pts = np.asarray(pts, dtype=np.float64)
    return _as_result(_arc_fit(pts), len(pts))


def fit_circle(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Free 3D circle through a closed loop (last point = first): PCA plane, algebraic
    (Kasa) 2D fit, mapped back; it starts at the loop's first vertex."""
    pts = np.asarray(pts, dtype=np.float64)
    return _as_result(_circle_fit(pts), len(pts))


def _as_result(f: Optional[_Fit], n: int) -> Tuple[Optional[Curve], np.ndarray]:
    """(Curve, residuals) of a fit, or (None, inf residuals) when it failed or is degenerate."""
    if f is not None:
        try:
            return _curve(f), f[2]
        except ValueError:
            pass
    return None, np.full(n, np.inf)


def _chord_params(pts: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(pts))


def fit_bspline(pts: np.ndarray, closed: bool = False, degree: int = 2) -> Curve:
    """Least-squares B-spline of ``degree`` with interior knots numbering half the vertices
    (the paper's setting; placed uniformly in vertex order), end points held exactly; a loop without a junction
    (``closed``) gets a periodic spline. Falls back to fewer knots, then to a line, when the
    vertices cannot support the knots (Schoenberg-Whitney)."""
    k = int(degree)
    if closed and len(pts) >= k + 3 and np.array_equal(pts[0], pts[-1]):
        c = _fit_periodic(pts, k)
        if c is not None:
            return c
    u = _chord_params(pts)
    if len(pts) < k + 1 or u[-1] <= 0 or np.any(np.diff(u) <= 0):
        keep = np.concatenate([[True], np.diff(u) > 0]) if len(u) > 1 else np.ones(len(u), bool)
        pts, u = pts[keep], u[keep]
        if len(pts) < k + 1:
            return Curve.line(pts[0], pts[-1]) if len(pts) else Curve.line(np.zeros(3), np.zeros(3))
    n_int = len(pts) // 2
    w = np.ones(len(pts))
    w[0] = w[-1] = 1e6  # pin the ends; the end control points are then set exactly below
    while n_int >= 0:  # n_int halves every failed pass and 0 ends the loop: terminates
        n_int = min(n_int, len(pts) - k - 1)
        # Interior knots uniform in vertex order (parameter quantiles): the paper's uniform
        # knots when vertices are evenly spaced, and never a knot span without vertices
        # (which makes a least-squares spline swing wildly across a bridged gap).
        # (np.quantile's linear rule on the sorted u, without its costly generic machinery)
        inner = np.interp(np.linspace(0, 1, n_int + 2)[1:-1] * (len(u) - 1), np.arange(len(u)), u) if n_int else np.zeros(0)
        t = np.concatenate([np.zeros(k + 1), inner, np.ones(k + 1)])
        try:
            spl = make_lsq_spline(u, pts, t, k, w=w)
            c = np.array(spl.c, dtype=np.float64)
            if np.all(np.isfinite(c)):
                c[0], c[-1] = pts[0], pts[-1]
                return Curve.bspline(k, t, c, closed=bool(np.array_equal(pts[0], pts[-1])))
        except (ValueError, np.linalg.LinAlgError):
            pass
        if n_int == 0:
            break
        n_int //= 2
    return Curve.line(pts[0], pts[-1])


def _fit_periodic(pts: np.ndarray, k: int) -> Optional[Curve]:
    q = pts[:-1]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if not s[-1] > 0:
        return None
    u = s[:-1] / s[-1]
    m = max(k + 1, min(len(q) // 2, len(q) - 1))
    h = 1.0 / m
    t = np.arange(-k, m + k + 1) * h
    try:
        B = BSpline.design_matrix(u, t, k).tocsr()
    except ValueError:
        return None
    # Fold the k wrapped columns onto the first k (periodic control points), then solve the
    # sparse normal equations (a cyclic band; a dense SVD here costs tens of ms).
    fold = np.concatenate([np.arange(m), np.arange(k)])
    P = csr_matrix((np.ones(m + k), (np.arange(m + k), fold)), shape=(m + k, m))
    Bf = (B @ P).tocsc()
    A = (Bf.T @ Bf).tocsc()
    # A whisker of ridge keeps knot spans without vertices (Schoenberg-Whitney) solvable.
    A = (A + identity(m, format="csc") * (1e-9 * A.diagonal().mean())).tocsc()
    try:
        c = np.asarray(spsolve(A, Bf.T @ q))
    except (RuntimeError, ValueError):
        return None
    c = c.reshape(m, 3)
    if not np.all(np.isfinite(c)):
        return None
    return Curve.bspline(k, t, np.concatenate([c, c[:k]]), closed=True)


# ---------------------------------------------------------------------- corners
def _turns(pts: np.ndarray, closed: bool, window: float):
    """Turn angle (degrees) at each vertex between the chords reaching ``window`` (arc
    length) back and ahead. Returns (turn, vertex index, arc-length position, loop period);
    closed paths (last = first) give every vertex of pts[:-1], open ones the interior ones."""
    n = len(pts)
    if closed:
        q = pts[:-1]
        m = len(q)
        ext = np.concatenate([q, q, q])  # three laps so every vertex of the middle one has a window
        idx = np.arange(m, 2 * m)
    else:
        ext = pts
        idx = np.arange(1, n - 1)
    seg = ext[1:] - ext[:-1]
    s = np.zeros(len(ext))
    np.cumsum(np.sqrt(np.einsum("ij,ij->i", seg, seg)), out=s[1:])
    period = s[2 * m] - s[m] if closed else np.inf
    si = s[idx]
    back = np.maximum(np.searchsorted(s, si - window, side="right") - 1, 0)
    fwd = np.minimum(np.searchsorted(s, si + window, side="left"), len(ext) - 1)
    here = ext[idx]
    d1 = here - ext[back]
    d2 = ext[fwd] - here
    n12 = np.sqrt(np.einsum("ij,ij->i", d1, d1) * np.einsum("ij,ij->i", d2, d2))
    dot = np.einsum("ij,ij->i", d1, d2)
    # a zero chord (repeated vertices) turns by nothing
    cosang = np.divide(dot, n12, out=np.ones(len(idx)), where=n12 > 0)
    turn = np.degrees(np.arccos(np.minimum(np.maximum(cosang, -1.0), 1.0)))
    return turn, (idx - len(pts[:-1]) if closed else idx), si, period


def corner_indices(pts: np.ndarray, closed: bool, window: float, angle_deg: float) -> np.ndarray:
    """Vertices where the path turns by more than ``angle_deg`` between the chords reaching
    ``window`` (arc length) back and ahead; local maxima only (non-maximum suppression over
    one window). For closed paths (last = first) indices refer to pts[:-1], cyclically."""
    if len(pts) < 3 or (closed and len(pts) < 4):
        return np.zeros(0, dtype=np.int64)
    turn, idx, pos, period = _turns(pts, closed, window)
    cand = np.flatnonzero(turn > angle_deg)
    if len(cand) == 0:
        return np.zeros(0, dtype=np.int64)
    taken: List[int] = []
    for c in cand[np.argsort(-turn[cand], kind="stable")].tolist():  # finite list: terminates
        ok = True
        for t in taken:
            gap = abs(pos[c] - pos[t])
            if closed:
                gap = min(gap, period - gap)
            if gap < window:
                ok = False
                break
        if ok:
            taken.append(c)
    return np.sort(idx[np.asarray(taken)]).astype(np.int64)


# ---------------------------------------------------------------------- path -> curves
# A piece is (fit, support points): the primitive and the path vertices it was fitted to,
# ordered from its start to its end (kept so that pieces can be merged at junctions).
Piece = Tuple[_Fit, np.ndarray]


def _prim(pts: np.ndarray, tol: float, mx: float, flat_turn: float = FIT_DEFAULTS["flat_turn"]) -> Optional[_Fit]:
    """The simplest primitive (line, then arc) within tolerance, or None.

    A flat arc - it turns by less than ``flat_turn`` degrees and bows away from its chord by
    less than ``mx``, the largest deviation the fit tolerance calls noise - cannot be told
    from a line at this tolerance: the line is returned. Learned grids bend long straight edges
    by about half a cube (arcs of radii far beyond the part, turning a few degrees); fillets
    and other real arcs turn much more and stay arcs.
    """
    if _line_ok(pts, tol, mx):
        return _chord(pts)
    arc = _arc_fit(pts, tol, mx)
    if arc is not None and arc[0] == "arc" and _is_flat(arc[1], mx, flat_turn):
        return _chord(pts)
    return arc


def _chord(pts: np.ndarray) -> _Fit:
    """The line fit pts[0] -> pts[-1] of an accepted piece (its residuals are not needed
    any more: zeros)."""
    return "line", {"start": pts[0], "end": pts[-1]}, np.zeros(len(pts))


def _is_flat(params: dict, mx: float, turn_deg: float) -> bool:
    turn = abs(float(params["angles"][1] - params["angles"][0]))
    sagitta = float(params["radius"]) * (1.0 - np.cos(min(turn, np.pi) / 2.0))
    return turn <= np.radians(turn_deg) and sagitta <= mx





def _spline_fit(pts: np.ndarray, closed: bool, degree: int) -> _Fit:
    c = fit_bspline(pts, closed=closed, degree=degree)
    return c.kind, dict(c.params, _closed=c.closed), np.zeros(len(pts))


def _chain_fits(pts: np.ndarray, o: dict, l: float) -> ChainFits:
    """The memoised line / arc tests of one chain (see :mod:`nervecore.chain_fits`)."""
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    return ChainFits(pts, mx, o["flat_turn"], lambda p: _line_ok(p, tol, mx), lambda p: _arc_fit(p, tol, mx))


def _segment_cuts(fits: ChainFits, o: dict, whole_tried: bool = False) -> Optional[List[int]]:
    """Cut indices [0, .., n-1] splitting a corner-free open chain (``fits.pts``) into lines
    and arcs, or None when the chain is freeform (a short piece, or arcs only without any
    line). ``whole_tried``: the caller already knows no single primitive fits the whole chain."""
    n = fits.n
    if not whole_tried and fits.prim_kind(0, n - 1) is not None:
        return [0, n - 1]
    min_piece = max(2, int(o["min_piece"]))
    if n < 2 * min_piece:
        return None
    cuts = [0]
    kinds: List[str] = []
    s = 0
    while s < n - 1:  # s strictly increases every pass: terminates
        e_line = fits.longest("line", s, s + 1, min_piece)
        # An arc of large radius also fits a line and then runs on into the next fillet, so a
        # line long enough to be one (min_piece vertices) wins unless the arc reaches more than
        # twice as far (then a short line fitted inside a small arc); the few vertices the
        # winner takes from its neighbour come back when the cut moves to the tangent point,
        # and lines hidden inside an arc-arc pair are cut out afterwards (_insert_lines).
        if e_line == n - 1 or e_line - s + 1 >= 4 * min_piece:
            e, kind = e_line, "line"  # (a straight stretch this long is a line whatever follows)
        else:
            # (three vertices always fit an arc unless collinear, and then the line wins anyway)
            e_arc = fits.longest("arc", s, min(s + 2, n - 1), min_piece)
            if e_line - s + 1 >= min_piece and 2 * (e_line - s) >= e_arc - s:
                e, kind = e_line, "line"
            else:
                e, kind = (e_line, "line") if e_line >= e_arc else (e_arc, "arc")
        if e - s + 1 < min_piece and e < n - 1:
            return None
        cuts.append(e)
        kinds.append(kind)
        s = e
    _merge_neighbours(fits, cuts, kinds)
    if _insert_lines(fits, cuts, kinds, min_piece):
        # arcs left on both sides of an inserted line may now be one arc with their other
        # neighbour; never merge the line back (an arc absorbs a short tangent line)
        _merge_neighbours(fits, cuts, kinds, only="arc")
    if "line" not in kinds and len(kinds) > 1:
        return None  # tangent-continuous arcs of different radii and no line: freeform
    _move_tangent_cuts(fits, cuts, kinds)
    return cuts


def _merge_neighbours(fits: ChainFits, cuts: List[int], kinds: List[str], only: Optional[str] = None) -> None:
    """Merge neighbouring pieces whose union is still one primitive, in place (greedy growth
    can stop early on noise); with ``only``, just pairs of that kind."""
    i = 0
    while i < len(kinds) - 1:  # one sweep: each step merges (one cut fewer) or advances i
        if only is not None and not (kinds[i] == only and kinds[i + 1] == only):
            i += 1
            continue
        kind = fits.prim_kind(cuts[i], cuts[i + 2])
        if kind is not None:
            del cuts[i + 1]
            kinds[i : i + 2] = [kind]
        else:
            i += 1


def _insert_lines(fits: ChainFits, cuts: List[int], kinds: List[str], min_piece: int) -> bool:
    """Look for a short line hidden between two arcs, in place; True if any was found.

    Greedy growth lets an arc run over a short straight between two fillets (a slot's short
    side), so the chain reads arc-arc. For each arc-arc pair, find the longest stretch of
    their union that fits a line (two pointers: linear in its length) and, when it has
    min_piece vertices and the rest on both sides are still arcs, cut there.
    """
    found = False
    i = 0
    while i < len(kinds) - 1:  # i only grows (by 1, or by 3 past an insertion): terminates
        if kinds[i] != "arc" or kinds[i + 1] != "arc":
            i += 1
            continue
        a, b = cuts[i], cuts[i + 2]
        best = (0, -1, -1)
        q = a + 1
        for p in range(a, b):
            if b - p + 1 <= best[0]:
                break  # no stretch from here on can be longer than the best one
            q = max(q, p + 1)
            while q + 1 <= b and fits.line(p, q + 1):
                q += 1
            if q - p + 1 > best[0]:
                best = (q - p + 1, p, q)
        length, p, q = best
        if length >= min_piece and p - a >= 2 and b - q >= 2 and fits.arc(a, p) and fits.arc(q, b):
            cuts[i + 1 : i + 2] = [p, q]
            kinds[i : i + 2] = ["arc", "line", "arc"]
            found = True
            i += 3  # past the arc after the new line: its straight start is that line's end
        else:
            i += 1
    return found


def _centre_2d_fit(pts: np.ndarray) -> Optional[np.ndarray]:
    """Centre of the free least-squares circle (PCA plane, Kasa fit) of an arc's points."""
    if len(pts) < 3:
        return None
    if len(pts) <= _SMALL_CIRCLE:
        got = _plane_circle_floats(pts.tolist())
        if got is None:
            return None
        if got is not _FALLBACK:
            c0, (u, v, _), _, cx, cy, _ = got
            if not (math.isfinite(cx) and math.isfinite(cy)):
                return None
            return np.array([c0[i] + cx * u[i] + cy * v[i] for i in range(3)])
    c0 = pts.mean(axis=0)
    Q = pts - c0
    frame = _pca_frame(Q)
    X = Q @ frame[:, :2]
    got = _kasa(X[:, 0], X[:, 1])
    if got is None or not (math.isfinite(got[0]) and math.isfinite(got[1])):
        return None
    return c0 + got[0] * frame[:, 0] + got[1] * frame[:, 1]


def _move_tangent_cuts(fits: ChainFits, cuts: List[int], kinds: List[str]) -> None:
    """Move each line/arc cut to the tangent point (in place).

    Greedy growth lets an arc run a few vertices into the next line (and the other way), so
    the cut lands past the true joint. Where a line meets an arc tangentially, the joint is
    the foot of the perpendicular from the arc's centre onto the line: fit the line to the
    half of its piece away from the joint and the circle to the middle of the arc piece, and
    cut at the vertex nearest that foot (staying inside both pieces).
    """
    # Two passes: a cut blocked in the first (a piece would stop fitting) can move once its
    # neighbours have, and a moved neighbour changes the pieces a cut's tangent point comes
    # from; the second pass runs only if the first moved something (circle centres of
    # unchanged arc pieces are reused from the chain's memo).
    status = [_move_cut(fits, cuts, kinds, i) for i in range(1, len(cuts) - 1)]
    if "moved" in status:
        for i in range(1, len(cuts) - 1):
            _move_cut(fits, cuts, kinds, i)


def _move_cut(fits: ChainFits, cuts: List[int], kinds: List[str], i: int) -> str:
    """One step of :func:`_move_tangent_cuts` for cut i: "moved", "blocked" (the tangent
    point is elsewhere but a piece would stop fitting there) or "stays"."""
    pts = fits.pts
    ka, kb = kinds[i - 1], kinds[i]
    if {ka, kb} != {"line", "arc"}:
        return "stays"
    a, c, b = cuts[i - 1], cuts[i], cuts[i + 1]
    line_rng, arc_rng = ((a, c), (c, b)) if ka == "line" else ((c, b), (a, c))
    n_line, n_arc = line_rng[1] - line_rng[0] + 1, arc_rng[1] - arc_rng[0] + 1
    if n_line < 4 or n_arc < 5:
        return "stays"
    half = n_line // 2
    # the line's core: the half of its piece away from the joint; its chord is the direction
    c0, c1 = (line_rng[0], line_rng[0] + half) if ka == "line" else (line_rng[0] + half, line_rng[1])
    q = n_arc // 5
    key = ("centre", arc_rng[0] + q, arc_rng[1] - q)  # the circle of the arc's middle
    if key not in fits.memo:
        fits.memo[key] = _centre_2d_fit(pts[key[1] : key[2] + 1])
    centre = fits.memo[key]
    if centre is None or c1 - c0 < 1:
        return "stays"
    p0 = pts[c0]
    d = pts[c1] - p0
    dn2 = float(d.dot(d))
    if not dn2 > 0:
        return "stays"
    foot = p0 + (float((centre - p0).dot(d)) / dn2) * d
    lo, hi = a + 2, b - 2  # both pieces keep at least three vertices
    if hi < lo:
        return "stays"
    off = pts[lo : hi + 1] - foot
    k = lo + int(np.argmin(np.einsum("ij,ij->i", off, off)))
    if k == c:
        return "stays"
    if fits.ok(ka, a, k) and fits.ok(kb, k, b):
        cuts[i] = k  # only where both pieces still fit: noise can put the foot off
        return "moved"
    return "blocked"


def _pieces_from_cuts(fits: ChainFits, cuts: List[int], o: dict) -> List[Piece]:
    """The fitted pieces between consecutive cuts (the fits the segmentation made are reused)."""
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        piece = fits.pts[a : b + 1]
        kind = fits.prim_kind(a, b)
        if kind == "line":
            f = _chord(piece)
        elif kind is not None:
            f = fits.arc_fit(a, b)
        else:
            f = _spline_fit(piece, False, o["degree"])
        out.append((f, piece))
    return out


Vec3 = Tuple[float, float, float]


def _dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _end_tangents(fit: _Fit) -> Tuple[Vec3, Vec3]:
    """Unit tangents (travel direction, Python floats) at the start and the end of a line or
    arc fit; zero vectors for other kinds."""
    kind, p, _ = fit
    if kind == "line":
        s0, s1, s2 = np.asarray(p["start"], dtype=np.float64).tolist()
        e0, e1, e2 = np.asarray(p["end"], dtype=np.float64).tolist()
        d = (e0 - s0, e1 - s1, e2 - s2)
        n = math.sqrt(_dot3(d, d))
        d = (d[0] / n, d[1] / n, d[2] / n) if n > 0 else d
        return d, d
    if kind == "arc":
        x = tuple(np.asarray(p["x_axis"], dtype=np.float64).tolist())
        y = _cross_floats(tuple(np.asarray(p["normal"], dtype=np.float64).tolist()), x)
        t1 = float(p["angles"][1])
        s = 1.0 if t1 >= 0 else -1.0
        c, sn = math.cos(t1), math.sin(t1)
        return ((s * y[0], s * y[1], s * y[2]),
                (s * (c * y[0] - sn * x[0]), s * (c * y[1] - sn * x[1]), s * (c * y[2] - sn * x[2])))
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


def _smooth(pieces: List[Piece], o: dict, closed: bool) -> bool:
    """Whether consecutive pieces alternate between lines and arcs and meet
    tangent-continuously (see ``smooth_angle``)."""
    cos_lim = np.cos(np.radians(o["smooth_angle"]))
    pairs = list(zip(pieces[:-1], pieces[1:]))
    if closed and len(pieces) > 1:
        pairs.append((pieces[-1], pieces[0]))
    for (fa, _), (fb, _) in pairs:
        if fa[0] == fb[0]:
            # Two lines, or two arcs, meeting without a corner and not merged into one: the
            # chain is a freeform curve approximated piecewise, not a CAD line/arc sequence.
            return False
        if _dot3(_end_tangents(fa)[1], _end_tangents(fb)[0]) < cos_lim:
            return False
    return True


def _chain_pieces(pts: np.ndarray, o: dict, l: float, whole_tried: bool = False) -> List[Piece]:
    """Pieces of a corner-free open chain: one primitive, a smooth line/arc sequence, or a
    B-spline."""
    fits = _chain_fits(pts, o, l)
    cuts = _segment_cuts(fits, o, whole_tried)
    if cuts is not None:
        pieces = _pieces_from_cuts(fits, cuts, o)
        if len(pieces) == 1 or _smooth(pieces, o, False):
            return pieces
    return [(_spline_fit(pts, False, o["degree"]), pts)]


def _loop_pieces(pts: np.ndarray, o: dict, l: float) -> Optional[List[Piece]]:
    """Line/arc pieces of a corner-free loop (slots, rounded polygons), or None (freeform).

    The loop's start is arbitrary and would cut a primitive in two, so it is moved to the
    middle of the longest straight run (turning less than ``smooth_angle`` over the corner
    window); one segmentation from there, and the two halves of that line, at both ends, are
    joined back across the seam. A loop without a straight run is freeform.
    """
    q = pts[:-1]
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    turn, idx, _, _ = _turns(pts, True, o["corner_window"] * l)
    flat = turn < o["smooth_angle"]
    if not flat.any() or flat.all():
        return None
    # longest circular run of flat vertices: start counting after a non-flat one
    k0 = int(np.argmin(flat))
    f = np.roll(flat, -k0)
    edges = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    j = int(np.argmax(stops - starts))
    r0 = (k0 + (starts[j] + stops[j] - 1) // 2) % len(q)
    rot = np.concatenate([q[r0:], q[:r0], q[r0 : r0 + 1]])
    fits = _chain_fits(rot, o, l)
    cuts = _segment_cuts(fits, o)
    if cuts is None or len(cuts) <= 2:
        return None
    pieces = _pieces_from_cuts(fits, cuts, o)
    (fa, sa), (fz, sz) = pieces[0], pieces[-1]
    if fa[0] == "line" and fz[0] == "line" and len(pieces) > 2:
        union = np.concatenate([sz, sa[1:]])
        fu = _line_fit(union)
        if _ok(fu[2], tol, mx):
            pieces = [(fu, union)] + pieces[1:-1]
    return pieces if _smooth(pieces, o, True) else None


def path_pieces(pts: np.ndarray, closed: bool, resolution: int, **options) -> List[Piece]:
    """The pieces of one path (see :func:`fit_path`), each with the vertices it fits."""
    o = {**FIT_DEFAULTS, **options}
    l = 2.0 / resolution
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) < 2 or (len(pts) == 2 and np.array_equal(pts[0], pts[1])):
        return []
    if len(pts) == 2:
        return [(_line_fit(pts), pts)]
    if closed:
        f = _circle_fit(pts)
        if f is not None and _ok(f[2], tol, mx):
            return [(f, pts)]
    if not closed:
        f = _prim(pts, tol, mx, o["flat_turn"])  # most paths are one line or arc: skip the corner search
        if f is not None:
            return [(f, pts)]
    if not o["split"]:
        return [(_spline_fit(pts, closed, o["degree"]), pts)]
    corners = corner_indices(pts, closed, o["corner_window"] * l, o["corner_angle"])
    if closed:
        q = pts[:-1]
        if len(corners) == 0:
            # No corner: segment the loop as a chain from vertex 0, then again from the first
            # cut found (a real primitive boundary), so the seam does not split a primitive.
            pieces = _loop_pieces(pts, o, l)
            if pieces is not None:
                return pieces
            return [(_spline_fit(pts, True, o["degree"]), pts)]
        start = int(corners[0])
        pts = np.concatenate([q[start:], q[:start], q[start : start + 1]])
        corners = np.sort((corners - start) % len(q))[1:]
    bounds = [0, *corners.tolist(), len(pts) - 1]
    out: List[Piece] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            # a path without corners was tried whole as a primitive already
            out.extend(_chain_pieces(pts[a : b + 1], o, l, whole_tried=len(bounds) == 2 and not closed))
    return out


def piece_curve(piece: Piece) -> Curve:
    """The Curve of a piece. Lines, arcs and circles come from this module's own fits and
    are valid by construction, so they skip the Curve checks (a part has hundreds)."""
    (kind, params, _), _ = piece
    if kind == "bspline":
        p = dict(params)
        closed = bool(p.pop("_closed", False))
        return Curve("bspline", p, closed)
    f64 = np.float64
    if kind == "line":
        return Curve._trusted("line", {"start": np.asarray(params["start"], dtype=f64),
                                       "end": np.asarray(params["end"], dtype=f64)})
    a0, a1 = (float(x) for x in params["angles"])
    if kind == "circle":
        a1 = a0 + 2.0 * np.pi
    return Curve._trusted(kind, {"center": np.asarray(params["center"], dtype=f64),
                                 "normal": np.asarray(params["normal"], dtype=f64),
                                 "x_axis": np.asarray(params["x_axis"], dtype=f64),
                                 "radius": float(params["radius"]), "angles": np.array([a0, a1])},
                          kind == "circle")


def fit_path(pts: np.ndarray, closed: bool, resolution: int, **options) -> List[Curve]:
    """Curves for one path of vertex positions (closed loops repeat the first vertex last).

    ``closed`` marks a loop of degree-2 vertices (free start point); a path from a junction
    back to itself is not ``closed`` (its junction must stay an end point). The path is split
    at sharp corners (:func:`corner_indices`) and where a line/arc fit breaks; each piece is
    a line, an arc (a circle for a whole loop) or, for freeform stretches, a B-spline.
    """
    return [piece_curve(p) for p in path_pieces(pts, closed, resolution, **options)]
