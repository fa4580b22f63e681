"""Fitting primitives to PWL paths, and splitting paths where the CAD primitive changes.

Every fit holds the path's end points exactly (junctions are shared by the curves that meet
there): a line is the chord, an arc is the least-squares circle through both ends (plane
through the chord, algebraic fit with the ends as constraints), a B-spline is a least-squares
``make_lsq_spline`` fit with its end control points pinned. Closed loops of degree-2 vertices
first try a free 3D circle (PCA plane + algebraic 2D circle, as the paper). The line / arc /
circle fits themselves live in :mod:`nervecore.fitting.primitives`; a chain's fits are memoised
by :class:`nervecore.fitting.chain.ChainFits` while it is segmented.

Tolerances are in units of the cube edge ``l``: a fit is accepted when the RMS distance of the
path's vertices to it is below ``fit_tol * l`` and the largest below ``fit_max * l``.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse import csr_matrix, identity
from scipy.sparse.linalg import spsolve

from .chain import ChainFits
from ..curves import Curve
from .primitives import (
    _ONES3,
    _SMALL_LINE,
    Vec3,
    _arc_fit,
    _centre_2d_fit,
    _circle_fit,
    _cross_floats,
    _dot3,
    _Fit,
    _floats3,
    _line_fit,
    _line_ok,
    _line_ok_array,
    _line_ok_floats,
    _line_samples,
    _ok,
    _with_arrays,
    flat_arc,
)

__all__ = [
    "FIT_DEFAULTS",
    "fit_line",
    "fit_arc",
    "fit_circle",
    "fit_bspline",
    "spline_stays_near",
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
    # An arc turning by less than this is a line if it bows from its chord by less than
    # fit_max (learned grids bend long straight edges by ~half a cube, i.e. turns of a few
    # degrees: 4 degrees over 28 cubes), else no primitive (see _prim); real fillets and
    # arcs turn far more.
    "flat_turn": 20.0,
    "degree": 2,  # B-spline degree (the paper's "order 3")
    # False: one curve per path (line / circle / arc / B-spline), no primitive splitting -
    # the plain path search of the paper, kept as a baseline.
    "split": True,
}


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
        if c is not None and spline_stays_near(c, pts):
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
# (turn angles, vertex indices, arc-length positions, loop period): see _turns
Turns = Tuple[np.ndarray, np.ndarray, np.ndarray, float]


def _turns(pts: np.ndarray, closed: bool, window: float) -> Turns:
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
    np.add.accumulate(np.sqrt(np.einsum("ij,ij->i", seg, seg)), out=s[1:])  # (np.cumsum's own kernel)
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
    return _corners_of_turns(_turns(pts, closed, window), closed, window, angle_deg)


def _corners_of_turns(turns: Turns, closed: bool, window: float, angle_deg: float) -> np.ndarray:
    """:func:`corner_indices` from the path's :func:`_turns`."""
    turn, idx, pos, period = turns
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

    A flat arc - it turns by less than ``flat_turn`` degrees - is never returned. If it bows
    away from its chord by less than ``mx``, the largest deviation the fit tolerance calls
    noise, it cannot be told from a line at this tolerance: the line is returned. Learned
    grids bend long straight edges by about half a cube (arcs of radii far beyond the part,
    turning a few degrees); fillets and other real arcs turn much more and stay arcs. If it
    bows further, it is not a primitive (None): an arc that flat and that far from its chord
    is more than ~17 cubes long with a radius beyond ~50 cubes, a rare CAD curve; far more
    often it is a straight edge whose end vertices sit off it (the cube points of a rounded
    corner), and the arc through those ends misses the straight part by most of a cube.
    """
    if _line_ok(pts, tol, mx):
        return _chord(pts)
    arc = _arc_fit(pts, tol, mx)
    if arc is not None and arc[0] == "arc":
        flat = flat_arc(arc[1], mx, math.radians(flat_turn))
        if flat is not None:
            return _chord(pts) if flat else None
    return arc


def _chord(pts: np.ndarray) -> _Fit:
    """The line fit pts[0] -> pts[-1] of an accepted piece (its residuals are not needed
    any more: zeros)."""
    return "line", {"start": pts[0], "end": pts[-1]}, np.zeros(len(pts))



def _spline_fit(pts: np.ndarray, closed: bool, degree: int) -> _Fit:
    c = fit_bspline(pts, closed=closed, degree=degree)
    return c.kind, dict(c.params, _closed=c.closed), np.zeros(len(pts))


class _ChainTests(ChainFits):
    """:class:`ChainFits` with this module's line and arc tests, whose line tests read a list
    copy of the chain's points (the same floats as the ranges' own ``tolist``: the same
    answers, without a slice to convert per test; a chain takes hundreds)."""

    def __init__(self, pts: np.ndarray, tol: float, mx: float, flat_turn_deg: float) -> None:
        super().__init__(pts, mx, flat_turn_deg, lambda p: _line_ok(p, tol, mx),
                         lambda p: _arc_fit(p, tol, mx, arrays=False))  # (see _pieces_from_cuts)
        self._tol = tol
        self._rows: List[List[float]] = pts.tolist()

    def _test_line(self, a: int, b: int) -> bool:
        """:func:`nervecore.fitting.primitives._line_ok` of pts[a..b], step by step."""
        rows, n = self._rows, b - a + 1
        if n <= _SMALL_LINE:
            return _line_ok_floats(rows[a : b + 1], self._tol, self.mx)
        if not _line_ok_floats([rows[i] for i in _line_samples(a, n)], np.inf, self.mx):
            return False
        return _line_ok_array(self.pts[a : b + 1], self._tol, self.mx)


def _chain_fits(pts: np.ndarray, o: dict, l: float) -> ChainFits:
    """The memoised line / arc tests of one chain (see :mod:`nervecore.fitting.chain`)."""
    return _ChainTests(pts, o["fit_tol"] * l, o["fit_max"] * l, o["flat_turn"])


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
    if _neighbouring_lines(kinds):
        # Two neighbouring lines, not one primitive together: a freeform chain. (Exact early
        # exit: the cut moves keep every line piece a line and never touch a cut between two
        # lines, so the pieces would fail _smooth, open or closed, and give the B-spline.)
        return None
    _move_tangent_cuts(fits, cuts, kinds)
    return cuts


def _neighbouring_lines(kinds: List[str]) -> bool:
    """Whether two consecutive pieces are both lines."""
    return any(a == b == "line" for a, b in zip(kinds[:-1], kinds[1:]))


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
    # the foot of the perpendicular from the centre onto the line's core (Python floats)
    (px, py, pz), (qx, qy, qz) = pts[[c0, c1]].tolist()
    dx, dy, dz = qx - px, qy - py, qz - pz
    dn2 = dx * dx + dy * dy + dz * dz
    if not dn2 > 0:
        return "stays"
    ox, oy, oz = centre.tolist()
    t = ((ox - px) * dx + (oy - py) * dy + (oz - pz) * dz) / dn2
    lo, hi = a + 2, b - 2  # both pieces keep at least three vertices
    if hi < lo:
        return "stays"
    off = pts[lo : hi + 1] - np.array((px + t * dx, py + t * dy, pz + t * dz))
    off *= off
    k = lo + int(off.dot(_ONES3).argmin())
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
            f = _with_arrays(fits.arc_fit(a, b))  # (the chain's fits may hold float tuples)
        else:
            f = _spline_fit(piece, False, o["degree"])
        out.append((f, piece))
    return out


def _end_tangents(fit: _Fit) -> Tuple[Vec3, Vec3]:
    """Unit tangents (travel direction, Python floats) at the start and the end of a line or
    arc fit; zero vectors for other kinds."""
    kind, p, _ = fit
    if kind == "line":
        s0, s1, s2 = _floats3(p["start"])
        e0, e1, e2 = _floats3(p["end"])
        d = (e0 - s0, e1 - s1, e2 - s2)
        n = math.sqrt(_dot3(d, d))
        d = (d[0] / n, d[1] / n, d[2] / n) if n > 0 else d
        return d, d
    if kind == "arc":
        x = tuple(_floats3(p["x_axis"]))
        y = _cross_floats(tuple(_floats3(p["normal"])), x)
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
    pairs = [(i, i + 1) for i in range(len(pieces) - 1)]
    if closed and len(pieces) > 1:
        pairs.append((len(pieces) - 1, 0))
    tangents: Dict[int, Tuple[Vec3, Vec3]] = {}  # each piece's, computed once (it has two joints)

    def end_tangents(i: int) -> Tuple[Vec3, Vec3]:
        got = tangents.get(i)
        if got is None:
            got = tangents[i] = _end_tangents(pieces[i][0])
        return got

    for a, b in pairs:
        if pieces[a][0][0] == pieces[b][0][0]:
            # Two lines, or two arcs, meeting without a corner and not merged into one: the
            # chain is a freeform curve approximated piecewise, not a CAD line/arc sequence.
            return False
        if _dot3(end_tangents(a)[1], end_tangents(b)[0]) < cos_lim:
            return False
    return True


def _chain_pieces(pts: np.ndarray, o: dict, l: float, whole_tried: bool = False) -> List[Piece]:
    """Pieces of a corner-free open chain: one primitive, a smooth line/arc sequence, or a
    B-spline."""
    fits = _chain_fits(pts, o, l)
    if whole_tried:  # _prim found no primitive: neither single test passes on the whole chain
        fits.no_primitive(0, len(pts) - 1)
    cuts = _segment_cuts(fits, o, whole_tried)
    if cuts is not None:
        pieces = _pieces_from_cuts(fits, cuts, o)
        if len(pieces) == 1 or _smooth(pieces, o, False):
            return pieces
    return [(_spline_fit(pts, False, o["degree"]), pts)]


def _loop_pieces(pts: np.ndarray, o: dict, l: float, turns: Optional[Turns] = None) -> Optional[List[Piece]]:
    """Line/arc pieces of a corner-free loop (slots, rounded polygons), or None (freeform).

    The loop's start is arbitrary and would cut a primitive in two, so it is moved to the
    middle of the longest straight run (turning less than ``smooth_angle`` over the corner
    window); one segmentation from there, and the two halves of that line, at both ends, are
    joined back across the seam. A loop without a straight run is freeform. ``turns``: the
    loop's ``_turns(pts, True, corner_window * l)``, where the caller has them.
    """
    q = pts[:-1]
    tol, mx = o["fit_tol"] * l, o["fit_max"] * l
    turn, idx, _, _ = _turns(pts, True, o["corner_window"] * l) if turns is None else turns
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
    return _path_pieces(pts, closed, resolution, {**FIT_DEFAULTS, **options})


def _path_pieces(pts: np.ndarray, closed: bool, resolution: int, o: dict) -> List[Piece]:
    """:func:`path_pieces` with the options ``o`` complete (FIT_DEFAULTS merged in: a part's
    paths share one dict)."""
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
    turns: Optional[Turns] = None
    if closed and len(pts) >= 4:  # (the corner search's turns, which a loop's pieces reuse)
        turns = _turns(pts, True, o["corner_window"] * l)
        corners = _corners_of_turns(turns, True, o["corner_window"] * l, o["corner_angle"])
    else:
        corners = corner_indices(pts, closed, o["corner_window"] * l, o["corner_angle"])
    if closed:
        q = pts[:-1]
        if len(corners) == 0:
            # No corner: segment the loop as a chain from vertex 0, then again from the first
            # cut found (a real primitive boundary), so the seam does not split a primitive.
            pieces = _loop_pieces(pts, o, l, turns)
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
        # _spline_fit's parameters are a checked Curve's (fit_bspline builds one), and the
        # junction merge only moves an end control point to a finite point: still valid
        p = dict(params)
        closed = bool(p.pop("_closed", False))
        return Curve._trusted("bspline", p, closed)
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
