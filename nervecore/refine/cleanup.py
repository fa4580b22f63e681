"""Clean-up steps: the simple graph refine works on, and small cycles contracted."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from ..grid import PWL, cube_size
from .graph import SimpleGraph, public_result, row_norms, simple_edges, unique_ints
from .options import DEFAULTS

__all__ = ["clean", "clean_graph", "collapse_small_cycles", "collapse_cycles", "on_short_cycle", "components"]

# A fixed oblique direction to sort vertices along (no grid plane or diagonal is orthogonal to it).
_OBLIQUE = np.array([0.5773502691896258, 0.5773502691896257, 0.5773502691896259]) + [1e-3, -2e-3, 1e-3]


def clean_graph(pwl: PWL, merge_len: float) -> SimpleGraph:
    """The :class:`SimpleGraph` of ``pwl``: coincident vertices (within ``merge_len`` of a
    neighbour in a sort along a fixed oblique axis: exact duplicates always) merged, self-loops,
    duplicate edges and isolated vertices dropped."""
    v, e = pwl.vertices, pwl.edges
    if len(v) > 1 and merge_len > 0:
        # Sort along a fixed oblique direction; coincident vertices have (nearly) equal keys,
        # so checking sorted neighbours finds them without a KD-tree (several times faster).
        order = (v @ _OBLIQUE).argsort(kind="stable")
        w = v.take(order, axis=0)
        same = row_norms(np.diff(w, axis=0)) <= merge_len
        if same.any():
            cluster = np.concatenate([[0], (~same).cumsum()])  # runs of linked neighbours
            head = np.concatenate([[True], ~same]).nonzero()[0]
            rep = np.empty(len(v), dtype=np.int64)
            rep[order] = order[head[cluster]]
            e = rep[e]
    return SimpleGraph.compact(v, simple_edges(e))


def clean(pwl: PWL, resolution: int, merge_tol: float = DEFAULTS["merge_tol"]) -> PWL:
    """Merge coincident vertices (within ``merge_tol * l`` of a neighbour in a sort along a
    fixed oblique axis: exact duplicates always), drop self-loops, duplicate edges and
    isolated vertices."""
    return clean_graph(pwl, merge_tol * cube_size(resolution)).to_pwl()


def components(k: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected components of nodes 0..k-1 joined by edges (a, b): each node's label is the
    smallest node of its component.

    Vectorised label propagation (with pointer jumping) instead of scipy's csgraph, whose
    set-up costs far more than these few small clusters. After t passes a node's label is
    at most the smallest node within t edges, and labels only ever name nodes of their own
    component, so k passes reach the fixed point (in practice two or three).
    """
    lab = np.arange(k)
    for _ in range(k + 1):
        low = np.minimum(lab[a], lab[b])
        new = lab.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]  # pointer jumping: a label's own label is no larger and in the same component
        if np.array_equal(new, lab):
            break
        lab = new
    return lab


def on_short_cycle(n: int, e: np.ndarray) -> np.ndarray:
    """Which edges (u, w) of a simple graph lie on a triangle or a square.

    Enumerates the pairs (x, y) with x ~ u, y ~ w, x != w, y != u: x == y closes a triangle,
    an edge x ~ y a square. Vectorised; graphs too dense for that (more than 2e6 pairs) use
    walk counts instead: (A^2)_uw > 0, or (A^3)_uw above the deg(u) + deg(w) - 1
    back-and-forth walks.
    """
    # Neighbour lists (their order does not matter here: only which pairs exist).
    flat = e.ravel()
    deg = np.bincount(flat, minlength=n)
    ptr = deg.cumsum() - deg
    nbr = flat[flat.argsort(kind="stable") ^ 1]
    u, w = e[:, 0], e[:, 1]
    pairs = deg[u] * deg[w]
    total = int(pairs.sum())
    if total > 2_000_000:
        a = csr_matrix((np.ones(len(e)), (u, w)), shape=(n, n))
        a = a + a.T
        a2 = a @ a
        a3 = a2 @ a
        return (np.asarray(a2[u, w]).ravel() > 0) | (np.asarray(a3[u, w]).ravel() - (deg[u] + deg[w] - 1) > 0)
    eid = np.repeat(np.arange(len(e)), pairs)
    k = np.arange(total) - np.repeat(pairs.cumsum() - pairs, pairs)
    cw = deg[w][eid]
    kx, ky = np.divmod(k, cw)
    x = nbr[ptr[u][eid] + kx]
    y = nbr[ptr[w][eid] + ky]
    valid = (x != w[eid]) & (y != u[eid])
    tri = valid & (x == y)
    keys = np.sort(np.minimum(u, w) * n + np.maximum(u, w))
    q = np.minimum(x, y) * n + np.maximum(x, y)
    pos = np.minimum(keys.searchsorted(q), max(len(keys) - 1, 0))  # searchsorted is >= 0
    sq = valid & (x != y) & (keys[pos] == q)
    return np.bincount(eid[tri | sq], minlength=len(e)) > 0


def collapse_cycles(g: SimpleGraph, radius_len: float) -> SimpleGraph:
    """:func:`collapse_small_cycles` on a simple graph, ``radius_len`` in grid units; ``g``
    itself when nothing is contracted."""
    n, e_all = g.num_vertices, g.edges
    if len(e_all) < 3:
        return g
    # A short cycle is a component of its own (all degree 2: a loop smaller than a cube,
    # left alone) or passes through a junction and lies within two edges of it: count walks
    # on that neighbourhood only (a few percent of a grid's graph).
    near = g.degrees() >= 3
    if not near.any():
        return g
    # Every short cycle among the edges `e` below passes through a junction of g (an
    # all-degree-2 cycle is a component without one, so none of its vertices is near), and
    # is one of g (a subgraph's cycle): with none through a junction, `on` is all False.
    if not g.junction_on_short_cycle():
        return g
    a, b = e_all[:, 0], e_all[:, 1]
    for _ in range(2):  # two hops: the far end of every edge with a near end
        hit = near.copy()
        hit[b[near[a]]] = True
        hit[a[near[b]]] = True
        near = hit
    e = e_all.compress(near[a] & near[b], axis=0)
    if len(e) < 3:
        return g
    on = on_short_cycle(n, e)
    if not on.any():
        return g
    # Clusters: the components of the short-cycle edges, each as its sorted vertex ids (they
    # are disjoint, so the order they are taken in does not matter).
    cu, cw = e[on, 0], e[on, 1]
    nodes = unique_ints(np.concatenate([cu, cw]))
    lab = components(len(nodes), nodes.searchsorted(cu), nodes.searchsorted(cw))
    order = lab.argsort(kind="stable")
    members, lab = nodes[order], lab[order]
    cut = np.concatenate([[0], np.diff(lab).nonzero()[0] + 1, [len(lab)]]).tolist()
    clusters = [members[i:j] for i, j in zip(cut, cut[1:])]
    v = g.vertices.copy()
    rep = np.arange(n)
    drop = np.zeros(len(e_all), dtype=bool)
    mark = np.zeros(n, dtype=bool)
    changed = False
    for idx in clusters:
        centre = v[idx].mean(axis=0)
        if np.max(row_norms(v[idx] - centre)) > radius_len:
            continue
        mark[idx] = True
        inner = mark[a] & mark[b]
        external = int(np.count_nonzero(mark[a] != mark[b]))
        mark[idx] = False
        if external <= 1:
            # A small loop with at most one tail is a small closed feature (a hole of about a
            # cube), not the clutter where curves meet: keep its outer loop, drop its chords.
            chords = _chords_off_longest_cycle(e_all, inner.nonzero()[0])
            if chords is not None:
                if len(chords):
                    drop[chords] = True
                    changed = True
                continue
        rep[idx] = idx[0]
        v[idx[0]] = centre
        changed = True
    if not changed:
        return g
    return SimpleGraph.compact(v, simple_edges(rep[e_all[~drop]]), validate=True)  # centroids: see PWL's checks


#: Clusters up to this many vertices are searched for their longest cycle (a 2x2x2 block of
#: cubes holds at most 8 cube points; the search is exponential in the worst case).
_LOOP_SEARCH_MAX = 10


def _chords_off_longest_cycle(edges: np.ndarray, inner: np.ndarray):
    """Of the edges ``edges[inner]`` of one small cluster, the ids of those off its longest
    simple cycle (an array, empty when the cluster is a cycle); None when the cluster is
    too big to search or has no cycle. Depth-first search from each vertex, ties broken by
    the first cycle found (vertex ids ascending), so the result is deterministic."""
    sub = edges[inner]
    verts = sorted(set(sub.ravel().tolist()))
    if len(verts) > _LOOP_SEARCH_MAX:
        return None
    nbr = {x: [] for x in verts}
    for x, y in sub.tolist():
        nbr[x].append(y)
        nbr[y].append(x)
    for x in nbr:
        nbr[x].sort()
    best: list = []

    def walk(path, seen):
        nonlocal best
        here = path[-1]
        for y in nbr[here]:
            if y == path[0] and len(path) >= 3 and len(path) > len(best):
                best = list(path)
            elif y not in seen and y > path[0]:  # each cycle from its smallest vertex
                seen.add(y)
                path.append(y)
                walk(path, seen)
                path.pop()
                seen.discard(y)

    for x in verts:
        walk([x], {x})
    if not best:
        return None
    on_loop = {frozenset((best[i], best[(i + 1) % len(best)])) for i in range(len(best))}
    off = [k for k, (x, y) in zip(inner.tolist(), sub.tolist()) if frozenset((x, y)) not in on_loop]
    return np.asarray(off, dtype=np.int64)


def collapse_small_cycles(pwl: PWL, resolution: int, cycle_radius: float = DEFAULTS["cycle_radius"]) -> PWL:
    """Contract triangles and squares lying in one 2x2x2 block of cubes to a single vertex.

    Edges on a triangle or a square are found by :func:`on_short_cycle` (only once
    :meth:`SimpleGraph.junction_on_short_cycle` says there is one to find). Clusters of such
    edges whose vertices all lie within ``cycle_radius * l`` of their centroid become one
    vertex at that centroid; larger clusters (parallel double tracks) are left to
    :func:`merge_multipaths`. A cluster joined to the rest of the graph by at most one edge is
    a small closed feature (a hole of about a cube, drawn with a stray chord or a wrong link),
    not the clutter where curves meet: its longest cycle stays and only its chords go.
    ``pwl`` is first made simple (:meth:`SimpleGraph.from_pwl`).
    """
    g = SimpleGraph.from_pwl(pwl)
    return public_result(pwl, g, collapse_cycles(g, cycle_radius * cube_size(resolution)))
