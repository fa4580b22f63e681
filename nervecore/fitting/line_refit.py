"""Lines on their vertices' axis: the ends of long line pieces move onto the least-squares line.

A line piece is the chord between its end vertices, and an end vertex is where a line's
trouble collects: a junction estimate, or the first vertex of a small fillet the line took in
(a fillet bowing less than ``fit_max`` from the chord cannot be cut off: its piece would be
shorter than ``min_piece``). The chord then tilts by up to ``fit_max`` at that end, for the
whole length of the line. A long line piece's interior vertices fix its axis far better (on
the ABC dev set's network grids, 00004527's 1.9-long edges sat 0.03-0.05 off their GT lines).

So every end point of a long line piece (:data:`MIN_INTERIOR` interior vertices or more)
moves onto its axis (the principal axis of the interior vertices): to the point nearest to
the axes of all long lines ending there, the old point deciding what they leave open. The
other pieces ending at that point are refitted through the moved point - an arc refitted, a
short line's chord, a B-spline's end control point moved - so curves ending together still
share their end exactly. A point does not move

- where two long lines ending there cross at more than ``MIN_ANGLE`` (a corner:
  :mod:`nervecore.fitting.line_corners` moved it already, or refused to);
- where it lies on another curve running through it (a T junction: the point must stay on
  the through curve), or where one of the pieces ending there carries such a T junction
  (moving or refitting it would leave the T's end off it);
- by more than :data:`MAX_SHIFT` cubes, or where a moved or refitted curve would miss one of
  its vertices by more than ``fit_max`` (such moves are dropped until every curve fits).
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

from .arcs import arc_fit
from .fit import Fit, Piece
from .line_corners import MIN_ANGLE, MIN_INTERIOR, nearest_moves, principal_lines
from .lines import line_fit
from .nearest import closest_on_fit
from .options import FitOptions

__all__ = ["refit_line_ends", "distance_to_fit", "MAX_SHIFT", "ON_CURVE"]

#: largest move of an end point, in cube edges l
MAX_SHIFT = 1.0
#: a point this close to a curve (in l) lies on it (a T junction's end was snapped onto its
#: through curve exactly; floating point leaves ~1e-15)
ON_CURVE = 1e-6

Key = Tuple[float, ...]


def distance_to_fit(fit: Fit, p: np.ndarray) -> Optional[float]:
    """Distance from p (3,) to a line (as a segment), arc or circle fit; None for B-splines."""
    kind, q = fit.kind, fit.params
    if kind == "circle":
        c, n = np.asarray(q["center"], np.float64), np.asarray(q["normal"], np.float64)
        w = np.asarray(p, np.float64) - c
        h = float(w @ n)
        rho = math.sqrt(max(float(w @ w) - h * h, 0.0))
        return math.hypot(h, rho - float(q["radius"]))
    if kind in ("line", "arc"):
        on = closest_on_fit(fit, p)
        return float(np.linalg.norm(on - p))
    return None


def _through_curves(keys: List[Key], ends: Dict[Key, List[int]], pieces: List[Piece], l: float) -> Dict[Key, List[int]]:
    """For each end point, the pieces not ending there that run through it (within
    :data:`ON_CURVE` l): a T junction's through curve, whose end was snapped onto it."""
    owner = np.repeat(np.arange(len(pieces)), [len(p.points) for p in pieces])
    tree = cKDTree(np.concatenate([p.points for p in pieces]))
    near = tree.query_ball_point(np.array(keys), 1.5 * l)
    out: Dict[Key, List[int]] = {}
    for key, rows in zip(keys, near):
        cand = {int(owner[k]) for k in rows} - set(ends[key])
        hit = []
        for i in sorted(cand):
            d = distance_to_fit(pieces[i].fit, np.array(key))
            if d is not None and d <= ON_CURVE * l:
                hit.append(i)
        if hit:
            out[key] = hit
    return out


def _refit(piece: Piece, moves: Dict[Key, np.ndarray], mx: float) -> Optional[Piece]:
    """The piece with its end points moved (``moves``: old end -> new end), refitted; None
    when it no longer fits its vertices within ``mx``. Unmoved pieces come back as they are."""
    fit, sup = piece
    a, b = tuple(sup[0].tolist()), tuple(sup[-1].tolist())
    if a not in moves and b not in moves:
        return piece
    sup = sup.copy()
    if a in moves:
        sup[0] = moves[a]
    if b in moves:
        sup[-1] = moves[b]
    if fit.kind == "line":
        f = line_fit(sup)
        return Piece(f, sup) if float(f.residuals.max()) <= mx else None
    if fit.kind == "arc":
        f = arc_fit(sup, np.inf, mx)
        return Piece(f, sup) if f is not None and f.kind == "arc" else None
    if fit.kind == "bspline":
        q = dict(fit.params)
        c = np.array(q["control_points"], dtype=np.float64)
        if a in moves:
            c[0] = moves[a]  # clamped ends: the end control point is the end
        if b in moves:
            c[-1] = moves[b]
        q["control_points"] = c
        return Piece(fit._replace(params=q), sup)
    return None  # circles have no ends to move


def refit_line_ends(pieces: List[Piece], o: FitOptions) -> List[Piece]:
    """The pieces with the ends of long line pieces moved onto their axes, as the module
    docstring says (a new list; pieces are new where they changed)."""
    ends: Dict[Key, List[int]] = {}
    for i, p in enumerate(pieces):
        ends.setdefault(tuple(p.points[0].tolist()), []).append(i)
        if p.fit.kind != "circle":
            ends.setdefault(tuple(p.points[-1].tolist()), []).append(i)
    long_lines = [i for i, p in enumerate(pieces) if p.fit.kind == "line" and len(p.points) - 2 >= MIN_INTERIOR]
    if not long_lines:
        return list(pieces)
    centres, dirs = principal_lines([pieces[i].points[1:-1] for i in long_lines])
    row = {i: k for k, i in enumerate(long_lines)}
    through = _through_curves(list(ends), ends, pieces, o.l)
    # A T junction follows its through curve when that is one line or arc (and, in turn, the
    # T junctions on the pieces ending there follow those); otherwise the through curve stays.
    follow: Dict[Key, int] = {}
    frozen = set()
    for key, hit in through.items():
        if len(hit) == 1 and pieces[hit[0]].fit.kind in ("line", "arc"):
            follow[key] = hit[0]
        else:
            frozen.update(hit)
    cos_min = math.cos(math.radians(MIN_ANGLE))
    keys: List[Key] = []
    members: List[List[int]] = []
    for key, group in ends.items():
        rows = [row[i] for i in group if i in row]
        if not rows or key in through or any(pieces[i].fit.kind == "circle" or i in frozen for i in group):
            continue
        d = dirs[rows]
        if len(rows) >= 2 and (np.abs(d @ d.T) < cos_min).any():
            continue  # a corner of crossing lines: line_corners' business
        keys.append(key)
        members.append(rows)
    moves = nearest_moves(centres, dirs, keys, members, MAX_SHIFT * o.l)
    if not moves:
        return list(pieces)
    mx = o.fit_max_len

    def sources(k: Key, seen: set) -> set:
        """The moves that moved T end ``k`` (through its through curve's ends, recursively)."""
        q = pieces[follow[k]].points
        got = set()
        for x in (tuple(q[0].tolist()), tuple(q[-1].tolist())):
            if x in moves:
                got.add(x)
            elif x in follow and x not in seen:
                seen.add(x)
                got |= sources(x, seen)
        return got

    while True:  # every pass drops at least one move or ends: terminates
        t_moves: Dict[Key, np.ndarray] = {}
        for _ in range(len(follow) + 1):  # T ends follow their moved through curves
            out = _refit_all(pieces, ends, {**moves, **t_moves}, mx)
            nxt = {}
            for key, t in follow.items():
                if out.get(t) is not None:
                    p = closest_on_fit(out[t].fit, np.array(key))
                    if p is not None and np.all(np.isfinite(p)) and tuple(p.tolist()) != key:
                        nxt[key] = p
            settled = nxt.keys() == t_moves.keys() and all(np.array_equal(nxt[k], t_moves[k]) for k in nxt)
            t_moves = nxt
            if settled:
                break
        else:  # a cycle of T junctions that does not settle: its moves are dropped
            out = {i: None for i in out}
        bad = set()
        for i, got in out.items():
            if got is None:
                for k in (tuple(pieces[i].points[0].tolist()), tuple(pieces[i].points[-1].tolist())):
                    if k in moves:
                        bad.add(k)
                    elif k in t_moves:
                        bad |= sources(k, {k})
        if not bad and any(got is None for got in out.values()):
            bad = set(moves)  # a failure no move can be blamed for: make none
        if not bad:
            break
        for k in bad:
            del moves[k]
    result = list(pieces)
    for i, p in out.items():
        result[i] = p
    return result


def _refit_all(pieces: List[Piece], ends: Dict[Key, List[int]], moves: Dict[Key, np.ndarray],
               mx: float) -> Dict[int, Optional[Piece]]:
    """:func:`_refit` of every piece with an end in ``moves`` (None where one no longer fits)."""
    touched = sorted({i for k in moves for i in ends[k]})
    return {i: _refit(pieces[i], moves, mx) for i in touched}
