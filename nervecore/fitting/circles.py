"""Free circles: a closed loop's circle (PCA plane + algebraic Kasa 2D circle, the paper's)
and the centre of an arc piece's free circle, with the closed-form 3x3 PCA frame and Kasa
solve they share.

:func:`circle_fit` and :func:`centre_fit` take ``version``: ``"floats"`` (Python floats),
``"array"`` (NumPy) or ``"auto"`` (floats up to :data:`SMALL_LOOP` / :data:`SMALL_CIRCLE`
vertices, the measured crossovers); the float code hands a range whose plane is not well
defined to the array code (``FALLBACK``). Tested against each other.
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from .fit import Fit
from .kernels import SUM, cross, cross_floats, perp_basis_floats, scatter

__all__ = ["circle_fit", "circle_fit_floats", "centre_fit", "plane_circle_floats", "pca_frame", "frame_of_scatter",
           "kasa", "kasa_moments", "SMALL_LOOP", "SMALL_CIRCLE", "TINY_PLANE", "FALLBACK"]


def pca_frame(Q: np.ndarray) -> np.ndarray:
    """Columns (u, v, n) of an orthonormal frame of centred points Q (k, 3): n is the
    direction of least spread (the PCA plane's normal), u and v span the plane.

    Closed form for the symmetric 3x3 scatter matrix (trigonometric eigenvalues, the normal
    from cross products of the rows of C - lambda_min I) in Python floats: several times
    cheaper than ``np.linalg.eigh`` on one small matrix. Falls back to ``eigh`` when the
    spread has no clear least direction (isotropic, or a line of points)."""
    (c00, c01, c02), (_, c11, c12), (_, _, c22) = (Q.T @ Q).tolist()
    frame = frame_of_scatter(c00, c01, c02, c11, c12, c22)
    if frame is not None:
        u, v, n = frame
        return np.array([[u[0], v[0], n[0]], [u[1], v[1], n[1]], [u[2], v[2], n[2]]])
    w, vec = np.linalg.eigh(Q.T @ Q)
    return np.stack([vec[:, 2], vec[:, 1], cross(vec[:, 2], vec[:, 1])], axis=1)


def frame_of_scatter(c00: float, c01: float, c02: float, c11: float, c12: float, c22: float):
    """(u, v, n) float triples of :func:`pca_frame` from the scatter matrix's entries, or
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
            c = cross_floats(x, y)
            cn = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
            if cn > bn:
                best, bn = c, cn
        # the null vector is well defined when the two larger eigenvalues stand clear of it
        if best is not None and bn > 1e-20 * (c00 + c11 + c22) ** 4:
            s = math.sqrt(bn)
            n = (best[0] / s, best[1] / s, best[2] / s)
            u, v = perp_basis_floats(n)
            return u, v, n
    return None


def kasa_moments(sxx: float, sxy: float, syy: float, sxz: float, syz: float, sz: float, n: float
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


def kasa(x: np.ndarray, y: np.ndarray) -> Optional[Tuple[float, float, float]]:
    """Algebraic (Kasa) circle x^2 + y^2 + D x + E y + F = 0 through 2D points: its centre
    (cx, cy) and squared radius, or None when the normal equations are singular. The points
    are centred first (well-conditioned, decoupled normal equations) and the 3x3 system is
    solved in Python floats (``np.linalg.solve`` costs more than the rest of the fit)."""
    n = len(x)
    xm, ym = float(SUM(x)) / n, float(SUM(y)) / n
    M = np.array([x - xm, y - ym])
    z = M[0] * M[0]
    z += M[1] * M[1]
    (sxx, sxy), (_, syy) = M.dot(M.T).tolist()
    sxz, syz = M.dot(z).tolist()
    got = kasa_moments(sxx, sxy, syy, sxz, syz, float(SUM(z)), float(n))
    return None if got is None else (got[0] + xm, got[1] + ym, got[2])


# Loops up to SMALL_LOOP vertices and arc middles up to SMALL_CIRCLE vertices get their
# PCA plane and Kasa circle in Python floats (measured crossovers with the array code: ~38
# and ~27 vertices; small holes are ~13-vertex loops at 64^3, most loops 20-60).
SMALL_LOOP = 32


SMALL_CIRCLE = 24


FALLBACK = object()


# Up to this many points the PCA plane of plane_circle_floats is found vertex by vertex;
# beyond, one array call each for the centring, scatter matrix and projection is cheaper.
TINY_PLANE = 12


def plane_circle_floats(pts: np.ndarray, products: str = "auto"):
    """PCA plane and Kasa circle of a few points (k, 3): (centroid, (u, v, n) frame,
    [(x, y, h)] plane coordinates, cx, cy, r2) as Python floats; None when the circle is
    singular, ``FALLBACK`` when the plane is not well defined (the array code decides).
    The Kasa moments (third powers) are summed vertex by vertex."""
    k = len(pts)
    # products: "loops" forms the centring and scatter vertex by vertex, "arrays" with one
    # array call each, "auto" loops up to TINY_PLANE points (the same values either way)
    if products not in ("auto", "loops", "arrays"):
        raise ValueError(f"plane_circle_floats: products must be 'auto', 'loops' or 'arrays', got {products!r}")
    if products == "loops" or (products == "auto" and k <= TINY_PLANE):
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
        frame = frame_of_scatter(c00, c01, c02, c11, c12, c22)
        if frame is None:
            return FALLBACK
        u, v, nn = frame
        X = [(x * u[0] + y * u[1] + z * u[2], x * v[0] + y * v[1] + z * v[2], x * nn[0] + y * nn[1] + z * nn[2])
             for x, y, z in Q]
    else:
        c = SUM(pts, axis=0) / k
        Qa = pts - c
        frame = frame_of_scatter(*scatter(Qa))
        if frame is None:
            return FALLBACK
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
    got = kasa_moments(sxx, sxy, syy, sxz, syz, sz, float(k))
    if got is None:
        return None
    return c0, frame, X, got[0] + xm, got[1] + ym, got[2]


def circle_fit_floats(pts: np.ndarray, q: np.ndarray):
    """:func:`circle_fit` of a short loop in Python floats (``q``: the loop without its
    repeated last point); ``FALLBACK`` when the array code should decide."""
    got = plane_circle_floats(q)
    if got is None or got is FALLBACK:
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
    return Fit("circle", {"center": np.array(center), "normal": normal, "radius": radius,
                          "x_axis": np.array(w) / nx, "angles": [0.0, 2 * np.pi]}, np.array(res))


def circle_fit(pts: np.ndarray, version: str = "auto") -> Optional[Fit]:
    """Free circle through a closed loop (last point = first); see fit_circle."""
    q = pts[:-1] if len(pts) > 1 and np.array_equal(pts[0], pts[-1]) else pts
    if len(q) < 3:
        return None
    if version not in ("auto", "floats", "array"):
        raise ValueError(f"circle_fit: version must be 'auto', 'floats' or 'array', got {version!r}")
    if version == "floats" or (version == "auto" and len(q) <= SMALL_LOOP):
        got = circle_fit_floats(pts, q)
        if got is not FALLBACK:
            return got
    c0 = SUM(q, axis=0) / len(q)  # (q.mean(axis=0) without its wrappers)
    Q = q - c0
    frame = pca_frame(Q)
    e1, e2, normal = frame[:, 0], frame[:, 1], frame[:, 2]
    X = Q @ frame
    x, y, h = X[:, 0], X[:, 1], X[:, 2]
    got = kasa(x, y)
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
    turn = float(SUM((ang[1:] - ang[:-1] + np.pi) % (2.0 * np.pi) - np.pi))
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
    return Fit("circle", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis / nx,
                          "angles": [0.0, 2 * np.pi]}, np.concatenate([res, res[:1]]) if len(q) < len(pts) else res)


def centre_fit(pts: np.ndarray, version: str = "auto") -> Optional[np.ndarray]:
    """Centre of the free least-squares circle (PCA plane, Kasa fit) of an arc's points."""
    if len(pts) < 3:
        return None
    if version not in ("auto", "floats", "array"):
        raise ValueError(f"centre_fit: version must be 'auto', 'floats' or 'array', got {version!r}")
    if version == "floats" or (version == "auto" and len(pts) <= SMALL_CIRCLE):
        got = plane_circle_floats(pts)
        if got is None:
            return None
        if got is not FALLBACK:
            c0, (u, v, _), _, cx, cy, _ = got
            if not (math.isfinite(cx) and math.isfinite(cy)):
                return None
            return np.array([c0[i] + cx * u[i] + cy * v[i] for i in range(3)])
    c0 = SUM(pts, axis=0) / len(pts)  # (pts.mean(axis=0) without its wrappers)
    Q = pts - c0
    frame = pca_frame(Q)
    X = Q @ frame[:, :2]
    got = kasa(X[:, 0], X[:, 1])
    if got is None or not (math.isfinite(got[0]) and math.isfinite(got[1])):
        return None
    return c0 + got[0] * frame[:, 0] + got[1] * frame[:, 1]
