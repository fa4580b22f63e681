"""PWL graphs: decoding from grids, degrees, components, path decomposition (fuzzed), sampling."""

from __future__ import annotations

from collections import Counter

import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import nervecore
from nervecore import PWL, NerveGrid
from nervecore.grid import resample_segments


@st.composite
def random_graphs(draw):
    """Random multigraphs: isolated vertices, duplicate edges, self-loops, coincident vertices."""
    n = draw(st.integers(0, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    v = rng.uniform(-1, 1, (n, 3))
    if n > 1 and draw(st.booleans()):
        v[1] = v[0]  # coincident vertices
    m = draw(st.integers(0, 3 * n)) if n else 0
    e = rng.integers(0, n, (m, 2)) if n else np.zeros((0, 2), int)
    return PWL(v, e)


def _edge_multiset(edges) -> Counter:
    return Counter(tuple(sorted(map(int, e))) for e in edges)


@given(random_graphs())
def test_paths_use_every_edge_exactly_once(pwl):
    steps = []
    for p in pwl.paths():
        assert len(p) >= 2
        steps += list(zip(p[:-1], p[1:]))
    assert _edge_multiset(steps) == _edge_multiset(pwl.edges)


@given(random_graphs())
def test_paths_stop_only_at_junctions_and_ends(pwl):
    deg = pwl.degrees()
    for p in pwl.paths():
        inner = p[1:-1]
        assert np.all(deg[inner] == 2)
        # a path may start or end at a degree-2 vertex only as a closed loop through it
        if deg[p[0]] == 2 or deg[p[-1]] == 2:
            assert p[0] == p[-1]


@given(random_graphs())
def test_degrees_and_components_match_networkx(pwl):
    g = nx.MultiGraph()
    g.add_nodes_from(range(pwl.num_vertices))
    g.add_edges_from(pwl.edges.tolist())
    assert pwl.degrees().tolist() == [g.degree(i) for i in range(pwl.num_vertices)]
    ours = sorted(tuple(c.tolist()) for c in pwl.connected_components())
    theirs = sorted(tuple(sorted(c)) for c in nx.connected_components(g))
    assert ours == theirs
    assert pwl.num_components == len(theirs)
    assert pwl.sample(0.1).shape[1] == 3


def test_decoding_a_hand_made_grid():
    g = NerveGrid.empty(4)
    for idx in [(1, 1, 1), (2, 1, 1), (2, 2, 1), (0, 0, 0)]:
        g.occupancy[idx] = True
        g.points[idx] = g.cube_centers()[idx]
    g.orientation[2, 1, 1, 0] = True  # (2,1,1) - (1,1,1)
    g.orientation[2, 2, 1, 1] = True  # (2,2,1) - (2,1,1)
    g.orientation[1, 1, 1, 2] = True  # stray flag: (1,1,0) is empty, must be ignored
    pwl = nervecore.to_pwl(g)
    assert pwl.num_vertices == 4 and pwl.num_edges == 2
    assert sorted(pwl.degrees().tolist()) == [0, 1, 1, 2]
    assert pwl.num_components == 2
    assert len(pwl.polylines()) == 1 and len(pwl.polylines()[0]) == 3
    with pytest.raises(TypeError):
        nervecore.to_pwl("grid")


def test_empty_grid_gives_an_empty_graph():
    pwl = nervecore.to_pwl(NerveGrid.empty(8))
    assert pwl.num_vertices == 0 and pwl.num_edges == 0
    assert pwl.paths() == [] and pwl.connected_components() == []
    assert pwl.sample(0.01).shape == (0, 3)


@given(st.integers(1, 20), st.floats(0.001, 0.5), st.integers(0, 1000))
def test_resample_segments_spacing(n, h, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3))
    b[0] = a[0]  # a zero-length segment
    pts = resample_segments(a, b, h)
    # every end point is kept, every sample lies on a segment, and no gap exceeds h
    from scipy.spatial import cKDTree

    d, _ = cKDTree(pts).query(b)
    assert d.max() < 1e-12
    dense = resample_segments(a, b, h / 20)
    gap, _ = cKDTree(pts).query(dense)
    assert gap.max() <= h / 2 + 1e-9


def test_pwl_rejects_bad_arrays():
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        PWL(np.zeros((3, 2)), np.zeros((0, 2), int))
    with pytest.raises(ValueError, match="outside"):
        PWL(np.zeros((3, 3)), np.array([[0, 3]]))
    with pytest.raises(ValueError, match="NaN"):
        PWL(np.full((2, 3), np.nan), np.array([[0, 1]]))
    with pytest.raises(ValueError, match="spacing"):
        PWL(np.zeros((2, 3)), np.array([[0, 1]])).sample(0)
