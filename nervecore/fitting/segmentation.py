"""Fitting primitives to PWL paths, and splitting paths where the CAD primitive changes.

Every fit holds the path's end points exactly (junctions are shared by the curves that meet
there): a line is the chord, an arc is the least-squares circle through both ends (plane
through the chord, algebraic fit with the ends as constraints), a B-spline is a least-squares
``make_lsq_spline`` fit with its end control points pinned. Closed loops of degree-2 vertices
first try a free 3D circle (PCA plane + algebraic 2D circle, as the paper). The line / arc /
circle fits themselves live in :mod:`~nervecore.fitting.lines`, :mod:`~nervecore.fitting.arcs` and
:mod:`~nervecore.fitting.circles`, B-splines in :mod:`~nervecore.fitting.bspline`; a chain's fits are
memoised by :class:`nervecore.fitting.chain.ChainFits` while it is segmented.

Tolerances are in units of the cube edge ``l``: a fit is accepted when the RMS distance of the
path's vertices to it is below ``fit_tol * l`` and the largest below ``fit_max * l``.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..curves import Curve
from .bspline import spline_fit
from .chain import ChainFits
from .circles import centre_fit, circle_fit
from .corners import Turns, corner_indices, corners_of_turns, turn_angles
from .fit import Fit, Piece, ok
from .kernels import ONES3, Vec3, cross_floats, dot3, floats3
from .lines import line_fit
from .options import FitOptions
from .primitives import chord, prim

__all__ = ["path_pieces", "piece_curve", "fit_path", "end_tangents"]



# ---------------------------------------------------------------------- path -> curves


def _segment_cuts(fits: ChainFits, o: FitOptions, whole_tried: bool = False) -> Optional[List[int]]:
    """Cut indices [0, .., n-1] splitting a corner-free open chain (``fits.pts``) into lines
    and arcs, or None when the chain is freeform (a short piece, or arcs only without any
    line). ``whole_tried``: the caller already knows no single primitive fits the whole chain."""
    n = fits.n
    if not whole_tried and fits.prim_kind(0, n - 1) is not None:
        return [0, n - 1]
    min_piece = o.min_piece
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
        fits.memo[key] = centre_fit(pts[key[1] : key[2] + 1])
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
    k = lo + int(off.dot(ONES3).argmin())
    if k == c:
        return "stays"
    if fits.ok(ka, a, k) and fits.ok(kb, k, b):
        cuts[i] = k  # only where both pieces still fit: noise can put the foot off
        return "moved"
    return "blocked"


def _pieces_from_cuts(fits: ChainFits, cuts: List[int], o: FitOptions) -> List[Piece]:
    """The fitted pieces between consecutive cuts (the fits the segmentation made are reused)."""
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        piece = fits.pts[a : b + 1]
        kind = fits.prim_kind(a, b)
        if kind == "line":
            f = chord(piece)
        elif kind is not None:
            f = fits.fit(a, b)
        else:
            f = spline_fit(piece, False, o.degree)
        out.append(Piece(f, piece))
    return out


def end_tangents(fit: Fit) -> Tuple[Vec3, Vec3]:
    """Unit tangents (travel direction, Python floats) at the start and the end of a line or
    arc fit; zero vectors for other kinds."""
    kind, p = fit.kind, fit.params
    if kind == "line":
        s0, s1, s2 = floats3(p["start"])
        e0, e1, e2 = floats3(p["end"])
        d = (e0 - s0, e1 - s1, e2 - s2)
        n = math.sqrt(dot3(d, d))
        d = (d[0] / n, d[1] / n, d[2] / n) if n > 0 else d
        return d, d
    if kind == "arc":
        x = tuple(floats3(p["x_axis"]))
        y = cross_floats(tuple(floats3(p["normal"])), x)
        t1 = float(p["angles"][1])
        s = 1.0 if t1 >= 0 else -1.0
        c, sn = math.cos(t1), math.sin(t1)
        return ((s * y[0], s * y[1], s * y[2]),
                (s * (c * y[0] - sn * x[0]), s * (c * y[1] - sn * x[1]), s * (c * y[2] - sn * x[2])))
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


def _smooth(pieces: List[Piece], o: FitOptions, closed: bool) -> bool:
    """Whether consecutive pieces alternate between lines and arcs and meet
    tangent-continuously (see ``smooth_angle``)."""
    cos_lim = np.cos(np.radians(o.smooth_angle))
    pairs = [(i, i + 1) for i in range(len(pieces) - 1)]
    if closed and len(pieces) > 1:
        pairs.append((len(pieces) - 1, 0))
    tangents: Dict[int, Tuple[Vec3, Vec3]] = {}  # each piece's, computed once (it has two joints)

    def tangents_of(i: int) -> Tuple[Vec3, Vec3]:
        got = tangents.get(i)
        if got is None:
            got = tangents[i] = end_tangents(pieces[i].fit)
        return got

    for a, b in pairs:
        if pieces[a].fit.kind == pieces[b].fit.kind:
            # Two lines, or two arcs, meeting without a corner and not merged into one: the
            # chain is a freeform curve approximated piecewise, not a CAD line/arc sequence.
            return False
        if dot3(tangents_of(a)[1], tangents_of(b)[0]) < cos_lim:
            return False
    return True


def _primitive_pieces(pts: np.ndarray, o: FitOptions, whole_tried: bool = False) -> Optional[List[Piece]]:
    """A corner-free open chain as one primitive or a smooth line/arc sequence, or None."""
    fits = ChainFits(pts, o.fit_tol_len, o.fit_max_len, o.flat_turn)
    if whole_tried:  # prim found no primitive: neither single test passes on the whole chain
        fits.no_primitive(0, len(pts) - 1)
    cuts = _segment_cuts(fits, o, whole_tried)
    if cuts is not None:
        pieces = _pieces_from_cuts(fits, cuts, o)
        if len(pieces) == 1 or _smooth(pieces, o, False):
            return pieces
    return None


def _split_at_turns(pts: np.ndarray, o: FitOptions, most: int) -> Optional[List[Piece]]:
    """At most ``most`` line/arc pieces of an open chain that is not one primitive or smooth
    sequence, cut at its sharpest turn (over the corner window, at least ``split_turn``
    degrees, ``min_piece`` vertices from either end), each side taken whole or cut again
    while pieces are left; None when no such split fits.

    The corner test's 45 degrees misses corners the network rounds off over a few cubes and
    the 30-40 degree corners of polygons, and a fillet of ~3 l radius can read as a corner in
    its middle: either way a chain of two or three lines and arcs became one B-spline."""
    if most < 2 or len(pts) < 2 * o.min_piece:
        return None
    turn, idx, _, _ = turn_angles(pts, False, o.corner_window_len)
    m = o.min_piece - 1
    inside = (idx >= m) & (idx <= len(pts) - 1 - m)
    if not inside.any():
        return None
    t = np.where(inside, turn, -1.0)
    j = int(np.argmax(t))
    if t[j] < o.split_turn:
        return None
    k = int(idx[j])
    out: List[Piece] = []
    for side in (pts[: k + 1], pts[k:]):
        left = most - len(out) - (1 if not out else 0)  # the first side leaves one for the second
        got = _primitive_pieces(side, o)
        if got is None:
            got = _split_at_turns(side, o, left)
        if got is None or len(got) > left:
            return None
        if out:  # the two pieces either side of the cut may be one primitive (a cut inside an arc)
            union = np.concatenate([out[-1].points, got[0].points[1:]])
            f = prim(union, o.fit_tol_len, o.fit_max_len, o.flat_turn)
            if f is not None:
                out[-1:] = [Piece(f, union)]
                got = got[1:]
        out += got
    return out


def _chain_pieces(pts: np.ndarray, o: FitOptions, whole_tried: bool = False) -> List[Piece]:
    """Pieces of a corner-free open chain: one primitive, a smooth line/arc sequence, up to
    ``split_pieces`` of them cut at the chain's sharpest turns (:func:`_split_at_turns`), or a
    B-spline."""
    got = _primitive_pieces(pts, o, whole_tried)
    if got is None:
        got = _split_at_turns(pts, o, o.split_pieces)
    return got if got is not None else [Piece(spline_fit(pts, False, o.degree), pts)]


def _loop_pieces(pts: np.ndarray, o: FitOptions, turns: Optional[Turns] = None) -> Optional[List[Piece]]:
    """Line/arc pieces of a corner-free loop (slots, rounded polygons), or None (freeform).

    The loop's start is arbitrary and would cut a primitive in two, so it is moved to the
    middle of the longest straight run (turning less than ``smooth_angle`` over the corner
    window); one segmentation from there, and the two halves of that line, at both ends, are
    joined back across the seam. A loop without a straight run is freeform. ``turns``: the
    loop's ``turn_angles(pts, True, corner_window * l)``, where the caller has them.
    """
    q = pts[:-1]
    tol, mx = o.fit_tol_len, o.fit_max_len
    turn, idx, _, _ = turn_angles(pts, True, o.corner_window_len) if turns is None else turns
    flat = turn < o.smooth_angle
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
    fits = ChainFits(rot, o.fit_tol_len, o.fit_max_len, o.flat_turn)
    cuts = _segment_cuts(fits, o)
    if cuts is None or len(cuts) <= 2:
        return None
    pieces = _pieces_from_cuts(fits, cuts, o)
    (fa, sa), (fz, sz) = pieces[0], pieces[-1]
    if fa.kind == "line" and fz.kind == "line" and len(pieces) > 2:
        union = np.concatenate([sz, sa[1:]])
        fu = line_fit(union)
        if ok(fu.residuals, tol, mx):
            pieces = [Piece(fu, union)] + pieces[1:-1]
    return pieces if _smooth(pieces, o, True) else None


def path_pieces(pts: np.ndarray, closed: bool, resolution: int, **options) -> List[Piece]:
    """The pieces of one path (see :func:`fit_path`), each with the vertices it fits
    (options as :data:`~nervecore.fitting.FIT_DEFAULTS`; others are ignored)."""
    return pieces_of_path(pts, closed, FitOptions.build(resolution, options, check=False))


def pieces_of_path(pts: np.ndarray, closed: bool, o: FitOptions) -> List[Piece]:
    """:func:`path_pieces` with the options built (a part's paths share them)."""
    tol, mx = o.fit_tol_len, o.fit_max_len
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) < 2 or (len(pts) == 2 and np.array_equal(pts[0], pts[1])):
        return []
    if len(pts) == 2:
        return [Piece(line_fit(pts), pts)]
    if closed:
        f = circle_fit(pts)
        if f is not None and ok(f.residuals, tol, mx):
            return [Piece(f, pts)]
    if not closed:
        f = prim(pts, tol, mx, o.flat_turn)  # most paths are one line or arc: skip the corner search
        if f is not None:
            return [Piece(f, pts)]
    if not o.split:
        return [Piece(spline_fit(pts, closed, o.degree), pts)]
    turns: Optional[Turns] = None
    if closed and len(pts) >= 4:  # (the corner search's turns, which a loop's pieces reuse)
        turns = turn_angles(pts, True, o.corner_window_len)
        corners = corners_of_turns(turns, True, o.corner_window_len, o.corner_angle)
    else:
        corners = corner_indices(pts, closed, o.corner_window_len, o.corner_angle)
    if closed:
        q = pts[:-1]
        if len(corners) == 0:
            # No corner: segment the loop as a chain from vertex 0, then again from the first
            # cut found (a real primitive boundary), so the seam does not split a primitive.
            pieces = _loop_pieces(pts, o, turns)
            if pieces is not None:
                return pieces
            return [Piece(spline_fit(pts, True, o.degree), pts)]
        start = int(corners[0])
        pts = np.concatenate([q[start:], q[:start], q[start : start + 1]])
        corners = np.sort((corners - start) % len(q))[1:]
    bounds = [0, *corners.tolist(), len(pts) - 1]
    out: List[Piece] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            # a path without corners was tried whole as a primitive already
            out.extend(_chain_pieces(pts[a : b + 1], o, whole_tried=len(bounds) == 2 and not closed))
    return out


def piece_curve(piece: Piece) -> Curve:
    """The Curve of a piece. Lines, arcs and circles come from this module's own fits and
    are valid by construction, so they skip the Curve checks (a part has hundreds)."""
    fit = piece.fit
    kind, params = fit.kind, fit.params
    if kind == "bspline":
        # spline_fit's parameters are a checked Curve's (fit_bspline builds one), and the
        # junction merge only moves an end control point to a finite point: still valid
        return Curve._trusted("bspline", dict(params), bool(fit.closed))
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
