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

from typing import List, Optional, Tuple

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline

from .curves import Curve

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
    "degree": 2,  # B-spline degree (the paper's "order 3")
    # False: one curve per path (line / circle / arc / B-spline), no primitive splitting -
    # the plain path search of the paper, kept as a baseline.
    "split": True,
}


# ---------------------------------------------------------------------- residual helpers
def _rms_max(d: np.ndarray) -> Tuple[float, float]:
    return (float(np.sqrt(np.mean(d * d))), float(d.max())) if len(d) else (0.0, 0.0)


def _ok(d: np.ndarray, tol: float, mx: float) -> bool:
    rms, big = _rms_max(d)
    return rms <= tol and big <= mx


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x)
    return x / n if n > 0 else x


def _perp_basis(d: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to unit ``d`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    e2 = _unit(np.cross(d, helper))
    return e2, np.cross(d, e2)


def _circle_residuals(pts, center, normal, radius) -> np.ndarray:
    q = pts - center
    h = q @ normal
    rho = np.linalg.norm(q - h[:, None] * normal, axis=1)
    return np.sqrt(h * h + (rho - radius) ** 2)


# ---------------------------------------------------------------------- primitives
def fit_line(pts: np.ndarray) -> Tuple[Curve, np.ndarray]:
    """The chord pts[0] -> pts[-1] and every vertex's distance to it (as a segment)."""
    a, b = pts[0], pts[-1]
    d = b - a
    L2 = float(d @ d)
    if L2 == 0.0:
        return Curve.line(a, b), np.linalg.norm(pts - a, axis=1)
    s = np.clip((pts - a) @ d / L2, 0.0, 1.0)
    return Curve.line(a, b), np.linalg.norm(pts - (a + s[:, None] * d), axis=1)


def fit_arc(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Least-squares circle arc from pts[0] to pts[-1] through both exactly.

    The plane contains the chord and best fits the vertices; in it the centre lies on the
    chord's bisector, at the offset k minimising the algebraic residual (closed form). When
    both ends coincide (a loop from a junction back to itself) the plane is the PCA plane and
    the circle passes through that point. Returns (None, inf) for degenerate input.
    """
    bad = (None, np.full(len(pts), np.inf))
    if len(pts) < 3:
        return bad
    a, b = pts[0], pts[-1]
    chord = b - a
    L = float(np.linalg.norm(chord))
    P = pts - a
    if L > 1e-12 * max(1.0, float(np.abs(P).max())):
        e1 = chord / L
        u2, u3 = _perp_basis(e1)
        Y = np.stack([P @ u2, P @ u3], axis=1)
        w, vec = np.linalg.eigh(Y.T @ Y)
        m = vec[0, 1] * u2 + vec[1, 1] * u3  # in-plane direction across the chord
        x, y = P @ e1, P @ m
        syy = float(y @ y)
        if syy <= 1e-24:
            return bad
        k = float(y @ (x * x - L * x + y * y)) / (2.0 * syy)
        center = a + 0.5 * L * e1 + k * m
        normal = _unit(np.cross(e1, m))
    else:
        c0 = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c0, full_matrices=False)
        e1, m, normal = vt[0], vt[1], vt[2]
        x, y = P @ e1, P @ m
        A = np.stack([x, y], axis=1)
        sol, *_ = np.linalg.lstsq(A, -(x * x + y * y), rcond=None)
        center = a - 0.5 * sol[0] * e1 - 0.5 * sol[1] * m
    radius = float(np.linalg.norm(a - center))
    if not (np.isfinite(radius) and radius > 0):
        return bad
    x_axis = (a - center) / radius
    y_axis = np.cross(normal, x_axis)
    q = pts - center
    th = np.unwrap(np.arctan2(q @ y_axis, q @ x_axis))
    th = th - th[0]
    if L <= 1e-12 * max(1.0, float(np.abs(P).max())):
        # A full turn back to the start point: a circle through the junction.
        if th[-1] < 0:
            normal = -normal
        try:
            c = Curve.circle(center, normal, radius, x_axis, 0.0)
        except ValueError:
            return bad
        return c, _circle_residuals(pts, center, normal, radius)
    end = float(th[-1])
    if not (0 < abs(end) < 2 * np.pi - 1e-6):
        return bad
    # Vertices must progress along the arc, not double back past its ends.
    span = np.sign(end) * th
    if span.min() < -0.25 * abs(end) or span.max() > 1.25 * abs(end):
        return bad
    try:
        c = Curve.arc(center, normal, radius, x_axis, 0.0, end)
    except ValueError:
        return bad
    return c, _circle_residuals(pts, center, normal, radius)


def fit_circle(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Free 3D circle through a closed loop (last point = first): PCA plane, algebraic
    (Kasa) 2D fit, mapped back. The circle starts at the loop's first vertex angle."""
    q = pts[:-1] if len(pts) > 1 and np.array_equal(pts[0], pts[-1]) else pts
    bad = (None, np.full(len(pts), np.inf))
    if len(q) < 3:
        return bad
    c0 = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - c0, full_matrices=False)
    if len(vt) < 3:
        return bad
    e1, e2, normal = vt[0], vt[1], vt[2]
    x, y = (q - c0) @ e1, (q - c0) @ e2
    A = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(A, -(x * x + y * y), rcond=None)
    cx, cy = -0.5 * sol[0], -0.5 * sol[1]
    r2 = cx * cx + cy * cy - sol[2]
    if not (np.isfinite(r2) and r2 > 0):
        return bad
    center = c0 + cx * e1 + cy * e2
    radius = float(np.sqrt(r2))
    x_axis = q[0] - center
    x_axis = _unit(x_axis - (x_axis @ normal) * normal)
    y_axis = np.cross(normal, x_axis)
    th = np.unwrap(np.arctan2((q - center) @ y_axis, (q - center) @ x_axis))
    if th[-1] < th[0]:
        normal = -normal
    try:
        c = Curve.circle(center, normal, radius, x_axis, 0.0)
    except ValueError:
        return bad
    return c, _circle_residuals(pts, center, normal, radius)


def _chord_params(pts: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(pts))


def fit_bspline(pts: np.ndarray, closed: bool = False, degree: int = 2) -> Curve:
    """Least-squares B-spline of ``degree`` with uniform interior knots numbering half the
    vertices (the paper's setting), end points held exactly; a loop without a junction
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
    while n_int >= 0:
        n_int = min(n_int, len(pts) - k - 1)
        t = np.concatenate([np.zeros(k + 1), np.linspace(0, 1, n_int + 2)[1:-1], np.ones(k + 1)])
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
        B = BSpline.design_matrix(u, t, k).toarray()
    except ValueError:
        return None
    Bf = B[:, :m].copy()
    Bf[:, :k] += B[:, m:]
    c, *_ = np.linalg.lstsq(Bf, q, rcond=None)
    if not np.all(np.isfinite(c)):
        return None
    return Curve.bspline(k, t, np.concatenate([c, c[:k]]), closed=True)


# ---------------------------------------------------------------------- corners
def corner_indices(pts: np.ndarray, closed: bool, window: float, angle_deg: float) -> np.ndarray:
    """Vertices where the path turns by more than ``angle_deg`` between the chords reaching
    ``window`` (arc length) back and ahead; local maxima only (non-maximum suppression over
    one window). For closed paths (last = first) indices refer to pts[:-1], cyclically."""
    n = len(pts)
    if n < 3:
        return np.zeros(0, dtype=np.int64)
    if closed:
        q = pts[:-1]
        m = len(q)
        if m < 3:
            return np.zeros(0, dtype=np.int64)
        ext = np.concatenate([q, q, q])  # three laps so every vertex of the middle one has a window
        seg = np.linalg.norm(np.diff(ext, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        idx = np.arange(m, 2 * m)
    else:
        ext = pts
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        idx = np.arange(1, n - 1)
    back = np.clip(np.searchsorted(s, s[idx] - window, side="right") - 1, 0, len(ext) - 1)
    fwd = np.clip(np.searchsorted(s, s[idx] + window, side="left"), 0, len(ext) - 1)
    d1 = ext[idx] - ext[back]
    d2 = ext[fwd] - ext[idx]
    n1 = np.linalg.norm(d1, axis=1)
    n2 = np.linalg.norm(d2, axis=1)
    good = (n1 > 0) & (n2 > 0)
    cosang = np.ones(len(idx))
    cosang[good] = np.einsum("ij,ij->i", d1[good], d2[good]) / (n1[good] * n2[good])
    turn = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    cand = np.flatnonzero(turn > angle_deg)
    if len(cand) == 0:
        return np.zeros(0, dtype=np.int64)
    taken: List[int] = []
    pos = s[idx]
    period = s[2 * (len(ext) // 3)] - s[len(ext) // 3] if closed else np.inf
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
    out = np.sort(idx[np.asarray(taken)] - (len(ext) // 3 if closed else 0))
    return out.astype(np.int64)


# ---------------------------------------------------------------------- path -> curves
def _fit_prim(pts: np.ndarray, tol: float, mx: float) -> Optional[Curve]:
    """The simplest primitive (line, then arc) within tolerance, or None."""
    line, d = fit_line(pts)
    if _ok(d, tol, mx):
        return line
    arc, d = fit_arc(pts)
    if arc is not None and _ok(d, tol, mx):
        return arc
    return None


def _longest(pts: np.ndarray, s: int, fits, lo: int) -> int:
    """Largest e (<= len - 1) with fits(pts[s:e + 1]), by doubling then bisection; assumes
    pts[s:lo + 1] fits. Each loop halves or doubles a bounded interval, so it terminates."""
    n = len(pts)
    if lo >= n - 1:
        return n - 1
    step = 1
    good, bad = lo, None
    while True:
        e = min(n - 1, lo + step)
        if fits(pts[s : e + 1]):
            good = e
            if e == n - 1:
                return e
            step *= 2
        else:
            bad = e
            break
    while bad - good > 1:
        mid = (good + bad) // 2
        if fits(pts[s : mid + 1]):
            good = mid
        else:
            bad = mid
    return good


def _segment_cuts(pts: np.ndarray, o: dict, l: float) -> Optional[List[int]]:
    """Cut indices [0, .., n-1] splitting a corner-free open chain into lines and arcs, or
    None when the chain is freeform (a short piece, or arcs only without any line)."""
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    n = len(pts)
    if _fit_prim(pts, tol, mx) is not None:
        return [0, n - 1]
    min_piece = max(2, int(o["min_piece"]))
    if n < 2 * min_piece:
        return None

    def line_ok(p):
        return _ok(fit_line(p)[1], tol, mx)

    def arc_ok(p):
        c, d = fit_arc(p)
        return c is not None and _ok(d, tol, mx)

    cuts = [0]
    kinds: List[str] = []
    s = 0
    while s < n - 1:  # s strictly increases every pass: terminates
        e_line = _longest(pts, s, line_ok, s + 1)
        e_arc = _longest(pts, s, arc_ok, s + 2) if s + 2 < n and arc_ok(pts[s : s + 3]) else s
        e, kind = (e_line, "line") if e_line >= e_arc else (e_arc, "arc")
        if e - s + 1 < min_piece and e < n - 1:
            return None
        cuts.append(e)
        kinds.append(kind)
        s = e
    # Merge neighbours whose union is still one primitive (greedy growth can stop early on noise).
    merged = True
    while merged and len(kinds) > 1:  # each merge removes a cut: at most len(cuts) passes
        merged = False
        for i in range(len(kinds) - 1):
            prim = _fit_prim(pts[cuts[i] : cuts[i + 2] + 1], tol, mx)
            if prim is not None:
                del cuts[i + 1]
                kinds[i : i + 2] = [prim.kind]
                merged = True
                break
    if "line" not in kinds and len(kinds) > 1:
        return None  # tangent-continuous arcs of different radii and no line: freeform
    return cuts


def _curves_from_cuts(pts: np.ndarray, cuts: List[int], o: dict, l: float) -> List[Curve]:
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        piece = pts[a : b + 1]
        prim = _fit_prim(piece, tol, mx)
        out.append(prim if prim is not None else fit_bspline(piece, degree=o["degree"]))
    return out


def _segment_chain(pts: np.ndarray, o: dict, l: float) -> List[Curve]:
    """Curves for a corner-free open chain: one primitive, a line/arc sequence, or a B-spline."""
    cuts = _segment_cuts(pts, o, l)
    if cuts is None:
        return [fit_bspline(pts, degree=o["degree"])]
    return _curves_from_cuts(pts, cuts, o, l)


def fit_path(pts: np.ndarray, closed: bool, resolution: int, **options) -> List[Curve]:
    """Curves for one path of vertex positions (closed loops repeat the first vertex last).

    ``closed`` marks a loop of degree-2 vertices (free start point); a path from a junction
    back to itself is not ``closed`` (its junction must stay an end point).
    """
    o = {**FIT_DEFAULTS, **options}
    l = 2.0 / resolution
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) < 2:
        return []
    if len(pts) == 2:
        return [] if np.array_equal(pts[0], pts[1]) else [Curve.line(pts[0], pts[1])]
    if closed:
        circ, d = fit_circle(pts)
        if circ is not None and _ok(d, tol, mx):
            return [circ]
    if not o["split"]:
        prim = None if closed else _fit_prim(pts, tol, mx)
        return [prim if prim is not None else fit_bspline(pts, closed=closed, degree=o["degree"])]
    corners = corner_indices(pts, closed, o["corner_window"] * l, o["corner_angle"])
    if closed:
        if len(corners) == 0:
            # No corner: segment the loop as a chain from vertex 0, then again from the first
            # cut found (a real primitive boundary), so the seam does not split a primitive.
            cuts = _segment_cuts(pts, o, l)
            if cuts is not None and len(cuts) > 2:
                q = pts[:-1]
                r0 = cuts[1] % len(q)
                rot = np.concatenate([q[r0:], q[:r0], q[r0 : r0 + 1]])
                cuts2 = _segment_cuts(rot, o, l)
                if cuts2 is not None and len(cuts2) > 2:
                    return _curves_from_cuts(rot, cuts2, o, l)
            return [fit_bspline(pts, closed=True, degree=o["degree"])]
        q = pts[:-1]
        start = int(corners[0])
        pts = np.concatenate([q[start:], q[:start], q[start : start + 1]])
        corners = np.sort((corners - start) % len(q))[1:]
    bounds = [0, *corners.tolist(), len(pts) - 1]
    out: List[Curve] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            out.extend(_segment_chain(pts[a : b + 1], o, l))
    return out
