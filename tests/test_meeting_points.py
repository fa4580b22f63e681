"""Junction positions re-estimated where the incident paths meet, and the flat-arc rule."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from nervecore import PWL, extract_curves
from nervecore.fitting import FIT_DEFAULTS, fit_path
from nervecore.fitting.meeting_points import CURVE, EPS, MAX_SHIFT, PRIOR, SIDE_VERTICES, junction_points

from .test_refine import L, R, random_graphs


def _star(meet: np.ndarray, dirs: np.ndarray, offset: np.ndarray, n: int = 8) -> PWL:
    """Straight paths of n vertices (spacing l) leaving ``meet`` along ``dirs``; the junction
    vertex sits at meet + offset (a cube point pulled off by its curves' mean)."""
    verts = [meet + offset]
    edges = []
    for d in dirs:
        prev = 0
        for k in range(1, n + 1):
            verts.append(meet + k * L * d)
            edges.append((prev, len(verts) - 1))
            prev = len(verts) - 1
    return PWL(np.array(verts), np.array(edges))


@st.composite
def stars(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    k = draw(st.integers(3, 5))
    while True:
        dirs = rng.normal(size=(k, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        cos = dirs @ dirs.T
        if np.all(np.abs(cos[np.triu_indices(k, 1)]) < 0.6):  # no two near (anti)parallel paths
            break
    meet = rng.uniform(-0.5, 0.5, 3)
    offset = rng.normal(size=3)
    offset *= draw(st.floats(0.05, 0.6)) * L / np.linalg.norm(offset)
    return _star(meet, dirs, offset), meet


def _moved(g: PWL) -> np.ndarray:
    return junction_points(g.vertices, g.paths(), g.degrees(), L)


@given(stars())
def test_junction_moves_towards_where_its_lines_meet(star):
    g, meet = star
    v = _moved(g)
    before = np.linalg.norm(g.vertices[0] - meet)
    after = np.linalg.norm(v[0] - meet)
    assert after < 0.5 * before  # the pull towards the vertex leaves a small part of the offset
    assert np.array_equal(v[1:], g.vertices[1:])  # only junctions move


@given(stars())
def test_extracted_lines_meet_at_the_moved_junction(star):
    g, meet = star
    cs = extract_curves(g, R)
    assert len(cs) == len(g.paths()) and all(c.kind == "line" for c in cs)
    v = _moved(g)
    # Every line has one end at the same shared point: the moved junction, then moved again by
    # the line-corner step onto where the whole (exact) lines cross, i.e. the true meeting point.
    near = [c.start if np.linalg.norm(c.start - v[0]) < np.linalg.norm(c.end - v[0]) else c.end for c in cs]
    assert all(np.array_equal(p, near[0]) for p in near)
    assert np.linalg.norm(near[0] - meet) < 1e-6 * L
    plain = extract_curves(g, R, snap_corners=False)  # without that step: the moved junction
    for c in plain:
        assert np.array_equal(c.start, v[0]) or np.array_equal(c.end, v[0])
        assert np.linalg.norm(c.start - meet) < 0.5 * L or np.linalg.norm(c.end - meet) < 0.5 * L


def test_exact_junction_stays_exact():
    dirs = np.eye(3)
    g = _star(np.array([0.1, 0.2, 0.3]), dirs, np.zeros(3))
    assert np.array_equal(_moved(g), g.vertices)


def test_two_collinear_paths_keep_the_along_coordinate():
    # a straight bar through a T: the bar's two halves leave the position along the bar open
    # to the stem alone; the result must stay finite and near the vertex
    dirs = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])
    off = np.array([0.3 * L, -0.3 * L, 0.0])
    g = _star(np.zeros(3), dirs, off)
    v = _moved(g)
    assert np.all(np.isfinite(v))
    assert abs(v[0, 1]) < 0.05 * L  # across the bar: back on it
    assert np.linalg.norm(v[0] - g.vertices[0]) <= MAX_SHIFT * L


@given(random_graphs())
def test_junction_points_on_random_graphs(g):
    v = _moved(g)
    before = g.vertices.copy()
    assert v.shape == g.vertices.shape and np.all(np.isfinite(v))
    shift = np.linalg.norm(v - g.vertices, axis=1)
    assert np.all(shift <= MAX_SHIFT * L * (1 + 1e-9))
    deg = g.degrees()
    assert np.all(shift[deg <= 2] == 0)  # only junctions move
    assert np.array_equal(g.vertices, before)  # the input is not changed


@given(st.floats(25.0, 60.0), st.floats(2.0, 15.0), st.booleans())
def test_flat_arcs_are_lines_or_no_primitive(length_l, turn_deg, noisy):
    """A path turning by less than flat_turn is never an arc: a line if it bows by less than
    fit_max, else freeform (a B-spline that follows it)."""
    n = int(length_l) + 1
    turn = np.radians(turn_deg)
    r = (n - 1) * L / turn
    a = np.linspace(0, turn, n)
    pts = np.stack([r * np.sin(a), r * (1 - np.cos(a)), np.zeros(n)], axis=1)
    if noisy:
        pts[1:-1] += np.random.default_rng(n).normal(0, 0.05 * L, (n - 2, 3))
    cs = fit_path(pts, False, R)
    assert all(c.kind != "arc" for c in cs)
    sagitta = r * (1 - np.cos(turn / 2))
    if sagitta > 1.2 * FIT_DEFAULTS["fit_max"] * L and turn_deg < FIT_DEFAULTS["flat_turn"]:
        assert all(c.kind != "line" for c in cs) or len(cs) > 1
    for c in cs:  # whatever it is, it follows the points
        s = c.sample(200)
        d = np.min(np.linalg.norm(s[:, None] - pts[None], axis=2), axis=1)
        assert d.max() < FIT_DEFAULTS["fit_max"] * L + 0.5 * L


def _reference_points(g: PWL) -> np.ndarray:
    """The meeting points one junction at a time, solving each 3x3 system with numpy."""
    k = SIDE_VERTICES
    deg = g.degrees()
    sides = {}
    for path in g.paths():
        inner = path[1:-1]
        for end, near in ((path[0], inner[:k]), (path[-1], inner[::-1][:k])):
            if deg[end] > 2 and len(near) >= 2:
                sides.setdefault(int(end), []).append(g.vertices[near])
    out = g.vertices.astype(np.float64).copy()
    for j, ss in sides.items():
        A, b, n = np.zeros((3, 3)), np.zeros(3), 0
        for s in ss:
            d = s[-1] - s[0]
            if not np.linalg.norm(d) > 0:
                continue
            d = d / np.linalg.norm(d)
            P = np.eye(3) - np.outer(d, d)
            bow = max(np.linalg.norm(P @ (p - s[0])) for p in s) / L  # offsets from the chord
            w = 1.0 / (EPS**2 + (CURVE * bow) ** 2)
            A, b, n = A + w * P, b + w * P @ s.mean(axis=0), n + 1
        if n < 2:
            continue
        prior = 1.0 / PRIOR**2
        x = np.linalg.solve(A + prior * np.eye(3), b + prior * g.vertices[j])
        shift = np.linalg.norm(x - g.vertices[j])
        if 1e-6 * L < shift <= MAX_SHIFT * L:
            out[j] = x
    return out


@given(st.one_of(random_graphs(), stars().map(lambda s: s[0])))
def test_vectorised_meeting_points_match_the_plain_loop(g):
    ref = _reference_points(g)
    got = _moved(g)
    moved_ref = np.any(ref != g.vertices, axis=1)
    moved_got = np.any(got != g.vertices, axis=1)
    # the same junctions move (bar the ones at either threshold, within rounding), to the same place
    both = moved_ref & moved_got
    assert np.allclose(got[both], ref[both], rtol=0, atol=1e-9)
    for j in np.flatnonzero(moved_ref != moved_got):
        shift = np.linalg.norm((got if moved_got[j] else ref)[j] - g.vertices[j])
        assert abs(shift - MAX_SHIFT * L) < 1e-9 or shift < 1e-5 * L


def test_curved_sides_barely_move_a_junction():
    # two small arcs (radius 2.5 l) and a line leaving an exact junction: the arcs' chord
    # lines miss it by most of a cube; weighted by their bow, the junction stays put
    meet = np.array([0.1, -0.2, 0.3])
    verts, edges = [meet], []
    for ang, radius in ((0.0, 2.5), (1.9, 2.5), (4.0, np.inf)):
        t = np.arange(1, 9) / radius
        a = np.array([np.cos(ang), np.sin(ang), 0.0])
        b = np.array([-np.sin(ang), np.cos(ang), 0.0])
        if np.isinf(radius):
            arc = meet + np.arange(1, 9)[:, None] * L * a
        else:
            arc = meet + radius * L * (np.sin(t)[:, None] * a + (1 - np.cos(t))[:, None] * b)
        prev = 0
        for p in arc:
            verts.append(p)
            edges.append((prev, len(verts) - 1))
            prev = len(verts) - 1
    g = PWL(np.array(verts), np.array(edges))
    assert np.linalg.norm(_moved(g)[0] - meet) < 0.25 * L  # unweighted: over a cube away
