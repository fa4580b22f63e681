"""Where curves meet: junction positions re-estimated from the paths around them.

A cube that holds a junction holds one point for all the curves through it (the mean of their
samples in the cube), so the junction's PWL vertex lies off every one of them - up to half a
cube towards the inside of the corner they make. Curves pinned to that vertex tilt (a line)
or bend (an arc) to pass through it. The point where the incident curves meet is better
estimated from the vertices near it: the nearest ``SIDE_VERTICES`` interior vertices of each
incident path give a line (through their mean, along their chord), and the point nearest to
all those lines, in the least-squares sense, replaces the vertex for fitting.

Each line is weighted by the inverse of its expected squared error at the junction: a noise
floor ``EPS`` plus its curvature error (a line through the first cubes of a small arc misses
the arc's end), estimated from how far its vertices bow from their chord. The vertex itself
enters as a prior of spread ``PRIOR``: directions the lines leave open (two collinear paths
through a T), or that only curved sides see, keep the vertex's coordinate. A point more than
``MAX_SHIFT`` cubes away is not trusted (the vertex stays).
"""

from __future__ import annotations

from typing import List

import numpy as np

__all__ = ["junction_points", "junction_points_flat", "SIDE_VERTICES", "EPS", "CURVE", "PRIOR", "MAX_SHIFT"]

#: interior vertices of each incident path used for its line, nearest to the junction first
#: (4 cubes: long enough to average point noise, short enough for the curvature of a fillet)
SIDE_VERTICES = 4
#: error floor of a side's line at the junction (point noise left after averaging), in l
EPS = 0.1
#: a curved side's line misses the junction by about this many times its vertices' largest
#: offset from their chord (for an arc through vertices 1..4 cubes away: 2/R against 1.125/R)
CURVE = 1.8
#: how far the vertex itself may lie from the meeting point, in l (a cube point's offset
#: towards the inside of its curves: up to about half a cube)
PRIOR = 0.3
#: largest move of a junction, in units of l (a junction stays near its cube)
MAX_SHIFT = 1.0


def junction_points(v: np.ndarray, paths: List[np.ndarray], deg: np.ndarray, l: float) -> np.ndarray:
    """A copy of the vertex array ``v`` with every junction (degree > 2) that has at least two
    incident paths with two or more interior vertices moved to their meeting point.

    ``paths`` are the graph's paths (:meth:`nervecore.grid.PWL.paths`), ``deg`` its vertex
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
    # Each side's weight: the inverse of its line's squared error at the junction, a noise
    # floor plus the curvature error (for an arc ~CURVE times its vertices' largest offset
    # from their chord), in units of l^2.
    rel = side[ok] - side[ok][:, :1]
    off = rel - np.einsum("ski,si->sk", rel, d)[:, :, None] * d[:, None, :]
    dev2 = np.einsum("ski,ski->sk", off, off).max(axis=1) / (l * l)
    wt = 1.0 / (EPS * EPS + CURVE * CURVE * dev2)
    # side line: w (I - d d^T) x = w (I - d d^T) mean; per junction, sum over its sides
    dm = np.einsum("si,si->s", d, mean)
    terms = np.concatenate([d[:, [0, 1, 2, 0, 0, 1]] * d[:, [0, 1, 2, 1, 2, 2]],
                            mean - d * dm[:, None], np.ones((len(d), 1))], axis=1) * wt[:, None]  # (S, 10)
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
    js = js[head][take]
    x0 = v[js]
    # A = (sum w + prior) I - sum w d d^T (symmetric), b = sum w (mean - d (d.mean)) + prior x0
    prior = 1.0 / (PRIOR * PRIOR)
    diag = sums[:, 9] + prior
    a00, a11, a22 = diag - sums[:, 0], diag - sums[:, 1], diag - sums[:, 2]
    a01, a02, a12 = -sums[:, 3], -sums[:, 4], -sums[:, 5]
    b = sums[:, 6:9] + prior * x0
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02  # > 0: A is positive definite (prior > 0)
    x = np.stack([c00 * b[:, 0] + c01 * b[:, 1] + c02 * b[:, 2],
                  c01 * b[:, 0] + c11 * b[:, 1] + c12 * b[:, 2],
                  c02 * b[:, 0] + c12 * b[:, 1] + c22 * b[:, 2]], axis=1) / det[:, None]
    shift = x - x0
    s2 = np.einsum("ji,ji->j", shift, shift)
    # moves below 1e-6 l are rounding (a vertex already where its lines meet): keep it exact
    trust = (s2 <= (MAX_SHIFT * l) ** 2) & (s2 > (1e-6 * l) ** 2)  # (NaN fails both)
    out[js[trust]] = x[trust]
    return out
