"""Least-squares B-splines of freeform stretches (``make_lsq_spline``; loops periodic)."""

from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse import csr_matrix, identity
from scipy.sparse.linalg import spsolve

from ..curves import Curve
from .fit import Fit

__all__ = ["fit_bspline", "spline_stays_near", "spline_fit"]


def chord_params(pts: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(pts))


def fit_bspline(pts: np.ndarray, closed: bool = False, degree: int = 2) -> Curve:
    """Least-squares B-spline of ``degree`` with interior knots numbering half the vertices
    (the paper's setting; placed uniformly in vertex order), end points held exactly; a loop without a junction
    (``closed``) gets a periodic spline. Falls back to fewer knots, then to a line, when the
    vertices cannot support the knots (Schoenberg-Whitney)."""
    k = int(degree)
    if closed and len(pts) >= k + 3 and np.array_equal(pts[0], pts[-1]):
        c = fit_periodic(pts, k)
        if c is not None and spline_stays_near(c, pts):
            return c
    u = chord_params(pts)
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
                curve = Curve.bspline(k, t, c, closed=bool(np.array_equal(pts[0], pts[-1])))
                if spline_stays_near(curve, pts):
                    return curve
        except (ValueError, np.linalg.LinAlgError):
            pass
        if n_int == 0:
            break
        n_int //= 2
    return Curve.line(pts[0], pts[-1])


def spline_stays_near(curve: Curve, pts: np.ndarray, factor: float = 2.0) -> bool:
    """Does a fitted spline stay within ``factor`` median vertex spacings of its polyline?

    A least-squares spline can satisfy Schoenberg-Whitney and still swing far off across a
    bridged gap or a cluster of near-duplicate vertices (an ill-conditioned span: seen at 60x
    the part's size on a network graph). The spline is sampled four times per vertex and each
    sample's distance to the polyline's segments (n - 1 of them) is checked; a spline that
    fails is refitted with fewer knots by the caller.
    """
    pts = np.asarray(pts, dtype=np.float64)
    seg = np.diff(pts, axis=0)
    length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
    keep = length > 0
    if not keep.any():
        return True
    a, seg, length = pts[:-1][keep], seg[keep], length[keep]
    bound = factor * float(np.median(length))
    smp = curve.sample(max(16, 4 * len(pts)))
    if not np.all(np.isfinite(smp)):
        return False
    rel = smp[:, None, :] - a[None, :, :]  # (S, n, 3)
    t = np.clip(np.einsum("snj,nj->sn", rel, seg) / (length**2)[None, :], 0.0, 1.0)
    d2 = np.einsum("snj,snj->sn", rel - t[..., None] * seg[None], rel - t[..., None] * seg[None])
    return bool(np.sqrt(d2.min(axis=1)).max() <= bound)


def fit_periodic(pts: np.ndarray, k: int) -> Optional[Curve]:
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


def spline_fit(pts: np.ndarray, closed: bool, degree: int) -> Fit:
    """:func:`fit_bspline` as a :class:`Fit` (a B-spline, or the line it falls back to)."""
    c = fit_bspline(pts, closed=closed, degree=degree)
    return Fit(c.kind, dict(c.params), np.zeros(len(pts)), c.closed)
