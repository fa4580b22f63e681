"""Where curves meet: junction positions re-estimated from the paths around them.

A cube that holds a junction holds one point for all the curves through it (the mean of their
samples in the cube), so the junction's PWL vertex lies off every one of them - up to half a
cube towards the inside of the corner they make. Curves pinned to that vertex tilt (a line)
or bend (an arc) to pass through it. The point where the incident curves meet is better
estimated from the vertices near it: the nearest ``SIDE_VERTICES`` interior vertices of each
incident path give a line (through their mean, along their chord), and the point nearest to
all those lines replaces the vertex for fitting. A pull towards the vertex keeps directions
the lines leave open (two collinear paths through a T) at the vertex's coordinate, and a
point that would move more than ``MAX_SHIFT`` cubes is not trusted (the vertex stays).
"""

from __future__ import annotations

from typing import List

import numpy as np

__all__ = ["junction_points", "junction_points_flat", "SIDE_VERTICES", "PULL", "MAX_SHIFT"]

#: interior vertices of each incident path used for its line, nearest to the junction first
#: (4 cubes: long enough to average point noise, short enough for the curvature of a fillet)
SIDE_VERTICES = 4
#: weight of the pull towards the vertex, per incident line (each line has weight 1)
PULL = 0.1
#: largest move of a junction, in units of l (a junction stays near its cube)
MAX_SHIFT = 1.0


def junction_points(v: np.ndarray, paths: List[np.ndarray], deg: np.ndarray, l: float) -> np.ndarray:
    """A copy of the vertex array ``v`` with every junction (degree > 2) that has at least two
    incident paths with two or more interior vertices moved to their meeting point.

    ``paths`` are the graph's paths (:meth:`nervecore.pwl.PWL.paths`), ``deg`` its vertex
    degrees, ``l`` the cube edge."""
    if not paths:
        return np.array(v, dtype=np.float64, copy=True)
    lens = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    idx = np.concatenate(paths)
    return junction_points_flat(v, deg, idx, np.cumsum(lens) - lens, lens, l)


def junction_points_flat(v: np.ndarray, deg: np.ndarray, idx: np.ndarray, starts: np.ndarray,
                         lens: np.ndarray, l: float) -> np.ndarray:
    """:func:`junction_points` with the paths given flat: path i is
    ``idx[starts[i] : starts[i] + lens[i]]``. Vectorised over all paths and junctions."""
    out = np.array(v, dtype=np.float64, copy=True)
    K = SIDE_VERTICES
    first, last = idx[starts], idx[starts + lens - 1]
    n_in = np.minimum(lens - 2, K)  # interior vertices a side can use
    # (a loop of degree-2 vertices has no junction: deg > 2 leaves it out)
    at_start = np.flatnonzero((n_in >= 2) & (deg[first] > 2))
    at_end = np.flatnonzero((n_in >= 2) & (deg[last] > 2))
    if len(at_start) + len(at_end) < 2:
        return out
    # side s: vertices idx[near[s] + step[s] * k], k < count[s], nearest the junction first
    near = np.concatenate([starts[at_start] + 1, starts[at_end] + lens[at_end] - 2])
    step = np.concatenate([np.ones(len(at_start), np.int64), -np.ones(len(at_end), np.int64)])
    count = np.concatenate([n_in[at_start], n_in[at_end]])
    junction = np.concatenate([first[at_start], last[at_end]])
    k = np.minimum(np.arange(K)[None, :], count[:, None] - 1)  # short sides repeat their last
    side = v[idx[near[:, None] + step[:, None] * k]]  # (S, K, 3)
    far = side[:, K - 1]
    mean = (side.sum(axis=1) - (K - count)[:, None] * far) / count[:, None]
    d = far - side[:, 0]
    norm = np.sqrt(np.einsum("si,si->s", d, d))
    ok = norm > 0
    d = d[ok] / norm[ok, None]
    mean, junction = mean[ok], junction[ok]
    if len(junction) < 2:
        return out
    # side line: (I - d d^T) x = (I - d d^T) mean; per junction, sum over its sides
    dm = np.einsum("si,si->s", d, mean)
    terms = np.concatenate([d[:, [0, 1, 2, 0, 0, 1]] * d[:, [0, 1, 2, 1, 2, 2]],
                            mean - d * dm[:, None]], axis=1)  # (S, 9)
    order = np.argsort(junction, kind="stable")
    js = junction[order]
    head = np.flatnonzero(np.concatenate([[True], js[1:] != js[:-1]]))
    lines = np.empty_like(head)
    lines[:-1] = head[1:] - head[:-1]
    lines[-1] = len(js) - head[-1]
    take = lines >= 2
    if not take.any():
        return out
    sums = np.add.reduceat(terms[order], head, axis=0)[take]
    js, lines = js[head][take], lines[take]
    x0 = v[js]
    # A = (lines + pull) I - sum d d^T (symmetric), b = sum (mean - d (d.mean)) + pull x0
    diag = (1.0 + PULL) * lines
    a00, a11, a22 = diag - sums[:, 0], diag - sums[:, 1], diag - sums[:, 2]
    a01, a02, a12 = -sums[:, 3], -sums[:, 4], -sums[:, 5]
    b = sums[:, 6:9] + (PULL * lines)[:, None] * x0
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02  # > 0: A is positive definite (pull > 0)
    x = np.stack([c00 * b[:, 0] + c01 * b[:, 1] + c02 * b[:, 2],
                  c01 * b[:, 0] + c11 * b[:, 1] + c12 * b[:, 2],
                  c02 * b[:, 0] + c12 * b[:, 1] + c22 * b[:, 2]], axis=1) / det[:, None]
    shift = x - x0
    s2 = np.einsum("ji,ji->j", shift, shift)
    # moves below 1e-6 l are rounding (a vertex already where its lines meet): keep it exact
    trust = (s2 <= (MAX_SHIFT * l) ** 2) & (s2 > (1e-6 * l) ** 2)  # (NaN fails both)
    out[js[trust]] = x[trust]
    return out
