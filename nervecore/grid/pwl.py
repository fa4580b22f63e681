"""Piecewise-linear (PWL) curve graphs, and their extraction from a NerVE grid (paper Sec. 3.1.2).

A :class:`PWL` is an undirected graph embedded in 3D: vertices (V, 3) and edges (E, 2).
:func:`to_pwl` takes the point of every occupied cube as a vertex and joins it to its lower
neighbour along each axis whose face flag is set (when that neighbour is occupied too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as _cc

from .nervegrid import NerveGrid

__all__ = ["PWL", "to_pwl", "resample_segments"]


@dataclass(frozen=True)
class PWL:
    """An embedded undirected graph: ``vertices`` (V, 3) float, ``edges`` (E, 2) int vertex pairs."""

    vertices: np.ndarray
    edges: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        e = np.asarray(self.edges)
        if v.size == 0:
            v = v.reshape(0, 3)
        if e.size == 0:
            e = np.zeros((0, 2), dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"PWL vertices must be (V, 3), got shape {v.shape}")
        if e.ndim != 2 or e.shape[1] != 2:
            raise ValueError(f"PWL edges must be (E, 2), got shape {e.shape}")
        if not np.issubdtype(e.dtype, np.integer):
            if not np.all(np.mod(e, 1) == 0):
                raise ValueError("PWL edges must hold integer vertex indices")
        e = e.astype(np.int64)
        if len(e) and (e.min() < 0 or e.max() >= len(v)):
            raise ValueError(f"PWL edges index vertices outside 0..{len(v) - 1}")
        if not np.all(np.isfinite(v)):
            raise ValueError("PWL vertices contain NaN or inf")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "edges", e)

    def __repr__(self) -> str:
        return f"PWL({self.num_vertices} vertices, {self.num_edges} edges)"

    # ------------------------------------------------------------------ basic queries
    @classmethod
    def empty(cls) -> "PWL":
        return cls(np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64))

    @property
    def num_vertices(self) -> int:
        return len(self.vertices)

    @property
    def num_edges(self) -> int:
        return len(self.edges)

    def degrees(self) -> np.ndarray:
        """Vertex degrees (V,); a self-loop counts twice, as in graph theory."""
        return np.bincount(self.edges.ravel(), minlength=self.num_vertices)

    def edge_lengths(self) -> np.ndarray:
        """Euclidean length of every edge (E,)."""
        d = self.vertices[self.edges[:, 1]] - self.vertices[self.edges[:, 0]]
        return np.linalg.norm(d, axis=1)

    def component_labels(self) -> np.ndarray:
        """Connected-component label of every vertex (V,), numbered 0.. in order of first vertex."""
        n = self.num_vertices
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        adj = coo_matrix((np.ones(len(self.edges)), (self.edges[:, 0], self.edges[:, 1])), shape=(n, n))
        _, labels = _cc(adj, directed=False)
        # Renumber by first occurrence so the labelling does not depend on scipy internals.
        _, first = np.unique(labels, return_index=True)
        order = np.argsort(first)
        remap = np.empty_like(order)
        remap[order] = np.arange(len(order))
        return remap[labels].astype(np.int64)

    def connected_components(self) -> List[np.ndarray]:
        """Vertex indices of every connected component, each sorted, ordered by smallest vertex."""
        labels = self.component_labels()
        if len(labels) == 0:
            return []
        order = np.argsort(labels, kind="stable")
        splits = np.flatnonzero(np.diff(labels[order])) + 1
        return np.split(order, splits)

    @property
    def num_components(self) -> int:
        labels = self.component_labels()
        return int(labels.max()) + 1 if len(labels) else 0

    # ------------------------------------------------------------------ decomposition
    def paths(self) -> List[np.ndarray]:
        """Decompose the edges into vertex-index paths.

        Each path runs between vertices of degree != 2 through degree-2 vertices; loops made
        only of degree-2 vertices come back closed (first index repeated last). Every edge is
        used exactly once, so this also works on graphs with duplicate edges or self-loops.
        """
        m = self.num_edges
        if m == 0:
            return []
        deg = self.degrees()
        # Incidence lists in CSR form: for each vertex the edges touching it, in edge order.
        ends = self.edges.ravel()
        order = np.argsort(ends, kind="stable")
        inc = (order // 2).tolist()
        st = np.concatenate([[0], np.cumsum(deg)]).tolist()
        ea, eb = self.edges[:, 0].tolist(), self.edges[:, 1].tolist()
        dl = deg.tolist()
        used = [False] * m  # a list: element access is several times cheaper than an array's

        def walk(v0: int, e: int) -> np.ndarray:
            # Every step marks one more edge used and stops at a used one: terminates.
            path = [v0]
            v = v0
            while True:
                used[e] = True
                a = ea[e]
                v = eb[e] if a == v else a
                path.append(v)
                if dl[v] != 2 or v == v0:
                    break
                k = st[v]
                e = inc[k]
                if used[e]:
                    e = inc[k + 1]
                    if used[e]:
                        break
            return np.array(path, dtype=np.int64)

        out: List[np.ndarray] = []
        for v in np.flatnonzero(deg != 2).tolist():  # open paths start at junctions and ends
            for k in range(st[v], st[v + 1]):
                e = inc[k]
                if not used[e]:
                    out.append(walk(v, e))
        if len(out) == 0 or not all(used):
            # What is left are closed loops of degree-2 vertices. Only vertices of the edges
            # still unused can start one (edges only ever become used), so scan just those,
            # in increasing order as a scan of all vertices would.
            left = np.flatnonzero(~np.array(used, dtype=bool))
            for v in np.unique(self.edges[left]).tolist():
                for k in range(st[v], st[v + 1]):
                    e = inc[k]
                    if not used[e]:
                        out.append(walk(v, e))
        return out

    def polylines(self) -> List[np.ndarray]:
        """Coordinates (k, 3) of every path of :meth:`paths` (closed loops repeat their first point)."""
        return [self.vertices[p] for p in self.paths()]

    # ------------------------------------------------------------------ sampling
    def sample(self, spacing: float = 0.01, include_isolated: bool = True) -> np.ndarray:
        """Points every ``spacing`` along each edge, keeping each edge's last point (the eval protocol).

        Isolated vertices (degree 0) are kept as single points when ``include_isolated``.
        """
        pts = resample_segments(self.vertices[self.edges[:, 0]], self.vertices[self.edges[:, 1]], spacing)
        if include_isolated:
            iso = self.vertices[self.degrees() == 0]
            if len(iso):
                pts = np.concatenate([pts, iso])
        return pts

    def to_networkx(self):
        """The graph as a ``networkx.MultiGraph`` with a ``pos`` attribute per node."""
        import networkx as nx

        g = nx.MultiGraph()
        for i, p in enumerate(self.vertices):
            g.add_node(i, pos=p)
        g.add_edges_from(self.edges.tolist())
        return g


def resample_segments(a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    """Points at 0, spacing, 2*spacing, ... along each segment a[i] -> b[i], plus every b[i].

    Vectorised over segments; a zero-length segment gives its point once.
    """
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing!r}")
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if len(a) == 0:
        return np.zeros((0, 3))
    d = b - a
    length = np.linalg.norm(d, axis=1)
    # Samples strictly before the end: s = 0, h, 2h, ... < length; then the end point itself.
    count = np.where(length > 0, np.ceil(length / spacing - 1e-12), 0).astype(np.int64)
    count = np.maximum(count, 1)
    seg = np.repeat(np.arange(len(a)), count)
    first = np.cumsum(count) - count
    k = np.arange(len(seg)) - np.repeat(first, count)
    frac = np.divide(k * spacing, length[seg], out=np.zeros(len(seg)), where=length[seg] > 0)
    inner = a[seg] + frac[:, None] * d[seg]
    keep = (k == 0) | (length[seg] > 0)
    inner = inner[keep]
    ends = b[length > 0]
    return np.concatenate([inner, ends])


def to_pwl(grid: NerveGrid) -> PWL:
    """The PWL graph of a NerVE grid: occupied cube points joined across set faces.

    A face flag counts only when both cubes it joins are occupied, so predicted grids with
    stray flags decode safely. Vertices come in C order of their cubes.
    """
    if not isinstance(grid, NerveGrid):
        raise TypeError(f"to_pwl expects a NerveGrid, got {type(grid).__name__}")
    r = grid.resolution
    occ = grid.occupancy.ravel()
    flat = np.flatnonzero(occ)
    vid = np.full(r * r * r, -1, dtype=np.int64)
    vid[flat] = np.arange(len(flat))
    flags = grid.orientation.reshape(-1, 3)[flat]  # (N, 3), only occupied cubes
    strides = (r * r, r, 1)
    coord = np.stack(np.unravel_index(flat, (r, r, r)), axis=1)
    parts = []
    for axis in range(3):
        sel = flags[:, axis] & (coord[:, axis] > 0)
        src = flat[sel]
        lower = vid[src - strides[axis]]
        ok = lower >= 0
        parts.append(np.stack([lower[ok], vid[src[ok]]], axis=1))
    edges = np.concatenate(parts) if parts else np.zeros((0, 2), dtype=np.int64)
    return PWL(grid.points.reshape(-1, 3)[flat], edges)
