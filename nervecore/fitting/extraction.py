"""PWL graph -> parametric curves (paper Sec. 3.3 "graph search", supplement A.2 "fitting").

Endpoints are the vertices of degree != 2; curves are the paths between endpoints and the
closed loops of degree-2 vertices (:meth:`nervecore.grid.PWL.paths`). Each path is split where
the CAD primitive changes - at sharp corners and where a line/arc fit breaks - and every piece
fitted (:func:`nervecore.fitting.path_pieces`), with each junction vertex first moved to where
its paths meet (:mod:`nervecore.fitting.meeting_points`: a junction cube's point is the mean of all
its curves, off each of them). Then, at each junction, two pieces that
continue each other smoothly and together still fit one line or arc (a line running through
a T-junction, a circle through the vertices where other edges meet it) are merged, so each
output curve is one primitive. Last, the shared ends of line pieces move to where their whole
least-squares lines meet (:mod:`nervecore.fitting.line_corners`). Curves ending at the same
vertex share it exactly.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..curves import Curve
from ..grid import PWL
from .arcs import arc_fit
from .fit import Fit, Piece
from .kernels import cross_floats, dot3, floats3
from .line_corners import snap_line_corners
from .line_refit import refit_line_ends
from .meeting_points import junction_points_flat
from .nearest import closest_on_fit
from .options import FitOptions
from .primitives import prim
from .segmentation import end_tangents, piece_curve, pieces_of_path

__all__ = ["extract_curves"]


def _merge_at_junctions(pieces: List[Piece], ends: List[List[int]], o: FitOptions) -> List[Piece]:
    """Merge pairs of line/arc pieces meeting at a junction when they continue each other.

    ``ends[i] = [va, vb]``: the graph vertex at each end of piece i, or -1 (a split point
    inside a path, never merged across). Every merge replaces two pieces by one, so there are
    fewer merges than pieces and the loop terminates.
    """
    tol, mx = o.fit_tol_len, o.fit_max_len
    cos_lim = np.cos(np.radians(o.corner_angle))
    alive = [True] * len(pieces)
    at: Dict[int, List[Tuple[int, int]]] = {}
    for i, (va, vb) in enumerate(ends):
        if va >= 0:
            at.setdefault(va, []).append((i, 0))
        if vb >= 0:
            at.setdefault(vb, []).append((i, 1))

    def oriented(i: int, side: int, to_junction: bool) -> np.ndarray:
        pts = pieces[i].points
        at_start = side == 0
        # side 0: the piece starts at the junction. Orient it to end there (to_junction) or
        # to start there.
        return pts[::-1] if at_start == to_junction else pts

    dirs: Dict[Tuple[int, int], Tuple[float, float, float]] = {}
    parent: Dict[int, int] = {}  # merged piece -> the piece that replaced it
    through: Dict[int, List[int]] = {}  # junction -> pieces merged across it
    for j in list(at.keys()):
        while True:  # each pass merges two pieces or drops a pair: terminates
            cand = [(i, s) for i, s in at[j] if alive[i] and pieces[i].fit.kind in ("line", "arc")]
            best: Optional[Tuple[float, int, int, int, int]] = None
            for key in cand:  # each piece end's direction is computed once
                if key not in dirs:
                    # exact tangent of the fitted line / arc, pointing away from the junction
                    t0, t1 = end_tangents(pieces[key[0]].fit)
                    dirs[key] = t0 if key[1] == 0 else (-t1[0], -t1[1], -t1[2])
            for x in range(len(cand)):
                for y in range(x + 1, len(cand)):
                    (i, si), (k, sk) = cand[x], cand[y]
                    if i == k:
                        continue
                    c = -dot3(dirs[cand[x]], dirs[cand[y]])  # cos of the turn through j
                    if c >= cos_lim and (best is None or c > best[0]):
                        best = (c, i, si, k, sk)
            if best is None:
                break
            _, i, si, k, sk = best
            union = np.concatenate([oriented(i, si, True), oriented(k, sk, False)[1:]])
            f = prim(union, tol, mx, o.flat_turn)
            if f is None:
                # Not one primitive: stop considering this pair (mark by removing the ends).
                at[j] = [e for e in at[j] if e not in ((i, si), (k, sk))]
                continue
            va = ends[i][1 - si]
            vb = ends[k][1 - sk]
            alive[i] = alive[k] = False
            pieces.append(Piece(f, union))
            ends.append([va, vb])
            alive.append(True)
            new = len(pieces) - 1
            parent[i] = parent[k] = new
            through.setdefault(j, []).append(new)
            at[j] = [e for e in at[j] if e[0] not in (i, k)]
            for v, side in ((va, 0), (vb, 1)):
                if v >= 0:
                    lst = at.setdefault(v, [])
                    lst[:] = [e for e in lst if e[0] not in (i, k)]
                    lst.append((new, side))
    _snap_to_through_curves(pieces, alive, at, parent, through)
    return [p for p, a in zip(pieces, alive) if a]


def _snap_to_through_curves(pieces: List[Piece], alive: List[bool], at, parent, through) -> None:
    """Make curves ending at a junction that another curve now runs through end on it.

    After a merge the through curve passes within tolerance of the junction vertex but not
    exactly through it; the other pieces there get their end moved to the through curve's
    nearest point and are refitted, so the curves still share that point exactly. Skipped
    where two curves run through the same junction (a crossing).
    """
    def live(i: int) -> int:
        seen = 0
        while i in parent and seen <= len(pieces):  # parents only point forward: terminates
            i = parent[i]
            seen += 1
        return i

    for j, merged in through.items():
        runs = {live(m) for m in merged}
        if len(runs) != 1:
            continue
        t = runs.pop()
        for i, side in at.get(j, []):
            if not alive[i] or i == t:
                continue
            fit, sup = pieces[i]
            end = sup[0] if side == 0 else sup[-1]
            pnt = closest_on_fit(pieces[t].fit, end)
            if pnt is None or not np.all(np.isfinite(pnt)):
                continue
            sup = sup.copy()
            if side == 0:
                sup[0] = pnt
            else:
                sup[-1] = pnt
            if fit.kind == "line":  # the chord of the new ends (residuals are not needed any more)
                pieces[i] = Piece(Fit("line", {"start": sup[0], "end": sup[-1]}, fit.residuals), sup)
            elif fit.kind == "arc":
                f = arc_fit(sup)
                if f is not None:
                    pieces[i] = Piece(f, sup)
            elif fit.kind == "bspline":
                q = dict(fit.params)
                c = np.array(q["control_points"], dtype=np.float64)
                c[0 if side == 0 else -1] = pnt  # clamped ends: the end control point is the end
                q["control_points"] = c
                pieces[i] = Piece(fit._replace(params=q), sup)


def _line_paths(v: np.ndarray, idx: np.ndarray, starts: np.ndarray, lens: np.ndarray, tol: float,
                mx: float) -> np.ndarray:
    """Which open paths (path i: ``idx[starts[i] : starts[i] + lens[i]]``) fit their chord
    within tolerance (the line test of :func:`nervecore.fitting.path_pieces`, vectorised over
    all paths)."""
    if len(lens) == 0:
        return np.zeros(0, dtype=bool)
    a = v[idx[starts]]
    b = v[idx[starts + lens - 1]]
    seg = np.repeat(np.arange(len(lens)), lens)
    d = (b - a)[seg]
    P = v[idx] - a[seg]
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.einsum("ij,ij->i", P, d) / np.where(L2 > 0, L2, 1.0)
    r = P - np.minimum(np.maximum(t, 0.0), 1.0)[:, None] * d
    r2 = np.einsum("ij,ij->i", r, r)
    mean2 = np.add.reduceat(r2, starts) / lens
    big2 = np.maximum.reduceat(r2, starts)
    open_ = np.einsum("ij,ij->i", b - a, b - a) > 0
    return open_ & (lens >= 2) & (mean2 <= tol * tol) & (big2 <= mx * mx)


def extract_curves(pwl: PWL, resolution: int, **options) -> List[Curve]:
    """Parametric curves of a (refined) PWL graph, in the graph's frame.

    ``options`` override :data:`nervecore.fitting.FIT_DEFAULTS` (tolerances in units of the
    cube edge ``l = 2 / resolution``), plus ``merge_junctions`` (default True),
    ``snap_corners`` (default True: :mod:`nervecore.fitting.line_corners`) and ``line_axes``
    (default True: the ends of long lines onto their vertices' least-squares axis,
    :mod:`nervecore.fitting.line_refit`). Isolated
    vertices give no curve. Never raises on a valid :class:`PWL`.
    """
    if not isinstance(pwl, PWL):
        raise TypeError(f"extract_curves expects a PWL, got {type(pwl).__name__}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    merge = bool(options.pop("merge_junctions", True))
    snap = bool(options.pop("snap_corners", True))
    axes = bool(options.pop("line_axes", True))
    o = FitOptions.build(int(resolution), options)
    deg = pwl.degrees()
    pieces: List[Piece] = []
    ends: List[List[int]] = []
    paths = pwl.paths()
    lens = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    idx = np.concatenate(paths) if paths else np.zeros(0, dtype=np.int64)
    starts = np.cumsum(lens) - lens
    v = pwl.vertices
    if o.split and paths:  # fit to junctions moved where their curves meet
        v = junction_points_flat(v, deg, idx, starts, lens, o.l)
    is_line = _line_paths(v, idx, starts, lens, o.fit_tol_len, o.fit_max_len)
    for path, line in zip(paths, is_line.tolist()):
        closed = len(path) > 2 and path[0] == path[-1] and deg[path[0]] == 2
        if len(path) <= 3 and path[0] == path[-1] and not closed:
            continue  # a self-loop or a doubled edge back to its junction: no curve
        pts = v[path]
        if line:  # most paths: one line, found for all paths at once below
            got = [Piece(Fit("line", {"start": pts[0], "end": pts[-1]}, np.zeros(len(pts))), pts)]
        else:
            got = pieces_of_path(pts, closed, o)
        for n, p in enumerate(got):
            va = int(path[0]) if n == 0 and not closed and deg[path[0]] > 2 else -1
            vb = int(path[-1]) if n == len(got) - 1 and not closed and deg[path[-1]] > 2 else -1
            pieces.append(p)
            ends.append([va, vb])
    if merge and o.split:
        pieces = _merge_at_junctions(pieces, ends, o)
    if snap and o.split:
        pieces = snap_line_corners(pieces, o)
    if axes and o.split:
        pieces = refit_line_ends(pieces, o)
    return [piece_curve(p) for p in pieces]
