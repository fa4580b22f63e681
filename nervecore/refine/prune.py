"""Pruning steps: protruding paths (spurs and, for B-Reps, every free branch) removed, and
of several close paths between the same two junctions the shortest kept."""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..grid import PWL, cube_size
from .graph import SimpleGraph, group_ints, public_result, row_norms, unique_ints
from .options import DEFAULTS

__all__ = ["remove_spurs", "remove_protrusions", "merge_multipaths", "merge_paths", "closer_than", "mean_distance",
           "WALK_MAX_N_P", "Creased", "TWIN_SEPARATION"]

#: Spur limits n_p up to this are found by walks of n_p - 2 edges from the free ends
#: (``method="auto"``); longer limits by the path summary (one decomposition, not n_p moves).
WALK_MAX_N_P = 16


def remove_protrusions(g: SimpleGraph, n_p, brep: bool = False, isolated: bool = True,
                       brep_max: float = np.inf, method: str = "auto") -> SimpleGraph:
    """:func:`remove_spurs` on a simple graph; ``g`` itself when nothing is removed.

    ``method`` picks the kernel: ``"paths"`` decomposes the graph into paths
    (:meth:`SimpleGraph.path_summary`) and drops the protruding ones; ``"walks"`` (short
    spurs only: no ``brep``, an integer ``n_p`` >= 3) follows the walks from the free ends
    instead; ``"auto"`` takes walks where they apply and ``n_p <= WALK_MAX_N_P``. Both give
    the same graph (tested against each other).
    """
    deg = g.degrees()
    if g.num_edges == 0 or not (deg == 1).any():
        return g  # no dangling vertex, no protruding path
    walks_apply = not brep and isinstance(n_p, (int, np.integer)) and n_p >= 3
    if method == "auto":
        method = "walks" if walks_apply and n_p <= WALK_MAX_N_P else "paths"
    if method == "walks":
        if not walks_apply:
            raise ValueError("remove_protrusions: method='walks' needs brep=False and an integer n_p >= 3")
        return _remove_short_spurs(g, int(n_p), bool(isolated))
    if method != "paths":
        raise ValueError(f"remove_protrusions: method must be 'auto', 'walks' or 'paths', got {method!r}")
    label, n_paths, end_v, n_edges = g.path_summary()
    open_ = end_v[:, 0] >= 0
    d0 = np.where(open_, deg[np.maximum(end_v[:, 0], 0)], 2)
    d1 = np.where(open_, deg[np.maximum(end_v[:, 1], 0)], 2)
    dangling = open_ & ((d0 == 1) | (d1 == 1))
    short = n_edges + 1 < n_p
    junction = np.maximum(d0, d1) > 2
    protruding = bool(brep) & junction & (n_edges + 1 < brep_max)
    drop_path = dangling & ((short & (junction | bool(isolated))) | protruding)
    if not drop_path.any():
        return g
    return SimpleGraph.compact(g.vertices, g.edges.compress(~drop_path[label], axis=0))


def _remove_short_spurs(g: SimpleGraph, n_p: int, isolated: bool) -> SimpleGraph:
    """The ``"walks"`` kernel of :func:`remove_protrusions`.

    A protruding path has fewer than ``n_p`` vertices exactly when the walk from its
    degree-1 end (:meth:`SimpleGraph.walks`) reaches a vertex of degree != 2 within
    ``n_p - 2`` edges (in a simple graph such a walk never stops early or turns back), and
    that vertex is the path's other end: a junction (degree > 2) or, for an isolated path,
    another degree-1 vertex. The edges dropped are the ones those walks crossed, which are
    the edges of the paths the ``"paths"`` kernel drops.
    """
    deg = g.degrees()
    ends, reached, tails = g.walks(n_p - 2)
    d = deg[reached]
    drop = (d > 2) | (d == 1) if isolated else d > 2
    if not drop.any():
        return g
    rows = tails.compress(drop, axis=0)
    x, y = rows[:, :-1].ravel(), rows[:, 1:].ravel()
    step = y >= 0  # the walks' moves x -> y, each along an edge
    x, y = x[step], y[step]
    # The edges are sorted (min, max) rows: find the moves' among their keys.
    e, n = g.edges, g.num_vertices
    keep = np.ones(len(e), dtype=bool)
    keep[(e[:, 0] * n + e[:, 1]).searchsorted(np.minimum(x, y) * n + np.maximum(x, y))] = False
    return SimpleGraph.compact(g.vertices, e.compress(keep, axis=0))


def remove_spurs(pwl: PWL, resolution: int, n_p: int = DEFAULTS["n_p"], brep: bool = False,
                 isolated: bool = True, brep_max: float = np.inf) -> PWL:
    """Paper step 2: remove paths from a degree-1 vertex to a vertex of degree != 2 (through
    degree-2 vertices) with fewer than ``n_p`` vertices; with ``brep`` also the longer paths
    from a degree-1 vertex to a junction (degree > 2) with fewer than ``brep_max`` vertices
    (default: all of them, the paper's B-Rep rule). Isolated open paths with at least ``n_p``
    vertices are kept either way (a curve whose ends were lost is still a curve); shorter
    isolated paths only with ``isolated`` (refine keeps them until the gap closure had its
    chance: a piece between two gaps is a curve's middle)."""
    g = SimpleGraph.from_pwl(pwl)
    return public_result(pwl, g, remove_protrusions(g, n_p, brep, isolated, brep_max))


#: Crease evidence for the multi-path merge: given paths as polylines (each (k, 3), grid units),
#: (n,) bools - True where the path itself lies on a crease. Two close paths that both do are
#: two true curves (a counterbore's two rims a cube apart), not a double track of one.
Creased = Callable[[Sequence[np.ndarray]], np.ndarray]


#: Two close paths that both lie on creases are both kept only when at least this fraction of
#: ``delta_p`` apart (symmetric mean distance): closer, they are two tracks along one crease.
#: 0.7 chosen on the held-out split (0.5 / 0.7 / 0.8 / 0.9: parametric CD at 32768 points
#: 0.00513 / 0.00508 / 0.00509 / 0.00510; without the test 0.00516).
TWIN_SEPARATION = 0.7


def merge_paths(g: SimpleGraph, lim: float, creased: Optional[Creased] = None) -> SimpleGraph:
    """:func:`merge_multipaths` on a simple graph, ``lim`` = delta_p l in grid units; with
    ``creased`` (:data:`Creased`), a close path is kept when it and the kept path it is close
    to both lie on creases at least :data:`TWIN_SEPARATION` ``lim`` apart."""
    if g.multipaths_fixed(lim):
        return g  # this step's own output, known to be its fixed point (see below)
    deg = g.degrees()
    if g.num_edges == 0 or not (deg > 2).any():
        return g  # multi-paths need junctions
    # The candidates: paths between junctions (the same order as by the path summary); label
    # n_paths marks the other edges.
    label, end_v = g.junction_paths()
    n_paths = len(end_v)
    if n_paths == 0:
        return g
    v = g.vertices
    lo, hi = np.minimum(end_v[:, 0], end_v[:, 1]), np.maximum(end_v[:, 0], end_v[:, 1])
    inv, counts = group_ints(lo * (int(g.num_vertices) + 1) + hi)  # 1-D keys: fast grouping
    is_loop = lo == hi
    grouped = (counts[inv] > 1) & ~is_loop
    loops, multi = is_loop.nonzero()[0], grouped.nonzero()[0]
    if len(loops) == 0 and len(multi) == 0:
        return g
    # The edges (increasing index), edge lengths and sorted vertex ids of just the paths
    # compared below, all at once rather than path by path.
    need = np.zeros(n_paths + 1, dtype=bool)
    need[loops] = True
    need[multi] = True
    e_need = need[label].nonzero()[0]
    e_need = e_need[label[e_need].argsort(kind="stable")]  # by path, then edge index
    lab = label[e_need]
    ends = g.edges.take(e_need, axis=0)
    lengths_need = row_norms(v.take(ends[:, 1], axis=0) - v.take(ends[:, 0], axis=0))  # as PWL.edge_lengths
    n_v = int(g.num_vertices)
    vkey = unique_ints(np.repeat(lab, 2) * n_v + ends.ravel())
    vids = vkey % n_v
    p_need = need.nonzero()[0].tolist()
    e_cut = np.concatenate([[0], np.diff(lab).nonzero()[0] + 1, [len(lab)]]).tolist()
    v_cut = np.concatenate([[0], np.diff(vkey // n_v).nonzero()[0] + 1, [len(vkey)]]).tolist()
    length = {p: float(lengths_need[i:j].sum()) for p, i, j in zip(p_need, e_cut, e_cut[1:])}
    pts = {p: v.take(vids[i:j], axis=0) for p, i, j in zip(p_need, v_cut, v_cut[1:])}  # each path's vertices, once

    drop = np.zeros(n_paths + 1, dtype=bool)
    for p in loops.tolist():
        if np.max(row_norms(pts[p] - v[end_v[p, 0]])) < lim:
            drop[p] = True
    groups: Dict[int, List[int]] = {}
    for p, grp in zip(multi.tolist(), inv[grouped].tolist()):
        groups.setdefault(grp, []).append(p)
    crease: Dict[int, bool] = {}
    if creased is not None:
        asked = sorted({p for paths in groups.values() for p in paths})
        if asked:
            crease = dict(zip(asked, np.asarray(creased([pts[p] for p in asked]), dtype=bool).tolist()))
    for paths in groups.values():
        kept: List[int] = []
        for p in sorted(paths, key=length.__getitem__):  # shortest first (stable: ties by path)
            if any(closer_than(pts[p], pts[q], lim) and not (crease.get(p, False) and crease.get(q, False)
                                                              and mean_distance(pts[p], pts[q]) >= TWIN_SEPARATION * lim)
                   for q in kept):
                drop[p] = True
            else:
                kept.append(p)
    if not drop.any():
        return g
    out = SimpleGraph.compact(v, g.edges.compress(~drop[label], axis=0))
    # The dropped paths end at junctions; where each keeps degree > 2, the other paths stay
    # as they were (same ends, edges and vertices in the same order), so a second pass finds
    # the same groups less the dropped paths: the kept ones, which it keeps again (each was
    # compared with the same shorter kept paths), and the same far loops. It would return
    # its input, so refine's next round need not run it on this output.
    hit = end_v[drop[:n_paths]].ravel()
    if bool(np.all(deg[hit] - np.bincount(hit, minlength=len(deg))[hit] > 2)):
        out.mark_multipaths_fixed(lim)
    return out


def merge_multipaths(pwl: PWL, resolution: int, delta_p: float = DEFAULTS["delta_p"]) -> PWL:
    """Paper step 3: of several paths joining the same two endpoints (degree > 2) whose
    symmetric mean vertex distance is below ``delta_p * l``, keep the shortest. A path from
    a junction back to itself that stays within ``delta_p * l`` of it is removed as well."""
    g = SimpleGraph.from_pwl(pwl)
    return public_result(pwl, g, merge_paths(g, delta_p * cube_size(resolution)))


def closer_than(a: np.ndarray, b: np.ndarray, lim: float) -> bool:
    """``mean_distance(a, b) < lim``, without the |a| x |b| distances where a lower bound
    already reaches ``lim``.

    Each point's nearest point of the other set is at least as far as that set's bounding
    box, so half the mean distance from the larger set to the smaller set's box bounds the
    symmetric mean from below. Both are sums of a few hundred rounded terms at most (relative
    error far below 1e-12), so a bound above ``lim`` by the 1e-9 margin decides exactly what
    the full computation would; far-apart long paths are the common case it saves.
    """
    if len(a) * len(b) > 256:
        if len(a) < len(b):
            a, b = b, a
        gap = np.maximum(np.maximum(b.min(axis=0) - a, a - b.max(axis=0)), 0.0)
        bound = 0.5 * float(np.add.reduce(np.sqrt(np.add.reduce(gap * gap, axis=1)))) / len(a)
        if bound >= lim * (1.0 + 1e-9):
            return False
    return mean_distance(a, b) < lim


def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-vertex distance between two small point sets."""
    # Squared distances summed as np.linalg.norm does; the square root only of the minima
    # (monotone, so the same values), not of the whole matrix.
    d = a[:, None, :] - b[None, :, :]
    sq = np.add.reduce(d * d, axis=2)
    # np.add.reduce(x) / len(x) is what ndarray.mean computes, without its Python wrapper.
    ra, rb = np.sqrt(sq.min(axis=1)), np.sqrt(sq.min(axis=0))
    return 0.5 * float(np.add.reduce(ra) / len(ra) + np.add.reduce(rb) / len(rb))
