"""General multigraph versions of refine's graph kernels, kept as references for the tests.

The package runs its steps on :class:`nervecore.refine.SimpleGraph` only (built by the
clean-up), where walks follow neighbour-id sums and the paths between junctions come from
pointer doubling. These are the plain forms on any graph, from sorted adjacency lists and
the whole path decomposition; on simple graphs the package must give the same, bit for bit.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from nervecore.refine import SimpleGraph


def adjacency(vertices: np.ndarray, edges: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degrees and CSR neighbour lists (indptr, indices) of any graph."""
    deg = np.bincount(edges.ravel(), minlength=len(vertices))
    ptr = np.concatenate([[0], deg.cumsum()])
    return deg, ptr, edges.ravel()[edges.ravel().argsort(kind="stable") ^ 1]


def chain_back(vertices: np.ndarray, edges: np.ndarray, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Walks from each degree-1 vertex through degree-2 vertices: the ends, where each walk
    stopped and its tail (rows padded with -1). A walk takes the first neighbour it did not
    come from and stops after ``steps`` edges, at a vertex of degree != 2, or where it
    cannot go on (no such neighbour, or back at its end)."""
    deg, ptr, nbr = adjacency(vertices, edges)
    ends = (deg == 1).nonzero()[0]
    tails = np.full((len(ends), max(steps, 0) + 1), -1, dtype=np.int64)
    tails[:, 0] = ends
    cur, prev = ends.copy(), np.full(len(ends), -1, dtype=np.int64)
    live = np.arange(len(ends))
    for s in range(1, steps + 1):
        if len(live) == 0:
            break
        c, p = cur[live], prev[live]
        n0 = nbr[ptr[c]]
        n1 = nbr[ptr[c] + deg[c] - 1]  # the second neighbour (the first again at degree 1)
        nxt = np.where(n0 != p, n0, np.where(n1 != p, n1, -1))
        go = (nxt >= 0) & (nxt != ends[live])
        live, nxt = live[go], nxt[go]
        prev[live] = cur[live]
        cur[live] = nxt
        tails[live, s] = nxt
        live = live[deg[nxt] == 2]
    return ends, cur, tails


def hook_ends(vertices: np.ndarray, edges: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The degree-1 vertices v whose neighbour u has degree 2, with u and u's other neighbour w
    (what ``trim_hooks`` measures its angle on), from the adjacency lists."""
    deg, ptr, nbr = adjacency(vertices, edges)
    ends = (deg == 1).nonzero()[0]
    u = nbr[ptr[ends]]
    ok = deg[u] == 2
    ends, u = ends[ok], u[ok]
    two = nbr[ptr[u][:, None] + np.arange(2)]
    w = np.where(two[:, 0] == ends, two[:, 1], two[:, 0])
    return ends, u, w


def junction_paths(vertices: np.ndarray, edges: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The paths between junctions from the whole path decomposition, numbered as
    :meth:`SimpleGraph.junction_paths` numbers them."""
    g = SimpleGraph(vertices, edges)
    deg = g.degrees()
    label, n_paths, end_v, _ = g.path_summary()
    e0, e1 = end_v[:, 0], end_v[:, 1]
    cand = ((e0 >= 0) & (deg[e0] > 2) & (deg[e1] > 2)).nonzero()[0]  # loops (-1) masked off
    renum = np.full(n_paths, len(cand), dtype=np.int64)
    renum[cand] = np.arange(len(cand))
    return renum[label], end_v[cand]
