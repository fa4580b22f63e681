"""refine: each step on hand-made graphs, and fuzzing - never raises, never hangs, always
returns a simple graph without isolated vertices."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore import PWL, refine
from nervecore.refine import (
    DEFAULTS,
    SimpleGraph,
    bridge,
    clean,
    close_ends,
    collapse_small_cycles,
    merge_multipaths,
    reconnect,
    remove_spurs,
    trim_hooks,
)
from nervecore.refine.cleanup import on_short_cycle
from nervecore.refine.graph import simple_edges
from nervecore.refine.prune import remove_protrusions

from . import refine_reference

R = 64
L = 2.0 / R


def chain(points, closed=False, offset=0):
    n = len(points)
    e = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1) + offset
    if closed:
        e = np.concatenate([e, [[n - 1 + offset, offset]]])
    return np.asarray(points, dtype=float), e


def line_pts(a, b, step=L):
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, int(round(np.linalg.norm(b - a) / step)) + 1)
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


def graph(*parts):
    vs, es, off = [], [], 0
    for pts, closed in parts:
        v, e = chain(pts, closed, off)
        vs.append(v)
        es.append(e)
        off += len(v)
    return PWL(np.concatenate(vs), np.concatenate(es))


def edge_set(g):
    return {tuple(sorted(map(tuple, g.vertices[list(e)].round(9).tolist()))) for e in g.edges}


def is_simple_and_compact(g):
    e = np.sort(g.edges, axis=1)
    assert np.all(e[:, 0] != e[:, 1]), "self-loop left"
    assert len(np.unique(e, axis=0)) == len(e), "duplicate edge left"
    assert np.all(g.degrees() > 0), "isolated vertex left"


# ---------------------------------------------------------------------- fuzzing
@st.composite
def random_graphs(draw):
    """Multigraphs with isolated and coincident vertices, duplicate edges, self-loops."""
    n = draw(st.integers(0, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    spread = draw(st.sampled_from([L, 4 * L, 0.3, 1.0]))  # from dense tangles to sparse
    v = rng.uniform(-spread, spread, (n, 3))
    if n > 2 and draw(st.booleans()):
        v[rng.integers(0, n, n // 3)] = v[0]  # coincident vertices
    if n and draw(st.booleans()):
        v = np.round(v / L) * L  # on grid planes: exact ties in distances and angles
    m = draw(st.integers(0, 3 * n)) if n else 0
    e = rng.integers(0, n, (m, 2)) if n else np.zeros((0, 2), int)
    return PWL(v, e)


@given(random_graphs(), st.sampled_from([8, 32, 64]), st.booleans(), st.booleans())
def test_refine_never_raises_on_random_graphs(g, r, brep, hooks):
    out = refine(g, r, brep=brep, hooks=hooks)
    assert isinstance(out, PWL)
    is_simple_and_compact(out)
    assert np.all(np.isfinite(out.vertices))


@given(random_graphs())
@settings(max_examples=30)
def test_every_step_accepts_any_simple_graph(g):
    g = clean(g, R)
    before = set(map(tuple, g.vertices.tolist()))
    for step in (collapse_small_cycles, trim_hooks, reconnect, bridge, close_ends, remove_spurs, merge_multipaths):
        out = step(g, R)
        assert isinstance(out, PWL)
        is_simple_and_compact(out)
        assert np.all(np.isfinite(out.vertices))
        if step not in (bridge, collapse_small_cycles):  # the only steps that make new vertices
            assert set(map(tuple, out.vertices.tolist())) <= before, step.__name__
        if step in (trim_hooks, remove_spurs, merge_multipaths):  # these only remove
            assert out.num_edges <= g.num_edges, step.__name__


@given(random_graphs(), st.integers(0, 7))
@settings(max_examples=60)
def test_simple_graph_kernels_match_the_general_references(g, steps):
    # Inside refine the graph is simple with sorted rows: walks follow neighbour-id sums and
    # junction paths come from pointer doubling; the general forms (tests/refine_reference.py)
    # must give the same, bit for bit.
    s = SimpleGraph.from_pwl(clean(g, R))
    ends, back, tails = s.walks(steps)
    r_ends, r_back, r_tails = refine_reference.chain_back(s.vertices, s.edges, steps)
    assert np.array_equal(ends, r_ends) and np.array_equal(back, r_back) and np.array_equal(tails, r_tails)
    label, end_v = s.junction_paths()
    r_label, r_end_v = refine_reference.junction_paths(s.vertices, s.edges)
    assert np.array_equal(label, r_label)
    assert np.array_equal(np.sort(end_v, axis=1), np.sort(r_end_v, axis=1))  # each path's two ends, in either order
    h_ends, u, w = refine_reference.hook_ends(s.vertices, s.edges)
    nsum, deg = s.neighbour_sums(), s.degrees()
    ones = (deg == 1).nonzero()[0]
    assert np.array_equal(h_ends, ones[deg[nsum[ones]] == 2])
    assert np.array_equal(u, nsum[h_ends]) and np.array_equal(w, nsum[u] - h_ends)


@given(random_graphs(), st.integers(3, 20), st.booleans())
@settings(max_examples=60)
def test_spur_kernels_agree(g, n_p, isolated):
    s = SimpleGraph.from_pwl(clean(g, R))
    a = remove_protrusions(s, n_p, isolated=isolated, method="walks")
    b = remove_protrusions(s, n_p, isolated=isolated, method="paths")
    assert (a is s) == (b is s)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.edges, b.edges)
    assert a.edges.dtype == b.edges.dtype == np.int64


def test_spur_kernel_choice_is_checked():
    s = SimpleGraph.from_pwl(graph((line_pts([0, 0, 0], [0.3, 0, 0]), False)))
    with pytest.raises(ValueError, match="method"):
        remove_protrusions(s, 5, brep=True, method="walks")
    with pytest.raises(ValueError, match="method"):
        remove_protrusions(s, 5, method="fast")


@pytest.mark.parametrize(
    "make",
    [
        lambda: PWL.empty(),
        lambda: PWL(np.zeros((5, 3)), np.zeros((0, 2), int)),  # isolated, coincident
        lambda: PWL(np.eye(3), [[0, 0], [1, 1]]),  # self-loops only
        lambda: PWL(np.eye(3), [[0, 1], [1, 0], [0, 1]]),  # duplicate edges
        lambda: PWL(np.eye(4) [:, :3] * L, [[a, b] for a in range(4) for b in range(a + 1, 4)]),  # K4
        lambda: PWL(np.random.default_rng(0).uniform(-L, L, (40, 3)),
                    [[a, b] for a in range(40) for b in range(a + 1, 40)]),  # K40 tangle in a cube
    ],
)
def test_degenerate_graphs(make):
    out = refine(make(), R)
    is_simple_and_compact(out)


def test_long_chain_and_many_components_are_fast_enough():
    # 20000-vertex chain and 500 small components: must finish (loops are bounded)
    t = np.linspace(0, 10 * np.pi, 20000)  # 5 turns, pitch 0.36: well resolved
    big = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), np.linspace(-0.9, 0.9, len(t))], axis=1)
    g = graph((big, False))
    out = refine(g, R)
    assert out.num_edges == g.num_edges
    rng = np.random.default_rng(1)
    parts = [(line_pts(c, c + rng.normal(size=3) * 0.05), False) for c in rng.uniform(-0.9, 0.9, (500, 3))]
    out = refine(graph(*parts), R, brep=False)
    is_simple_and_compact(out)


# ---------------------------------------------------------------------- steps
def test_clean_curves_are_left_alone():
    square = np.concatenate([line_pts([0, 0, 0], [0.5, 0, 0])[:-1], line_pts([0.5, 0, 0], [0.5, 0.5, 0])[:-1],
                             line_pts([0.5, 0.5, 0], [0, 0.5, 0])[:-1], line_pts([0, 0.5, 0], [0, 0, 0])[:-1]])
    t = np.linspace(0, 2 * np.pi, 60)[:-1]
    circle = np.stack([0.3 * np.cos(t), 0.3 * np.sin(t), 0.5 + 0 * t], axis=1)
    g = graph((square, True), (circle, True))
    out = refine(g, R)
    assert edge_set(out) == edge_set(g)


def test_clean_merges_coincident_vertices_and_drops_loops():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5.0]]) * L
    g = PWL(v, [[0, 1], [2, 3], [3, 3], [0, 1], [1, 0]])
    out = clean(g, R)
    assert out.num_vertices == 3 and out.num_edges == 2


def test_reconnect_joins_collinear_gap_only():
    a = line_pts([0, 0, 0], [0.3, 0, 0])
    b = line_pts([0.3 + 2.5 * L, 0, 0], [0.6, 0, 0])
    g = graph((a, False), (b, False))
    out = reconnect(g, R)
    assert out.num_edges == g.num_edges + 1 and out.num_components == 1
    far = graph((a, False), (line_pts([0.3 + 4.5 * L, 0, 0], [0.6, 0, 0]), False))
    assert reconnect(far, R).num_edges == far.num_edges  # beyond delta_r = 4 l
    side = graph((a, False), (line_pts([0.3 + L, 2 * L, 0], [0.3 + L, 0.3, 0]), False))
    assert reconnect(side, R).num_edges == side.num_edges  # perpendicular: tangents disagree


def test_remove_spurs_respects_n_p():
    main = line_pts([0, 0, 0], [0.5, 0, 0])
    mid = len(main) // 2
    for n_spur, removed in ((2, True), (4, True), (5, False)):
        spur = main[mid] + np.arange(1, n_spur)[:, None] * np.array([0, L, 0])
        v = np.concatenate([main, spur])
        e = np.concatenate([chain(main)[1], [[mid, len(main)]], chain(spur, offset=len(main))[1]])
        out = remove_spurs(PWL(v, e), R, n_p=5)
        assert (out.num_vertices == len(main)) == removed, n_spur


def test_brep_removes_long_protruding_paths_but_keeps_lone_curves():
    main = line_pts([0, 0, 0], [0.5, 0, 0])
    mid = len(main) // 2
    spur = main[mid] + np.arange(1, 12)[:, None] * np.array([0, L, 0])
    v = np.concatenate([main, spur])
    e = np.concatenate([chain(main)[1], [[mid, len(main)]], chain(spur, offset=len(main))[1]])
    g = PWL(v, e)
    # main's own ends are free too: with brep every protruding path goes
    out = remove_spurs(g, R, brep=True)
    assert out.num_edges == 0
    assert remove_spurs(g, R, brep=False).num_edges == g.num_edges
    lone = graph((main, False))
    assert refine(lone, R).num_edges == lone.num_edges  # an isolated open curve stays


def test_brep_keeps_protruding_paths_of_protrusion_max_vertices_or_more():
    # a closed square and one path sticking out of a side's middle, its far end free
    c = [[0, 0, 0], [0.6, 0, 0], [0.6, 0.6, 0], [0, 0.6, 0]]
    sides = [line_pts(c[i], c[(i + 1) % 4])[:-1] for i in range(4)]
    loop = np.concatenate(sides)
    mid = len(sides[0]) // 2
    for k, kept in ((7, False), (DEFAULTS["protrusion_max"] - 1, False), (DEFAULTS["protrusion_max"], True), (16, True)):
        stick = loop[mid] + np.arange(1, k)[:, None] * np.array([0, -L, 0])  # k vertices with loop[mid]
        v = np.concatenate([loop, stick])
        e = np.concatenate([chain(loop, closed=True)[1], [[mid, len(loop)]], chain(stick, offset=len(loop))[1]])
        g = PWL(v, e)
        out = refine(g, R, brep=True)
        assert (out.num_edges == g.num_edges) == kept, k
        assert out.num_edges >= len(loop)  # the square always stays
        # the paper's rule: every protruding path goes
        assert refine(g, R, brep=True, protrusion_max=np.inf).num_edges == len(loop)
        # without brep (the default) the protruding path stays whatever its length
        assert refine(g, R).num_edges == g.num_edges
        assert remove_spurs(g, R, brep=True, brep_max=k + 1).num_edges == len(loop)
        assert remove_spurs(g, R, brep=True, brep_max=k).num_edges == g.num_edges


def test_multipaths_keep_the_shortest_close_path():
    a, b = np.array([0.0, 0, 0]), np.array([0.3, 0, 0])
    straight = line_pts(a, b)
    detour = straight.copy()
    detour[1:-1, 1] += 0.8 * L
    stubs = [line_pts(a, a - [0, 0.2, 0]), line_pts(a, a - [0, 0, 0.2]), line_pts(b, b + [0, 0.2, 0]),
             line_pts(b, b + [0, 0, 0.2])]
    g = clean(graph((straight, False), (detour, False), *[(s, False) for s in stubs]), R, merge_tol=1e-3)
    out = merge_multipaths(g, R)
    assert out.num_edges == g.num_edges - (len(detour) - 1)
    # two semicircles between the same junctions are far apart: both stay
    t = np.linspace(0, np.pi, 30)
    up = np.stack([0.15 + 0.15 * np.cos(t), 0.15 * np.sin(t), 0 * t], axis=1)[::-1]
    down = up * [1, -1, 1]
    g2 = clean(graph((up, False), (down, False), *[(s, False) for s in stubs]), R, merge_tol=1e-3)
    assert merge_multipaths(g2, R).num_edges == g2.num_edges


def test_multipaths_that_both_lie_on_creases_are_two_curves():
    from nervecore.refine.prune import TWIN_SEPARATION, mean_distance, merge_paths

    a, b = np.array([0.0, 0, 0]), np.array([0.3, 0, 0])
    stubs = [line_pts(a, a - [0, 0.2, 0]), line_pts(a, a - [0, 0, 0.2]), line_pts(b, b + [0, 0.2, 0]),
             line_pts(b, b + [0, 0, 0.2])]
    straight = line_pts(a, b)
    both = lambda paths: np.ones(len(paths), dtype=bool)  # noqa: E731
    straight_only = lambda paths: np.array([abs(p[:, 1]).max() < 1e-9 for p in paths])  # noqa: E731
    detour_only = lambda paths: ~straight_only(paths)  # noqa: E731
    for offset, twins in ((0.95, True), (0.4, False)):  # a counterbore's two rims / two tracks of one edge
        detour = straight.copy()
        detour[1:-1, 1] += offset * L
        assert (mean_distance(straight, detour) >= TWIN_SEPARATION * L) == twins
        g = SimpleGraph.from_pwl(clean(graph((straight, False), (detour, False), *[(s, False) for s in stubs]), R,
                                       merge_tol=1e-3))
        merged = g.num_edges - (len(detour) - 1)
        assert merge_paths(g, L).num_edges == merged  # no evidence: the paper's merge
        assert merge_paths(g, L, straight_only).num_edges == merged  # only one reads as a crease
        assert merge_paths(g, L, detour_only).num_edges == merged
        assert merge_paths(g, L, both).num_edges == (g.num_edges if twins else merged)


def test_square_around_a_junction_collapses():
    c = np.array([0.1, 0.1, 0.1])
    sq = c + np.array([[0, 0, 0], [L, 0, 0], [L, L, 0], [0, L, 0]])
    arms = [line_pts(sq[0], sq[0] - [0.2, 0, 0]), line_pts(sq[1], sq[1] + [0, -0.2, 0]), line_pts(sq[2], sq[2] + [0.2, 0, 0])]
    g = clean(graph((sq, True), *[(a, False) for a in arms]), R, merge_tol=1e-3)
    out = collapse_small_cycles(g, R)
    assert nx.cycle_basis(nx.Graph(out.edges.tolist())) == []
    assert np.bincount(out.degrees()).tolist()[3] == 1  # one junction where the square was


def test_a_small_loop_with_one_tail_is_a_hole_not_a_junction():
    # A hole of about a cube drawn as a square with a stray chord and one tail (a spur, or a
    # wrong link to another curve): its loop stays, the chord goes; with two or more branches
    # it is the clutter where curves meet (or a bubble on one) and contracts as before.
    c = np.array([0.1, 0.1, 0.1])
    sq = c + np.array([[0, 0, 0], [L, 0, 0], [L, L, 0], [0, L, 0]])
    tail = line_pts(sq[0], sq[0] - [2 * L, 0, 0])
    chord = np.array([sq[0], sq[2]])
    g = clean(graph((sq, True), (tail, False), (chord, False)), R, merge_tol=1e-3)
    out = collapse_small_cycles(g, R)
    cycles = nx.cycle_basis(nx.Graph(out.edges.tolist()))
    assert len(cycles) == 1 and len(cycles[0]) == 4  # the outer loop, without its chord
    assert out.num_edges == g.num_edges - 1
    assert collapse_small_cycles(out, R).num_edges == out.num_edges  # a fixed point
    alone = clean(graph((sq, True), (chord, False)), R, merge_tol=1e-3)  # no tail at all
    assert collapse_small_cycles(alone, R).num_edges == 4
    # the whole refinement keeps the hole (the short tail goes as a spur)
    kept = refine(g, R)
    assert [len(x) for x in nx.cycle_basis(nx.Graph(kept.edges.tolist()))] == [4]
    bubble = clean(graph((sq, True), (tail, False), (line_pts(sq[2], sq[2] + [2 * L, 0, 0]), False)), R, merge_tol=1e-3)
    assert nx.cycle_basis(nx.Graph(collapse_small_cycles(bubble, R).edges.tolist())) == []


def test_the_longest_cycle_of_a_small_cluster():
    from nervecore.refine.cleanup import _LOOP_SEARCH_MAX, _chords_off_longest_cycle

    k4 = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2], [1, 3]])  # a square and both diagonals
    chords = _chords_off_longest_cycle(k4, np.arange(6))
    assert len(chords) == 2 and set(chords.tolist()) in ({4, 5}, {0, 2}, {1, 3})
    assert _chords_off_longest_cycle(k4[:4], np.arange(4)).tolist() == []  # a cycle: nothing to drop
    assert _chords_off_longest_cycle(np.array([[0, 1], [1, 2]]), np.arange(2)) is None  # no cycle
    n = _LOOP_SEARCH_MAX + 1
    ring = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    assert _chords_off_longest_cycle(ring, np.arange(n)) is None  # too big to search


def test_lost_corner_is_rebuilt():
    a = line_pts([0, 0, 0], [0.3 - 1.5 * L, 0, 0])
    b = line_pts([0.3, 1.5 * L, 0], [0.3, 0.3, 0])
    out = bridge(graph((a, False), (b, False)), R)
    assert out.num_components == 1 and out.num_vertices == len(a) + len(b) + 1
    assert np.min(np.linalg.norm(out.vertices - [0.3, 0, 0], axis=1)) < 0.5 * L


def test_lost_t_junction_is_rebuilt():
    bar = line_pts([0, 0, 0], [0.4, 0, 0])
    stem = line_pts([0.2, 2.5 * L, 0], [0.2, 0.3, 0])
    out = bridge(graph((bar, False), (stem, False)), R)
    assert out.num_components == 1 and out.degrees().max() == 3
    # with brep the free ends of the bar and stem make every path protruding: all removed
    assert refine(graph((bar, False), (stem, False)), R, brep=False).degrees().max() == 3


def test_options_are_checked():
    g = graph((line_pts([0, 0, 0], [0.3, 0, 0]), False))
    with pytest.raises(ValueError, match="unknown refine option"):
        refine(g, R, delta=3)
    with pytest.raises(ValueError, match="resolution"):
        refine(g, 0)
    with pytest.raises(TypeError):
        refine(g.vertices, R)
    assert set(DEFAULTS) >= {"delta_r", "n_p", "delta_p", "brep", "consistency"}


def _random_simple_graph(rng, n):
    """clean()'s output (simple, sorted rows) of a random sparse graph, as refine passes it."""
    v = rng.uniform(-1.0, 1.0, (n, 3))
    e = rng.integers(0, n, (int(rng.integers(1, 2 * n)), 2))
    return SimpleGraph.from_pwl(clean(PWL(v, e), R))


def test_junction_short_cycle_prefilter_matches_the_edge_test():
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(400):
        g = _random_simple_graph(rng, int(rng.integers(2, 40)))
        if g.num_edges == 0:
            continue
        deg = g.degrees()
        on = on_short_cycle(g.num_vertices, g.edges)
        at_junction = (deg[g.edges[:, 0]] > 2) | (deg[g.edges[:, 1]] > 2)
        expected = bool((on & at_junction).any())  # a short cycle has an edge at each of its vertices
        assert g.junction_on_short_cycle() == expected
        seen.add(expected)
    assert seen == {True, False}


def test_adding_edges_to_a_simple_graph_matches_simple_edges():
    rng = np.random.default_rng(8)
    for _ in range(300):
        g = _random_simple_graph(rng, int(rng.integers(2, 30)))
        n = g.num_vertices + int(rng.integers(1, 3))  # new vertices, as bridge adds
        new = rng.integers(0, n, (int(rng.integers(0, 6)), 2))
        if len(new) and g.num_edges and rng.random() < 0.5:
            new[0] = g.edges[int(rng.integers(0, g.num_edges))][::-1]  # an edge it already has
        expected = simple_edges(np.concatenate([g.edges, new]))
        got = g.with_edges(new, n)
        assert got.dtype == expected.dtype and np.array_equal(got, expected)


def test_the_reconnection_radius_is_the_resolutions_own():
    # delta_r is 3 l at 32^3 (measured there) and the paper's 4 l elsewhere; an option wins.
    from nervecore.refine import RESOLUTION_DEFAULTS, RefineOptions, defaults_for

    assert RESOLUTION_DEFAULTS[32]["delta_r"] == 3.0 and DEFAULTS["delta_r"] == 4.0
    assert RefineOptions.build(32).delta_r_len == pytest.approx(3.0 * 2.0 / 32)
    assert RefineOptions.build(64).delta_r_len == pytest.approx(4.0 * 2.0 / 64)
    assert RefineOptions.build(32, delta_r=4.0).delta_r_len == pytest.approx(4.0 * 2.0 / 32)
    assert defaults_for(16) == DEFAULTS
    # the public step follows the same rule: a straight gap of 3.5 l
    for r, joined in ((32, False), (64, True)):
        step = 2.0 / r
        a = line_pts([0, 0, 0], [0.5, 0, 0], step)
        b = line_pts([0.5 + 3.5 * step, 0, 0], [1.0, 0, 0], step)
        g = graph((a, False), (b, False))
        assert (reconnect(g, r).num_components == 1) is joined, r
        assert reconnect(g, r, delta_r=4.0).num_components == 1
        assert (refine(g, r).num_components == 1) is joined, r


def test_hooks_are_trimmed_only_when_asked():
    # A straight edge whose last vertex hooks off by a cube at 90 degrees: kept by default (a
    # true end that turns), cut with hooks=True.
    a = line_pts([0, 0, 0], [0.5, 0, 0])
    hooked = np.concatenate([a, [a[-1] + [0, L, 0]]])
    g = graph((hooked, False))
    assert refine(g, R).num_vertices == len(hooked)
    assert refine(g, R, hooks=True).num_vertices == len(hooked) - 1
    assert trim_hooks(g, R).num_vertices == len(hooked) - 1  # the step on its own: hook_angle 60


def test_refine_options_hold_lengths_in_grid_units():
    import dataclasses

    from nervecore.refine import RefineOptions

    o = RefineOptions.build(64, delta_r=2.0)
    assert o.delta_r_len == 2.0 * 2.0 / 64 and o.delta_p_len == DEFAULTS["delta_p"] * 2.0 / 64
    assert o.n_p == DEFAULTS["n_p"] and o.brep is DEFAULTS["brep"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.delta_r_len = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="unknown refine option"):
        RefineOptions.build(64, delta=3)
