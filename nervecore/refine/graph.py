"""The simple graph the refine steps pass between them, and the array kernels they share.

:class:`SimpleGraph` is built once by the clean-up (:func:`nervecore.refine.cleanup.clean_graph`)
and kept so by every step: no self-loops, no repeated edges, each edge stored as a sorted
(min, max) row, the rows in increasing order. Its queries - degrees, neighbour sums, the
walks from dangling ends, the path summary, the paths between junctions - are computed once
per graph and cached on it: a step that finds nothing to do returns its input object, so the
steps after it reuse them. A graph's arrays are never changed after construction (cached
arrays are read-only), so no cache can go stale.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, Hashable, Tuple

import numpy as np
from scipy.spatial import cKDTree

from ..grid import PWL

__all__ = ["SimpleGraph", "public_result", "row_norms", "unique_ints", "group_ints", "simple_edges"]


# ---------------------------------------------------------------------- kernels
def row_norms(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` of a real 2-D array: the very operations it runs
    (squares, ``add.reduce`` over the rows, square root), without its Python overhead."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def unique_ints(a: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-D integer array: sort and drop repeats (several times faster on
    the small arrays here)."""
    a = np.sort(a)
    return a[np.concatenate([[True], a[1:] != a[:-1]])] if len(a) else a


def group_ints(a: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``np.unique(a, return_inverse=True, return_counts=True)[1:]`` of a 1-D integer array."""
    if len(a) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = a.argsort(kind="stable")
    s = a[order]
    new = np.concatenate([[True], s[1:] != s[:-1]])
    inv = np.empty(len(a), dtype=np.int64)
    inv[order] = new.cumsum() - 1
    return inv, np.diff(np.concatenate([new, [True]]).nonzero()[0])


def simple_edges(edges: np.ndarray) -> np.ndarray:
    """Edges without self-loops and duplicates, each stored as (min, max), sorted."""
    if len(edges) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    a = np.minimum(edges[:, 0], edges[:, 1]).astype(np.int64)  # row sort, without np.sort's per-row calls
    b = np.maximum(edges[:, 0], edges[:, 1]).astype(np.int64)
    loop = a == b
    if loop.any():
        a, b = a[~loop], b[~loop]
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    n = int(b.max()) + 1
    key = unique_ints(a * n + b)  # 1-D keys: much faster than axis=0
    out = np.empty((len(key), 2), dtype=np.int64)
    np.divmod(key, n, out=(out[:, 0], out[:, 1]))  # (key // n, key % n) in one pass
    return out


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only: cached arrays are shared between steps."""
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------- the graph
class SimpleGraph:
    """A simple embedded graph with sorted edge rows and cached queries (see the module
    docstring). ``vertices`` (V, 3) finite float64, ``edges`` (E, 2) int64.

    Build one with :meth:`from_pwl` (any :class:`PWL`; rows are made simple and sorted) or,
    inside the steps, with the constructor, from arrays that hold the invariant by
    construction (not checked: several microseconds a graph).
    """

    __slots__ = ("vertices", "edges", "_cache")

    def __init__(self, vertices: np.ndarray, edges: np.ndarray) -> None:
        self.vertices = vertices
        self.edges = edges
        self._cache: Dict[Hashable, Any] = {}

    @classmethod
    def from_pwl(cls, pwl: PWL) -> "SimpleGraph":
        """``pwl``'s vertices with its edges made simple (no self-loops or repeats, sorted
        (min, max) rows in increasing order); the edges are ``pwl.edges`` when they already are."""
        if isinstance(pwl, SimpleGraph):
            return pwl
        e = pwl.edges
        s = simple_edges(e)
        return cls(pwl.vertices, e if s.shape == e.shape and np.array_equal(s, e) else s)

    @classmethod
    def compact(cls, vertices: np.ndarray, edges: np.ndarray, validate: bool = False) -> "SimpleGraph":
        """Drop vertices without edges, renumbering the rest in order (the edge rows stay
        sorted). ``vertices`` come from a valid graph unless ``validate`` (then they are
        checked as :class:`PWL` checks them)."""
        keep = np.zeros(len(vertices), dtype=bool)
        keep[edges.ravel()] = True
        new = keep.cumsum() - 1
        # compress / take: the rows fancy indexing gives, several times faster on these arrays
        v = vertices.compress(keep, axis=0)
        e = new.take(edges) if len(edges) else np.zeros((0, 2), dtype=np.int64)
        if validate:
            p = PWL(v, e)
            v, e = p.vertices, p.edges
        return cls(v, e)

    def to_pwl(self) -> PWL:
        """The graph as a (validated) :class:`PWL`."""
        return PWL(self.vertices, self.edges)

    def __repr__(self) -> str:
        return f"SimpleGraph({self.num_vertices} vertices, {self.num_edges} edges)"

    @property
    def num_vertices(self) -> int:
        return len(self.vertices)

    @property
    def num_edges(self) -> int:
        return len(self.edges)

    def _cached(self, key: Hashable, make: Callable[[], Any]) -> Any:
        c = self._cache
        if key not in c:
            c[key] = make()
        return c[key]

    def with_edges(self, new: np.ndarray, n: int) -> np.ndarray:
        """``simple_edges(np.concatenate([self.edges, new]))`` for int64 ``new`` rows whose
        ids, like the graph's, are below ``n``: the old rows already are sorted (min, max)
        rows without loops or repeats, so only the new ones are put in that form; the keys
        ``a * n + b`` (``0 <= a <= b < n``) sort as the rows (a, b) do for any such ``n``."""
        e = self.edges
        if len(e) == 0 or len(new) == 0:
            return simple_edges(np.concatenate([e, new]))
        a, b = np.minimum(new[:, 0], new[:, 1]), np.maximum(new[:, 0], new[:, 1])
        key = np.concatenate([e[:, 0] * n + e[:, 1], (a * n + b)[a != b]])
        key.sort()
        key = key[np.concatenate([[True], key[1:] != key[:-1]])]
        out = np.empty((len(key), 2), dtype=np.int64)
        np.divmod(key, n, out=(out[:, 0], out[:, 1]))
        return out

    # ------------------------------------------------------------------ cached queries
    def degrees(self) -> np.ndarray:
        """Vertex degrees (V,) (read-only)."""
        return self._cached("deg", lambda: _frozen(np.bincount(self.edges.ravel(), minlength=self.num_vertices)))

    def slot_order(self) -> np.ndarray:
        """The edge-end slots (slot 2k + s: end s of edge k) sorted by vertex, stable."""
        return self._cached("slots", lambda: _frozen(self.edges.ravel().argsort(kind="stable")))

    def neighbour_sums(self) -> np.ndarray:
        """Each vertex's sum of neighbours: a degree-1 vertex's neighbour, and a degree-2
        vertex's other neighbour plus the one it is entered from, with no sorting (the float
        sums of vertex ids are exact integers)."""
        e, n = self.edges, self.num_vertices
        return self._cached("nsum", lambda: _frozen(np.bincount(e.ravel(), weights=e[:, ::-1].ravel(),
                                                                minlength=n).astype(np.int64)))

    def end_pairs(self, ends: np.ndarray, radius: float) -> np.ndarray:
        """``cKDTree(v[ends]).query_pairs(radius)`` for the degree-1 vertices ``ends``."""
        tree = self._cached("end_tree", lambda: cKDTree(self.vertices.take(ends, axis=0)))
        return self._cached(("end_pairs", radius),
                            lambda: _frozen(tree.query_pairs(radius, output_type="ndarray")))

    def vertex_tree(self) -> cKDTree:
        """A KD-tree of all vertices (bridge and close_ends often query the same graph)."""
        return self._cached("tree", lambda: cKDTree(self.vertices))

    def walks(self, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Walks from every degree-1 vertex into the graph through degree-2 vertices (all at
        once): the ends, the vertex each walk reached and its tail, the vertices it visited
        (its end first; rows padded with -1).

        A degree-1 vertex has one neighbour and a degree-2 vertex one besides the vertex a
        walk came from (``neighbour_sums - prev``); a walk from a degree-1 end never comes
        back to it (that would take a third edge at the end's neighbour), so walks stop only
        after ``steps`` edges or at a vertex of degree != 2: at most ``steps`` vectorised moves.
        """
        def make() -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
            deg = self.degrees()
            ends = _frozen((deg == 1).nonzero()[0])
            tails = np.full((len(ends), max(steps, 0) + 1), -1, dtype=np.int64)
            tails[:, 0] = ends
            if steps < 1 or len(ends) == 0:
                return ends, _frozen(ends.copy()), _frozen(tails)
            nsum = self.neighbour_sums()
            prev, cur = ends.copy(), nsum[ends]  # the first move: to the end's only neighbour
            tails[:, 1] = cur
            live = (deg[cur] == 2).nonzero()[0]
            for s in range(2, steps + 1):
                if len(live) == 0:
                    break
                c = cur[live]
                nxt = nsum[c] - prev[live]
                prev[live] = c
                cur[live] = nxt
                tails[live, s] = nxt
                live = live[deg[nxt] == 2]
            return ends, _frozen(cur), _frozen(tails)
        return self._cached(("walks", steps), make)

    def dangling(self, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Degree-1 vertices, their outward unit tangents (the chord from where a walk of
        ``steps`` edges reached, pointing out of the curve) and the walks' tails."""
        def make() -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
            ends, back, tails = self.walks(steps)
            if len(ends) == 0:
                return ends, _frozen(np.zeros((0, 3))), tails
            t = self.vertices.take(ends, axis=0) - self.vertices.take(back, axis=0)
            norm = row_norms(t)[:, None]
            t = np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)
            return ends, _frozen(t), tails
        return self._cached(("dangling", steps), make)

    def path_summary(self) -> Tuple[np.ndarray, int, np.ndarray, np.ndarray]:
        """The paths without walking the graph (vectorised).

        Two edges belong to the same path exactly when they share a degree-2 vertex. Paths
        are numbered 0.. in order of their smallest edge index. Returns the path label of
        every edge, the number of paths, each path's two end vertices (P, 2) (-1 for loops of
        degree-2 vertices) and each path's edge count.
        """
        return self._cached("paths", self._path_summary)

    def _path_summary(self) -> Tuple[np.ndarray, int, np.ndarray, np.ndarray]:
        e = self.edges
        m = len(e)
        deg = self.degrees()
        ends = e.ravel()  # slot 2k + s is end s of edge k
        order = self.slot_order()
        start = deg.cumsum() - deg  # each vertex's first place in `order`
        # Half-edge h = 2k + s runs along edge k from its end s to its end 1 - s, arriving
        # through slot h ^ 1. At a degree-2 vertex it goes on along the half-edge leaving from
        # the vertex's other slot; elsewhere it stops (points to itself). A path is the union of
        # the forward orbits of its edges' two half-edges (a loop: the whole cycle either way).
        h = np.arange(2 * m)
        first = start[(deg == 2).nonzero()[0]]
        sa, sb = order[first], order[first + 1]
        jump = h.copy()
        jump[sa ^ 1] = sb
        jump[sb ^ 1] = sa
        # Pointer doubling: after step k, low[h] is the smallest edge index within 2^k steps
        # ahead of h. Once a step changes nothing, no later one can (the minimum ahead is
        # already no larger than the one 2^k further), so low holds each whole orbit's minimum;
        # an orbit has at most 2m half-edges, so log2(2m) + 1 steps always suffice.
        low = h >> 1
        for _ in range(int(np.log2(max(2 * m, 1))) + 2):
            nxt = np.minimum(low, low[jump])
            if (nxt == low).all():
                break
            low, jump = nxt, jump[jump]
        low = np.minimum(low[0::2], low[1::2])  # smallest edge index of each edge's path
        rank = (low == h[:m]).cumsum()
        n_paths = int(rank[-1]) if m else 0
        label = rank[low] - 1
        # Path ends: edge ends at vertices of degree != 2, two per open path (none on a loop),
        # in slot order by vertex.
        inc_v = ends[order]
        term = (deg[inc_v] != 2).nonzero()[0]
        t_lab, t_v = label[order[term] >> 1], inc_v[term]
        o = t_lab.argsort(kind="stable")
        t_lab, t_v = t_lab[o], t_v[o]
        end_v = np.full((n_paths, 2), -1, dtype=np.int64)
        end_v[t_lab[0::2], 0] = t_v[0::2]
        end_v[t_lab[0::2], 1] = t_v[1::2]
        return _frozen(label), n_paths, _frozen(end_v), _frozen(np.bincount(label, minlength=n_paths))

    def junction_paths(self) -> Tuple[np.ndarray, np.ndarray]:
        """The paths of :meth:`path_summary` that run between junctions (both end vertices of
        degree > 2; open, possibly from a junction back to itself), renumbered 0.. in their
        order there (by smallest edge index): each edge's number (their count for the other
        edges) and each path's end vertices (P, 2).

        Without the whole decomposition: pointer doubling on the half-edges (as there) finds
        where each half-edge's path ends, without the minima; an open path's two last
        half-edges name it.
        """
        return self._cached("jpaths", self._junction_paths)

    def _junction_paths(self) -> Tuple[np.ndarray, np.ndarray]:
        deg = self.degrees()
        e = self.edges
        m = len(e)
        ends = e.ravel()  # slot 2k + s is end s of edge k
        order = self.slot_order()
        start = deg.cumsum() - deg  # each vertex's first place in `order`
        # Half-edge h = 2k + s runs along edge k from its end s, arriving through slot h ^ 1;
        # at a degree-2 vertex it goes on along the half-edge leaving from the other slot,
        # elsewhere it stops (points to itself), as in path_summary.
        first = start[(deg == 2).nonzero()[0]]
        sa, sb = order[first], order[first + 1]
        jump = np.arange(2 * m)
        jump[sa ^ 1] = sb
        jump[sb ^ 1] = sa
        # After k doublings jump[h] is 2^k half-edges ahead or the last one; an open path has
        # at most m edges, so 2^k >= m - 1 reaches every path's last half-edge.
        for _ in range(int(m - 1).bit_length()):
            jump = jump[jump]
        far = ends[jump ^ 1]  # where each half-edge's path ends (on a closed loop: degree 2)
        cand = ((deg[far[0::2]] > 2) & (deg[far[1::2]] > 2)).nonzero()[0]
        if len(cand) == 0:
            return _frozen(np.zeros(m, dtype=np.int64)), _frozen(np.zeros((0, 2), dtype=np.int64))
        key = np.minimum(jump[2 * cand], jump[2 * cand + 1])  # one of its last half-edges: the path's name
        o = key.argsort(kind="stable")
        sk = key[o]
        new = np.concatenate([[True], sk[1:] != sk[:-1]])
        first_c = o[new]  # each path's first candidate edge (the smallest index), by key
        rank = np.empty(len(first_c), dtype=np.int64)
        rank[first_c.argsort()] = np.arange(len(first_c))  # paths by smallest edge index
        label = np.full(m, len(first_c), dtype=np.int64)
        label[cand[o]] = rank[new.cumsum() - 1]
        fe = cand[first_c]
        end_v = np.empty((len(first_c), 2), dtype=np.int64)
        end_v[rank, 0] = far[2 * fe + 1]  # beyond the edge's end 0 ...
        end_v[rank, 1] = far[2 * fe]  # ... and beyond its end 1
        return _frozen(label), _frozen(end_v)

    def junction_on_short_cycle(self) -> bool:
        """Whether a triangle or square passes through a vertex of degree > 2.

        For a junction j with neighbours x_1..x_d, list the x_i and, for each i, the
        neighbours of x_i other than j. Each part has no repeats (simple graph, no loops:
        x_i is not its own neighbour), so a value listed twice is an x_k beside some x_i
        (k != i: the triangle j x_i x_k) or a vertex y != j beside two x_i (the square
        j x_i y x_k); conversely such a triangle or square lists that vertex twice. All
        junctions at once, as keys j * n + vertex: the neighbours of junctions from their
        edges, a degree-2 x's other neighbour from the :meth:`neighbour_sums`, a junction
        x's from the junctions' own lists.
        """
        return self._cached("junction_cycle", self._junction_on_short_cycle)

    def _junction_on_short_cycle(self) -> bool:
        deg = self.degrees()
        flat = self.edges.ravel()  # slot 2k + s is end s of edge k
        slot = (deg > 2)[flat].nonzero()[0]  # the edge ends at junctions
        j1, x = flat[slot], flat[slot ^ 1]  # (junction, neighbour) pairs
        dx = deg[x]
        two = dx == 2
        j2 = j1[two]
        n = int(self.num_vertices)
        parts = [j1 * n + x, j2 * n + (self.neighbour_sums()[x[two]] - j2)]
        jx = (dx > 2).nonzero()[0]
        if len(jx):  # x a junction too: its neighbours are the pairs (x, z), z != j
            order = j1.argsort(kind="stable")
            by_j, nb = j1[order], x[order]
            lo, hi = by_j.searchsorted(x[jx]), by_j.searchsorted(x[jx], side="right")
            cnt = hi - lo
            own = np.repeat(jx, cnt)
            z = nb[np.repeat(lo - (cnt.cumsum() - cnt), cnt) + np.arange(int(cnt.sum()))]
            jj = j1[own]
            parts.append((jj * n + z)[z != jj])
        keys = np.concatenate(parts)
        keys.sort()
        return bool((keys[1:] == keys[:-1]).any())

    def mark_multipaths_fixed(self, lim: float) -> None:
        """Record that :func:`merge_multipaths` with this limit would return this graph."""
        self._cache[("merge_fixed", lim)] = True

    def multipaths_fixed(self, lim: float) -> bool:
        """Whether :meth:`mark_multipaths_fixed` recorded this limit."""
        return bool(self._cache.get(("merge_fixed", lim)))


def public_result(pwl: PWL, g: SimpleGraph, out: SimpleGraph) -> PWL:
    """What a public step returns for its input ``pwl`` (made ``g``) and result ``out``:
    ``pwl`` itself when nothing changed, else ``out`` as a :class:`PWL`."""
    if out is g and g.edges is pwl.edges and g.vertices is pwl.vertices:
        return pwl
    return out.to_pwl()
