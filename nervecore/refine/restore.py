"""Put back whole curves the repairs removed: the last step of :func:`~nervecore.refine.refine`.

The repairs remove stray structure piece by piece (short isolated paths, tiny cycles that
collapse to a vertex, protruding paths). On network grids that also deletes small features
outright: a hole of one or two cube edges decodes to a tiny ring or a short isolated path, and
after the repairs nothing is left of it. Measured on the held-out synthetic split (330 parts,
the packaged model, 32768 points), the refined graph covered the ground truth worse than the
raw one on 264 of 330 parts (plates and perforated plates: parametric CD 10x the raw PWL's),
almost all through such vanished components.

The rule: a connected component of the cleaned input graph with at least ``min_vertices``
vertices, none of which lies within ``near`` (grid units) of the refined graph, is added back
as it was. Components the repairs only reshaped (moved, shortened, merged) stay as the repairs
left them; nothing of the refined graph is removed.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..grid import PWL

__all__ = ["restore_lost_components", "lost_components"]


def lost_components(original: PWL, refined: PWL, near: float, min_vertices: int = 2) -> np.ndarray:
    """(V,) bool over ``original``'s vertices: those of components (of its edges) with at
    least ``min_vertices`` vertices and no vertex within ``near`` of a ``refined`` vertex.

    ``original`` must be simple without isolated vertices (a cleaned graph); isolated
    vertices are components of one vertex and so never count when ``min_vertices >= 2``.
    """
    n = original.num_vertices
    if n == 0 or original.num_edges == 0:
        return np.zeros(n, dtype=bool)
    e = original.edges
    adjacency = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n, n))
    count, label = connected_components(adjacency, directed=False)
    size = np.bincount(label, minlength=count)
    touched = np.zeros(count, dtype=bool)
    if refined.num_vertices:
        dist, _ = cKDTree(refined.vertices).query(original.vertices, k=1, distance_upper_bound=near)
        touched[label[np.isfinite(dist)]] = True
    lost = ~touched & (size >= max(int(min_vertices), 1))
    has_edge = np.zeros(n, dtype=bool)
    has_edge[e.ravel()] = True
    return lost[label] & has_edge


def restore_lost_components(original: PWL, refined: PWL, near: float, min_vertices: int = 2) -> PWL:
    """``refined`` plus the components of ``original`` it lost entirely (see
    :func:`lost_components`), appended with their edges; ``refined`` itself when none is lost.
    ``near`` is in the graphs' units (grid units inside :func:`refine`)."""
    keep = lost_components(original, refined, near, min_vertices)
    if not keep.any():
        return refined
    ids = np.flatnonzero(keep)
    new_id = np.full(original.num_vertices, -1, dtype=np.int64)
    new_id[ids] = np.arange(len(ids)) + refined.num_vertices
    e = original.edges
    added = new_id[e.compress(keep[e[:, 0]], axis=0)]
    vertices = np.concatenate([refined.vertices, original.vertices[ids]])
    edges = np.concatenate([refined.edges.reshape(-1, 2), added]).astype(np.int64)
    return PWL(vertices, edges)
