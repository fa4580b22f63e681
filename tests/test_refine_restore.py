"""The last refine step: components the repairs removed entirely are put back whole."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore.grid import PWL, cube_size
from nervecore.refine import refine
from nervecore.refine.restore import lost_components, restore_lost_components

R = 32
L = cube_size(R)


def _ring(centre, radius, n=4):
    """A closed polygon of n vertices around ``centre`` in the xy-plane (grid units)."""
    t = np.arange(n) * 2 * np.pi / n
    v = np.asarray(centre) + radius * np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    return v, np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)


def _line(a, b, n):
    v = np.linspace(a, b, n)
    return v, np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)


def _union(*parts):
    vs, es, off = [], [], 0
    for v, e in parts:
        vs.append(v)
        es.append(e + off)
        off += len(v)
    return PWL(np.concatenate(vs), np.concatenate(es))


@pytest.mark.parametrize("n_hole, options", [(2, {}), (3, {"hooks": True})])
def test_a_small_hole_survives_refinement(n_hole, options):
    # A long straight edge and, far from it, a small hole that the grid decoded as a few cube
    # points of an open arc (a gap in a ring one cube across): the repairs drop the short
    # isolated path (one edge: the spur rule; three vertices: a trimmed hook, then the spur
    # rule); the restore step puts it back as it was.
    edge = _line([-0.8, -0.5, 0.0], [0.8, -0.5, 0.0], 26)
    ring_v, _ = _ring([0.0, 0.4, 0.0], 0.75 * L)
    hole = (ring_v[:n_hole], np.stack([np.arange(n_hole - 1), np.arange(1, n_hole)], axis=1))
    graph = _union(edge, hole)
    without = refine(graph, R, restore=False, **options)
    assert np.min(np.linalg.norm(without.vertices - [0.0, 0.4, 0.0], axis=1)) > 2 * L  # the hole is gone
    with_ = refine(graph, R, **options)
    near_hole = np.linalg.norm(with_.vertices - [0.0, 0.4, 0.0], axis=1) < L
    assert near_hole.sum() == n_hole and with_.num_edges == without.num_edges + n_hole - 1  # back whole
    np.testing.assert_allclose(np.sort(with_.vertices[near_hole], axis=0), np.sort(ring_v[:n_hole], axis=0))


def test_single_edges_are_restored_only_from_two_vertices():
    # restore_min_vertices (2 by default): a lone edge far from the rest comes back; at 3 it
    # stays removed, as before 2026-12-15.
    edge = _line([-0.8, -0.5, 0.0], [0.8, -0.5, 0.0], 26)
    lone = (np.array([[0.0, 0.4, 0.0], [L, 0.4, 0.0]]), np.array([[0, 1]]))
    graph = _union(edge, lone)
    assert refine(graph, R).num_edges == 26
    assert refine(graph, R, restore_min_vertices=3).num_edges == 25


def test_reshaped_components_are_left_as_the_repairs_made_them():
    # A spur on a long edge is removed by the repairs; its component is still there, so
    # nothing comes back.
    edge = _line([-0.8, 0.0, 0.0], [0.8, 0.0, 0.0], 26)
    spur = (np.array([[0.0, 0.0, 0.0], [0.0, L, 0.0], [0.0, 2 * L, 0.0]]), np.array([[0, 1], [1, 2]]))
    graph = _union(edge, spur)
    assert refine(graph, R).num_vertices == refine(graph, R, restore=False).num_vertices


def test_lost_components_counts_whole_components_only():
    a = _line([0, 0, 0], [0.5, 0, 0], 5)
    b = _line([0, 0.5, 0], [0.5, 0.5, 0], 5)
    original = _union(a, b)
    refined = PWL(a[0][:2], np.array([[0, 1]]))  # a piece of a is left, nothing of b
    lost = lost_components(original, refined, near=1e-9)
    assert not lost[:5].any() and lost[5:].all()
    assert lost_components(original, refined, near=1e-9, min_vertices=6).sum() == 0


@st.composite
def graphs(draw):
    n = draw(st.integers(2, 30))
    v = np.asarray(draw(st.lists(st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3), min_size=n, max_size=n)))
    pairs = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), min_size=1, max_size=40))
    e = np.array([(a, b) for a, b in pairs if a != b] or [(0, 1)], dtype=np.int64)
    e = np.unique(np.sort(e, axis=1), axis=0)
    return PWL(v, e)


@settings(max_examples=60, deadline=None)
@given(graphs(), st.integers(0, 2**31 - 1), st.floats(0.01, 0.5))
def test_restore_properties(original, seed, near):
    """Every refined edge stays; added vertices are original vertices far from the refined
    graph; restoring twice adds nothing more."""
    rng = np.random.default_rng(seed)
    keep = rng.random(original.num_edges) < 0.5
    e = original.edges[keep]
    used = np.unique(e)
    remap = np.full(original.num_vertices, -1)
    remap[used] = np.arange(len(used))
    refined = PWL(original.vertices[used], remap[e].reshape(-1, 2))  # a compacted subgraph
    out = restore_lost_components(original, refined, near)
    assert out.num_vertices >= refined.num_vertices
    np.testing.assert_array_equal(out.vertices[: refined.num_vertices], refined.vertices)
    np.testing.assert_array_equal(out.edges[: refined.num_edges], refined.edges)
    added = out.vertices[refined.num_vertices:]
    if len(added) and refined.num_vertices:
        d = np.linalg.norm(added[:, None, :] - refined.vertices[None, :, :], axis=2).min(axis=1)
        assert (d >= near).all()
    for p in added:
        assert (np.abs(original.vertices - p).sum(axis=1) == 0).any()
    again = restore_lost_components(original, out, near)
    assert again.num_vertices == out.num_vertices and again.num_edges == out.num_edges
