"""The fast kernels of the post-processing hot path against plain reference formulations:
the residual-free line test, the closed-form PCA frame, the Cramer-rule Kasa fit, the loop
circle fit, the memoised chain tests and their end search, the trusted curve constructor,
the path walk's order, the corner turns and the B-spline knots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nervecore import PWL
from nervecore.curves import Curve
from nervecore.fitting import FIT_DEFAULTS, fit_bspline, path_pieces, piece_curve
from nervecore.fitting import arcs, circles
from nervecore.fitting.arcs import arc_fit
from nervecore.fitting.chain import ChainFits
from nervecore.fitting.circles import centre_fit, circle_fit, kasa, pca_frame
from nervecore.fitting.corners import turn_angles
from nervecore.fitting.fit import ok
from nervecore.fitting.lines import line_fit, line_ok

from .test_refine import L, R, random_graphs

TOL, MX = FIT_DEFAULTS["fit_tol"] * L, FIT_DEFAULTS["fit_max"] * L


@st.composite
def chains(draw, min_n: int = 2, max_n: int = 80) -> np.ndarray:
    """Noisy polyline chains: straight runs, arcs and random walks, some with repeated vertices."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    n = draw(st.integers(min_n, max_n))
    kind = draw(st.sampled_from(["line", "arc", "walk", "repeat"]))
    t = np.arange(n) * L
    if kind == "line":
        p = np.outer(t, rng.normal(size=3) / np.sqrt(3))
    elif kind == "arc":
        r = draw(st.floats(2 * L, 40 * L))
        a = t / r
        p = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)
    elif kind == "walk":
        p = np.cumsum(rng.normal(0, L, (n, 3)), axis=0)
    else:
        p = np.repeat(rng.normal(0, 0.3, (max(1, n // 3), 3)), 3, axis=0)[:n]
    return p + rng.normal(0, draw(st.sampled_from([0.0, 0.05, 0.15, 0.5])) * L, p.shape)


# ---------------------------------------------------------------------- line test
@given(chains())
def test_line_ok_is_the_line_fit_tolerance_check(p):
    expected = ok(line_fit(p).residuals, TOL, MX)
    for version in ("auto", "floats", "array"):
        assert line_ok(p, TOL, MX, version=version) == expected, version


def test_kernel_versions_are_checked():
    p = np.stack([np.arange(5.0) * L, np.zeros(5), np.zeros(5)], axis=1)
    for f in (lambda: line_ok(p, TOL, MX, version="fast"), lambda: arc_fit(p, version="fast"),
              lambda: circle_fit(p, version="fast"), lambda: centre_fit(p, version="fast")):
        with pytest.raises(ValueError, match="version"):
            f()


@given(chains(min_n=3, max_n=60), st.sampled_from([(TOL, MX), (np.inf, np.inf)]))
def test_arc_fit_in_floats_agrees_with_the_array_code(p, tols):
    assume(not np.array_equal(p[0], p[-1]))  # a range back to its start always takes the array code
    small = arc_fit(p, *tols, version="floats")
    ref = arc_fit(p, *tols, version="array")
    assert (small is None) == (ref is None)
    if ref is not None:
        assert small.kind == ref.kind
        for k in ("center", "normal", "x_axis", "radius", "angles"):
            np.testing.assert_allclose(np.asarray(small.params[k], float), np.asarray(ref.params[k], float), atol=1e-9)
        np.testing.assert_allclose(small.residuals, ref.residuals, atol=1e-12)
    auto, want = arc_fit(p, *tols), (small if len(p) <= arcs.SMALL_ARC else ref)
    assert (auto is None) == (want is None)
    if auto is not None:
        np.testing.assert_array_equal(auto.residuals, want.residuals)


def _reference_chord_plane(P, e1):
    """The plane through the chord from the offsets across it, vertex by vertex (the
    formulation :func:`nervecore.fitting.kernels.chord_plane` takes from the scatter matrix)."""
    from nervecore.fitting.kernels import perp_basis_floats

    u2, u3 = (np.array(u) for u in perp_basis_floats(e1))
    y2, y3 = P @ u2, P @ u3
    phi = 0.5 * np.arctan2(2.0 * y2 @ y3, y2 @ y2 - y3 @ y3)
    m = np.cos(phi) * u2 + np.sin(phi) * u3
    return m, np.cross(np.array(e1), m)


@given(chains(min_n=3, max_n=80))
def test_chord_plane_matches_the_per_vertex_formulation(p):
    from nervecore.fitting.kernels import chord_plane

    P = p - p[0]
    L = float(np.linalg.norm(P[-1]))
    assume(L > 1e-6 * max(1e-300, float(np.abs(P).max())))
    e1 = tuple((P[-1] / L).tolist())
    y = P - np.outer(P @ np.array(e1), e1)
    s = np.linalg.svd(y, compute_uv=False)
    assume(s[0] > 1e-6 * L and s[0] - s[1] > 1e-3 * s[0])  # else the plane is not well defined
    m, n = chord_plane(P, e1)
    rm, rn = _reference_chord_plane(P, e1)
    tol = 1e-9 * (1.0 + s[0] / (s[0] - s[1]))
    np.testing.assert_allclose(m, rm, atol=tol)
    np.testing.assert_allclose(n, rn, atol=tol)


@given(chains(min_n=29, max_n=120))
def test_long_line_test_with_its_sampled_early_exit_is_the_line_fit_check(p):
    assert line_ok(p, TOL, MX) == ok(line_fit(p).residuals, TOL, MX)


# ---------------------------------------------------------------------- PCA frame, Kasa
@given(st.integers(0, 2**31), st.integers(3, 60), st.sampled_from(["plane", "line", "point", "blob"]))
def test_pca_frame_is_orthonormal_with_the_normal_of_least_spread(seed, n, kind):
    rng = np.random.default_rng(seed)
    if kind == "plane":
        q = rng.normal(size=(n, 3)) * [1.0, 0.5, 1e-3]
    elif kind == "line":
        q = np.outer(rng.normal(size=n), rng.normal(size=3))
    elif kind == "point":
        q = np.zeros((n, 3))
    else:
        q = rng.normal(size=(n, 3))
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q = q @ rot.T
    Q -= Q.mean(axis=0)
    F = pca_frame(Q)
    assert np.all(np.isfinite(F))
    np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-9)
    w, vec = np.linalg.eigh(Q.T @ Q)
    if kind == "plane":  # a clear least direction: it is the normal
        assert abs(float(F[:, 2] @ vec[:, 0])) == pytest.approx(1.0, abs=1e-9)


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.01, 10), st.integers(3, 50), st.floats(0.2, 6.2))
def test_kasa_recovers_an_exact_circle(cx, cy, r, n, span):
    t = np.linspace(0, span, n)
    got = kasa(cx + r * np.cos(t), cy + r * np.sin(t))
    assert got is not None
    assert got[0] == pytest.approx(cx, abs=1e-6 * (r + 1)) and got[1] == pytest.approx(cy, abs=1e-6 * (r + 1))
    assert np.sqrt(got[2]) == pytest.approx(r, rel=1e-6)


def test_kasa_of_degenerate_points_is_none_or_finite():
    assert kasa(np.zeros(5), np.zeros(5)) is None  # all one point: singular
    got = kasa(np.linspace(0, 1, 5), np.zeros(5))  # collinear: singular or a huge circle
    assert got is None or all(np.isfinite(got[:2])) or not np.isfinite(got[2])


def _reference_circle_fit(pts):
    """The loop circle of circles.circle_fit with numpy's eigh and solve (the former code)."""
    q = pts[:-1]
    c0 = q.mean(axis=0)
    Q = q - c0
    _, vec = np.linalg.eigh(Q.T @ Q)
    e1, e2 = vec[:, 2], vec[:, 1]
    x, y = Q @ e1, Q @ e2
    A = np.stack([x, y, np.ones_like(x)], axis=1)
    sol = np.linalg.solve(A.T @ A, -A.T @ (x * x + y * y))
    cx, cy = -0.5 * sol[0], -0.5 * sol[1]
    return c0 + cx * e1 + cy * e2, np.sqrt(cx * cx + cy * cy - sol[2])


@given(st.integers(0, 2**31), st.integers(6, 120), st.floats(0.02, 0.8), st.sampled_from([0.0, 0.1, 0.3]))
def test_circle_fit_matches_the_eigh_and_solve_formulation(seed, n, r, noise):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    p = (np.stack([r * np.cos(t), r * np.sin(t), np.zeros(n)], axis=1) @ rot.T + rng.uniform(-0.5, 0.5, 3)
         + rng.normal(0, noise * L, (n, 3)))
    p = np.concatenate([p, p[:1]])
    centre, radius = _reference_circle_fit(p)
    for version in ("auto", "floats", "array"):
        f = circle_fit(p, version=version)
        assert f is not None and f.kind == "circle"
        np.testing.assert_allclose(f.params["center"], centre, atol=1e-9)
        assert f.params["radius"] == pytest.approx(radius, rel=1e-9)


# ---------------------------------------------------------------------- chain memo + search
@given(chains(min_n=3), st.data())
@settings(max_examples=40)
def test_chain_fits_answer_as_the_single_tests(p, data):
    fits = ChainFits(p, TOL, MX, FIT_DEFAULTS["flat_turn"])
    asked = []
    for _ in range(10):
        a = data.draw(st.integers(0, len(p) - 2))
        b = data.draw(st.integers(a + 1, len(p) - 1))
        line, arc = line_ok(p[a : b + 1], TOL, MX), arc_fit(p[a : b + 1], TOL, MX)
        assert fits.line(a, b) == line
        assert fits.arc(a, b) == (arc is not None)
        if arc is not None:
            got = fits.fit(a, b)
            assert got.kind == arc.kind and type(got.params["center"]) is np.ndarray
            np.testing.assert_array_equal(got.residuals, arc.residuals)
        asked.append((a, b, line, arc is not None))
    # memoised: the answers come back without looking at the points again
    fits.pts = fits._rows = None
    for a, b, line, arc in asked:
        assert fits.line(a, b) == line and fits.arc(a, b) == arc


@given(chains(min_n=4), st.sampled_from(["line", "arc"]), st.data())
@settings(max_examples=60)
def test_longest_ends_where_the_next_vertex_fails(p, kind, data):
    fits = ChainFits(p, TOL, MX, FIT_DEFAULTS["flat_turn"])
    n = len(p)
    s = data.draw(st.integers(0, n - 3))
    lo = min(s + (1 if kind == "line" else 2), n - 1)
    assume(lo == n - 1 or fits.ok(kind, s, lo))  # the search assumes s..lo passes
    e = fits.longest(kind, s, lo, data.draw(st.integers(1, 8)))
    assert lo <= e <= n - 1
    assert e == lo or fits.ok(kind, s, e)
    assert e == n - 1 or not fits.ok(kind, s, e + 1)


# ---------------------------------------------------------------------- trusted curves
@given(chains(min_n=3), st.booleans())
@settings(max_examples=40)
def test_fitted_curves_equal_their_checked_construction(p, closed):
    if closed:
        p = np.concatenate([p, p[:1]])
    for piece in path_pieces(p, closed, R):
        c = piece_curve(piece)
        checked = Curve(c.kind, c.params, c.closed)
        assert checked.closed == c.closed
        for k, v in checked.params.items():
            np.testing.assert_allclose(np.asarray(c.params[k], float), np.asarray(v, float), atol=1e-12)


# ---------------------------------------------------------------------- path walk order
def _reference_paths(g: PWL):
    """The path decomposition as first written: per-vertex incidence pointers, numpy flags."""
    n, m = g.num_vertices, g.num_edges
    if m == 0:
        return []
    deg = g.degrees()
    ends = g.edges.ravel()
    order = np.argsort(ends, kind="stable")
    inc = (order // 2).tolist()
    starts = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=n))]).tolist()
    used = np.zeros(m, dtype=bool)
    edges, dl, ptr = g.edges.tolist(), deg.tolist(), list(starts[:-1])

    def next_edge(v):
        while ptr[v] < starts[v + 1]:
            e = inc[ptr[v]]
            ptr[v] += 1
            if not used[e]:
                return e
        return -1

    def walk(v0, e):
        path, v = [v0], v0
        while e >= 0:
            used[e] = True
            a, b = edges[e]
            v = b if a == v else a
            path.append(v)
            if dl[v] != 2 or v == v0:
                break
            e = next_edge(v)
        return path

    out = []
    for v in range(n):
        if dl[v] != 2:
            e = next_edge(v)
            while e >= 0:
                out.append(walk(v, e))
                e = next_edge(v)
    for v in range(n):
        e = next_edge(v)
        while e >= 0:
            out.append(walk(v, e))
            e = next_edge(v)
    return out


@given(random_graphs())
def test_paths_come_in_the_reference_order(g):
    assert [p.tolist() for p in g.paths()] == _reference_paths(g)


# ---------------------------------------------------------------------- corner turns, knots
def _reference_turns(pts, closed, window):
    n = len(pts)
    if closed:
        q = pts[:-1]
        m = len(q)
        ext = np.concatenate([q, q, q])
        idx = np.arange(m, 2 * m)
    else:
        ext, idx = pts, np.arange(1, n - 1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ext, axis=0), axis=1))])
    back = np.clip(np.searchsorted(s, s[idx] - window, side="right") - 1, 0, len(ext) - 1)
    fwd = np.clip(np.searchsorted(s, s[idx] + window, side="left"), 0, len(ext) - 1)
    d1, d2 = ext[idx] - ext[back], ext[fwd] - ext[idx]
    n1, n2 = np.linalg.norm(d1, axis=1), np.linalg.norm(d2, axis=1)
    good = (n1 > 0) & (n2 > 0)
    cosang = np.ones(len(idx))
    cosang[good] = np.einsum("ij,ij->i", d1[good], d2[good]) / (n1[good] * n2[good])
    return np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))


@given(chains(min_n=4), st.booleans())
def test_turns_match_the_reference(p, closed):
    if closed:
        p = np.concatenate([p, p[:1]])
    # degrees; arccos near 1 turns a rounding difference of 1e-16 in the cosine into ~1e-6
    np.testing.assert_allclose(turn_angles(p, closed, 2 * L)[0], _reference_turns(p, closed, 2 * L), atol=1e-4)


@given(chains(min_n=5, max_n=120))
@settings(max_examples=30)
def test_bspline_knots_are_the_parameter_quantiles(p):
    c = fit_bspline(p, degree=2)
    assume(c.kind == "bspline")  # (too few distinct vertices give the fallback line)
    k, t = c.params["degree"], c.params["knots"]
    inner = t[k + 1 : len(t) - k - 1]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(s) > 0])
    u = s[keep] / s[-1]
    q = np.linspace(0, 1, len(inner) + 2)[1:-1]
    np.testing.assert_allclose(inner, np.quantile(u, q), atol=1e-12)


@given(st.integers(0, 2**31), st.integers(3, 32), st.floats(0.02, 0.8), st.floats(0.5, 6.3),
       st.sampled_from([0.0, 0.1, 0.3]))
def test_small_circle_and_centre_fits_in_floats_agree_with_the_array_code(seed, n, r, span, noise):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, span, n, endpoint=span > 6.2)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    p = (np.stack([r * np.cos(t), r * np.sin(t), np.zeros(n)], axis=1) @ rot.T + rng.uniform(-0.5, 0.5, 3)
         + rng.normal(0, noise * L, (n, 3)))
    loop = np.concatenate([p, p[:1]])
    small_c, small_m = circle_fit(loop, version="floats"), centre_fit(p, version="floats")
    ref_c, ref_m = circle_fit(loop, version="array"), centre_fit(p, version="array")
    assert (small_m is None) == (ref_m is None)
    if ref_m is not None:
        np.testing.assert_allclose(small_m, ref_m, atol=1e-9 * (1 + np.abs(ref_m).max()))
    assert (small_c is None) == (ref_c is None)
    if ref_c is not None:
        for k in ("center", "normal", "x_axis", "radius"):
            np.testing.assert_allclose(np.asarray(small_c.params[k], float), np.asarray(ref_c.params[k], float), atol=1e-9)
        np.testing.assert_allclose(small_c.residuals, ref_c.residuals, atol=1e-9)


def test_arc_fit_of_a_loop_back_to_its_start_is_a_circle_through_it():
    t = np.linspace(0, 2 * np.pi, 25)
    p = np.stack([0.3 + 0.2 * np.cos(t), 0.1 + 0.2 * np.sin(t), np.full(25, 0.05)], axis=1)
    p[-1] = p[0]
    for sub in (p, p[::2]):  # long (array code) and short
        f = arc_fit(np.concatenate([sub[:-1], p[:1]]) if len(sub) < len(p) else sub, TOL, MX)
        assert f is not None and f.kind == "circle"
        assert f.params["radius"] == pytest.approx(0.2, rel=1e-6)
        np.testing.assert_allclose(f.params["center"], [0.3, 0.1, 0.05], atol=1e-6)
        np.testing.assert_allclose(f.params["center"] + 0.2 * f.params["x_axis"], p[0], atol=1e-6)


@st.composite
def piecewise_chains(draw) -> np.ndarray:
    """Chains of straight runs and arcs joined at small kinks or tangentially (slots, bent
    lines, rounded ends), with noise: the chains the segmentation splits."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    pts = [np.zeros(3)]
    heading = 0.0
    for _ in range(draw(st.integers(2, 5))):
        n = int(rng.integers(2, 25))
        if rng.random() < 0.5:  # a straight run
            step = L * np.array([np.cos(heading), np.sin(heading), 0.0])
            pts += [pts[-1] + (k + 1) * step for k in range(n)]
        else:  # an arc turning by up to 180 degrees
            turn = rng.uniform(-np.pi, np.pi)
            for k in range(n):
                heading += turn / n
                pts.append(pts[-1] + L * np.array([np.cos(heading), np.sin(heading), 0.0]))
        heading += rng.choice([0.0, 0.0, rng.uniform(-0.5, 0.5)])  # tangent, or a small kink
    p = np.array(pts)
    return p + rng.normal(0, draw(st.sampled_from([0.0, 0.05, 0.15])) * L, p.shape)


@given(st.one_of(piecewise_chains(), chains(min_n=8)), st.booleans())
def test_neighbouring_lines_exit_changes_no_result(pts, closed):
    """The early exit for two neighbouring lines gives what the full segmentation gives."""
    import nervecore.fitting.segmentation as fitting

    if closed:
        pts = np.concatenate([pts, pts[:1]])
    fast = path_pieces(pts, closed, R)
    saved = fitting._neighbouring_lines
    fitting._neighbouring_lines = lambda kinds: False
    try:
        full = path_pieces(pts, closed, R)
    finally:
        fitting._neighbouring_lines = saved
    assert [f.kind for f, _ in fast] == [f.kind for f, _ in full]
    for (fa, sa), (fb, sb) in zip(fast, full):
        assert np.array_equal(sa, sb)
        for key in fa.params:
            assert np.allclose(np.asarray(fa.params[key], dtype=float), np.asarray(fb.params[key], dtype=float))


# ---------------------------------------------------------------------- fast paths of the fits
@given(chains(min_n=2, max_n=120), st.sampled_from([1.0, 1e-150, 1e150, 1e-300]))
def test_size_bound_is_at_least_the_largest_coordinate_or_zero(p, scale):
    from nervecore.fitting.kernels import scatter, size_bound

    P = (p - p[0]) * scale
    bound = size_bound(scatter(P))
    assert bound == 0.0 or bound >= float(np.abs(P).max())


@given(chains(min_n=3, max_n=40), st.sampled_from([(TOL, MX), (np.inf, np.inf)]))
def test_arc_fit_without_arrays_is_the_arc_fit_with_them(p, tols):
    full, light = arc_fit(p, *tols), arc_fit(p, *tols, arrays=False)
    assert (full is None) == (light is None)
    if full is not None:
        got = arcs.with_arrays(light)
        assert got.kind == full.kind
        for k, v in full.params.items():
            assert type(got.params[k]) is type(v)
            np.testing.assert_array_equal(np.asarray(got.params[k]), np.asarray(v))
        np.testing.assert_array_equal(got.residuals, full.residuals)


@given(st.integers(0, 2**31), st.integers(3, 30), st.sampled_from([0.0, 0.1, 0.3]))
def test_plane_circle_in_floats_and_with_array_products_agree(seed, n, noise):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, rng.uniform(0.5, 6.3), n)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    r = rng.uniform(0.02, 0.8)
    p = (np.stack([r * np.cos(t), r * np.sin(t), np.zeros(n)], axis=1) @ rot.T + rng.uniform(-0.5, 0.5, 3)
         + rng.normal(0, noise * L, (n, 3)))
    slow = circles.plane_circle_floats(p, products="loops")
    fast = circles.plane_circle_floats(p, products="arrays")
    fallback = circles.FALLBACK
    if slow is None or slow is fallback or fast is None or fast is fallback:
        assert (slow is None, slow is fallback) == (fast is None, fast is fallback)
        return
    np.testing.assert_allclose(fast[0], slow[0], atol=1e-12)
    np.testing.assert_allclose(np.array(fast[1]), np.array(slow[1]), atol=1e-9)
    np.testing.assert_allclose(np.array(fast[2]), np.array(slow[2]), atol=1e-12)
    np.testing.assert_allclose(fast[3:], slow[3:], atol=1e-9)
