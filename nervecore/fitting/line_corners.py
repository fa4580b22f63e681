"""Line corners from whole lines: where line pieces end together, the shared end moves to the
point nearest to all their least-squares lines.

A line piece is the chord between its end vertices, and those come from corner and junction
cubes, whose points lie off the curves (:mod:`nervecore.fitting.meeting_points` re-estimates
junctions from the 4 vertices of each side nearest to them, and keeps part of the vertex's own
position). A whole line piece - often 10-30 cubes of a straight edge - fixes its direction far
better: at every end point shared by two or more line pieces and by nothing else, at least two
of which cross at more than :data:`MIN_ANGLE`, the point moves to the least-squares point
nearest to all their lines (each the principal axis of its interior vertices). Free ends and
ends on a curve running through them (a T junction) stay. A move of more than :data:`MAX_SHIFT` cubes, or one
that would leave a line farther than ``fit_max`` from any of its vertices, is not made, so
every curve still fits its vertices and curves ending together still share their end exactly.
"""

from __future__ import annotations

from typing import Dict, List, Tuple

import numpy as np

from .fit import Piece
from .lines import line_fit
from .options import FitOptions

__all__ = ["snap_line_corners", "principal_line", "principal_lines", "nearest_point_to_lines", "nearest_moves", "MIN_ANGLE", "MAX_SHIFT",
           "MIN_INTERIOR"]

#: two lines must cross at more than this (degrees) to fix a corner
MIN_ANGLE = 20.0
#: largest move of an end point, in cube edges l
MAX_SHIFT = 1.0
#: interior vertices a line piece needs for its own direction (fewer: its ends stay)
MIN_INTERIOR = 3


def principal_line(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(centroid (3,), unit direction (3,)) of the least-squares line through (n >= 2, 3) points."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[0]


def principal_lines(point_sets: List[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`principal_line` of many point sets at once: centroids (m, 3) and unit directions
    (m, 3), from the eigenvectors of the stacked 3x3 scatter matrices (one ``eigh`` call: a
    part has hundreds of line pieces)."""
    lens = np.fromiter(map(len, point_sets), dtype=np.int64, count=len(point_sets))
    pts = np.concatenate(point_sets)
    starts = np.cumsum(lens) - lens
    centres = np.add.reduceat(pts, starts, axis=0) / lens[:, None]
    rel = pts - np.repeat(centres, lens, axis=0)
    scatter = np.add.reduceat(rel[:, :, None] * rel[:, None, :], starts, axis=0)
    return centres, np.linalg.eigh(scatter)[1][:, :, -1]


def nearest_point_to_lines(centres: np.ndarray, directions: np.ndarray, prior: np.ndarray,
                           prior_weight: float = 1e-6) -> np.ndarray:
    """The point (3,) minimising the summed squared distances to the lines (centre, unit
    direction) (m, 3) each, plus ``prior_weight`` times its squared distance to ``prior``
    (which only decides directions no line constrains)."""
    a = prior_weight * np.eye(3)
    b = prior_weight * np.asarray(prior, dtype=np.float64)
    for c, d in zip(centres, directions):
        p = np.eye(3) - np.outer(d, d)
        a += p
        b += p @ c
    return np.linalg.solve(a, b)


def snap_line_corners(pieces: List[Piece], o: FitOptions) -> List[Piece]:
    """The pieces with the ends of their line pieces moved as the module docstring says (other
    pieces unchanged; the list is new, the pieces are new where they changed)."""
    ends: Dict[Tuple[float, ...], List[int]] = {}  # end point -> pieces ending there
    line_ends: Dict[int, Tuple[Tuple[float, ...], Tuple[float, ...]]] = {}
    for i, p in enumerate(pieces):
        kind = p.fit.kind
        a = tuple(p.points[0].tolist())
        ends.setdefault(a, []).append(i)
        if kind != "circle":
            b = tuple(p.points[-1].tolist())
            ends.setdefault(b, []).append(i)
            if kind == "line":
                line_ends[i] = (a, b)
    long_lines = [i for i in line_ends if len(pieces[i].points) - 2 >= MIN_INTERIOR]
    if not long_lines:
        return list(pieces)
    centres, dirs = principal_lines([pieces[i].points[1:-1] for i in long_lines])
    row = {i: k for k, i in enumerate(long_lines)}
    cos_min = np.cos(np.radians(MIN_ANGLE))
    keys, members = [], []
    for key, at in ends.items():
        # two or more long line pieces and nothing else (free ends, T junctions, arcs,
        # B-splines, circles and short lines keep their points)
        if len(at) >= 2 and all(i in row for i in at):
            rows = [row[i] for i in at]
            d = dirs[rows]
            if (np.abs(d @ d.T) < cos_min).any():  # two of them cross: the point is fixed
                keys.append(key)
                members.append(rows)
    moves = nearest_moves(centres, dirs, keys, members, MAX_SHIFT * o.l)
    if not moves:
        return list(pieces)
    # Keep the fit test: a line whose new chord misses one of its vertices by more than
    # fit_max drops the moves at both its ends (repeated until every moved line fits).
    while True:
        fits, bad = {}, set()
        for i, (a, b) in line_ends.items():
            if a in moves or b in moves:
                pts = pieces[i].points.copy()
                pts[0] = moves.get(a, pts[0])
                pts[-1] = moves.get(b, pts[-1])
                f = line_fit(pts)
                if float(f.residuals.max()) > o.fit_max_len:
                    bad.update(k for k in (a, b) if k in moves)
                fits[i] = (f, pts)
        if not bad:
            break
        for k in bad:
            del moves[k]
    out = list(pieces)
    for i, (f, pts) in fits.items():
        out[i] = Piece(f, pts)
    return out


def nearest_moves(centres: np.ndarray, dirs: np.ndarray, keys: List[Tuple[float, ...]], members: List[List[int]],
                  limit: float) -> Dict[Tuple[float, ...], np.ndarray]:
    """End point -> its new position, the point nearest to its group of lines (``members[g]``:
    rows of ``centres`` and ``dirs``, the old point as the prior), for the points that move
    by more than 0 and at most ``limit``."""
    if not keys:
        return {}
    new = _nearest_points(centres, dirs, members, np.array(keys))
    shift = np.linalg.norm(new - np.array(keys), axis=1)
    return {k: x for k, x, s in zip(keys, new, shift.tolist()) if 0.0 < s <= limit}


def _nearest_points(centres: np.ndarray, dirs: np.ndarray, members: List[List[int]], prior: np.ndarray,
                    prior_weight: float = 1e-6) -> np.ndarray:
    """:func:`nearest_point_to_lines` for many groups of lines at once: group g is the lines
    ``members[g]`` (rows of ``centres`` and ``dirs``); (G, 3) points."""
    lens = np.fromiter(map(len, members), dtype=np.int64, count=len(members))
    rows = np.concatenate(members)
    d, c = dirs[rows], centres[rows]
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (M, 3, 3)
    starts = np.cumsum(lens) - lens
    a = np.add.reduceat(proj, starts, axis=0) + prior_weight * np.eye(3)[None]
    b = np.add.reduceat(np.einsum("mij,mj->mi", proj, c), starts, axis=0) + prior_weight * prior
    return np.linalg.solve(a, b[:, :, None])[:, :, 0]
