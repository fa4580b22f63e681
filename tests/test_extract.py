"""extract_curves: primitives and splitting on hand-made graphs, shared junction points,
accuracy on encoded curves, and fuzzing (never raises on any graph)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import nervecore
from nervecore import PWL, extract_curves, refine
from nervecore.fitting import corner_indices, fit_arc, fit_bspline, fit_circle, fit_line
from nervecore.grid.corruption import corrupt

from .strategies import circles, helices, polylines
from .test_refine import L, R, graph, line_pts, random_graphs


def arc_pts(c, r, t0, t1, step=L):
    n = max(3, int(abs(t1 - t0) * r / step) + 1)
    t = np.linspace(t0, t1, n)
    return np.stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t), np.full(n, c[2])], axis=1)


def kinds(curves):
    return sorted(c.kind for c in curves)


# ---------------------------------------------------------------------- primitives
def test_single_primitives():
    assert kinds(extract_curves(graph((line_pts([0, 0, 0], [0.5, 0.2, 0.1]), False)), R)) == ["line"]
    circ = arc_pts([0, 0, 0], 0.3, 0, 2 * np.pi)[:-1]
    (c,) = extract_curves(graph((circ, True)), R)
    assert c.kind == "circle" and c.params["radius"] == pytest.approx(0.3, rel=1e-3)
    (a,) = extract_curves(graph((arc_pts([0, 0, 0], 0.3, 0, 2.0), False)), R)
    assert a.kind == "arc" and a.params["radius"] == pytest.approx(0.3, rel=1e-3)


def test_square_splits_at_its_corners_sharing_them_exactly():
    corners = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0.0]])
    pts = np.concatenate([line_pts(corners[i], corners[(i + 1) % 4])[:-1] for i in range(4)])
    cs = extract_curves(graph((pts, True)), R)
    assert kinds(cs) == ["line"] * 4
    ends = np.concatenate([[c.start, c.end] for c in cs])
    for p in corners:
        assert np.sum(np.all(ends == p, axis=1)) == 2  # each corner ends exactly two lines


def test_slot_is_line_arc_line_arc():
    rad, length = 0.15, 0.4
    top = line_pts([0, -rad, 0], [length, -rad, 0])[:-1]
    right = arc_pts([length, 0, 0], rad, -np.pi / 2, np.pi / 2)[:-1]
    bottom = line_pts([length, rad, 0], [0, rad, 0])[:-1]
    left = arc_pts([0, 0, 0], rad, np.pi / 2, 3 * np.pi / 2)[:-1]
    cs = extract_curves(graph((np.concatenate([top, right, bottom, left]), True)), R)
    assert kinds(cs) == ["arc", "arc", "line", "line"]
    for c in cs:
        if c.kind == "arc":
            assert c.params["radius"] == pytest.approx(rad, rel=0.05)
        else:
            assert c.length == pytest.approx(length, abs=3 * L)


def test_fillets_around_a_short_straight():
    # line - quarter arc - straight of ~13 l - quarter arc - line (fillet radius 4.8 l)
    rad, straight = 0.15, 0.4
    pts = np.concatenate([
        line_pts([-0.3, -rad, 0], [0, -rad, 0])[:-1],
        arc_pts([0, 0, 0], rad, -np.pi / 2, 0)[:-1],
        line_pts([rad, 0, 0], [rad, straight, 0])[:-1],
        arc_pts([0, straight, 0], rad, 0, np.pi / 2)[:-1],
        line_pts([0, straight + rad, 0], [-0.3, straight + rad, 0]),
    ])
    cs = extract_curves(graph((pts, False)), R)
    assert [c.kind for c in cs] == ["line", "arc", "line", "arc", "line"]
    for c, expected in zip(cs, [0.3, np.pi / 2 * rad, straight, np.pi / 2 * rad, 0.3]):
        assert c.length == pytest.approx(expected, abs=1.5 * L)
    for a, b in zip(cs[:-1], cs[1:]):
        assert np.allclose(a.end, b.start, rtol=0, atol=1e-12)  # shared joint (arcs: to rounding)


def test_line_through_t_junction_is_one_curve():
    bar = line_pts([0, 0, 0], [0.4, 0, 0])
    mid = len(bar) // 2
    stem = line_pts(bar[mid], bar[mid] + [0, 0.3, 0])
    v = np.concatenate([bar, stem[1:]])
    n = len(bar)
    e = [[i, i + 1] for i in range(n - 1)] + [[mid, n]] + [[n + i, n + i + 1] for i in range(len(stem) - 2)]
    cs = extract_curves(PWL(v, e), R)
    assert kinds(cs) == ["line", "line"]
    assert max(c.length for c in cs) == pytest.approx(0.4)
    stem_curve = min(cs, key=lambda c: c.length)
    assert np.array_equal(stem_curve.start, bar[mid]) or np.array_equal(stem_curve.end, bar[mid])
    assert kinds(extract_curves(PWL(v, e), R, merge_junctions=False)) == ["line"] * 3
    # a junction vertex off the merged line (noise): the stem is moved onto the line, so the
    # two curves still meet exactly
    v2 = v.copy()
    v2[mid, 2] += 0.3 * L
    cs = extract_curves(PWL(v2, e), R)
    through, stem_curve = max(cs, key=lambda c: c.length), min(cs, key=lambda c: c.length)
    a, b = through.start, through.end
    end = stem_curve.start if np.linalg.norm(stem_curve.start - v2[mid]) < L else stem_curve.end
    t = (end - a) @ (b - a) / ((b - a) @ (b - a))
    assert np.linalg.norm(a + t * (b - a) - end) < 1e-12


def test_circle_through_spoke_junctions_is_one_circle():
    ring = arc_pts([0, 0, 0], 0.3, 0, 2 * np.pi)[:-1]
    n = len(ring)
    v, e = [ring], [[i, (i + 1) % n] for i in range(n)]
    off = n
    for k in range(0, n, n // 4)[:4]:
        spoke = line_pts(ring[k], ring[k] * 1.8)[1:]
        v.append(spoke)
        e += [[k, off]] + [[off + i, off + i + 1] for i in range(len(spoke) - 1)]
        off += len(spoke)
    cs = extract_curves(PWL(np.concatenate(v), e), R)
    assert kinds(cs) == ["circle"] + ["line"] * 4


def test_freeform_chain_becomes_a_bspline_with_exact_ends():
    # a spiral: curvature changes all along and never vanishes, so no line/arc chain fits
    t = np.linspace(0, 1.5 * np.pi, 90)
    rad = 0.15 + 0.12 * t
    pts = np.stack([rad * np.cos(t), rad * np.sin(t), 0.05 * t], axis=1)
    (c,) = extract_curves(graph((pts, False)), R)
    assert c.kind == "bspline" and c.params["degree"] == 2
    assert np.array_equal(c.start, pts[0]) and np.array_equal(c.end, pts[-1])
    d = np.linalg.norm(c.sample(2000)[:, None] - pts[None], axis=2).min(axis=0)
    assert d.max() < 0.5 * L


def _polyline(turns_deg, seg: int, seed: int, r: int = 32) -> np.ndarray:
    """Straight runs of ``seg`` cubes turning by ``turns_deg`` in the plane, vertices every
    cube edge and jittered by 0.1 l (the ends exact)."""
    l = 2.0 / r
    rng = np.random.default_rng(seed)
    out, ang = [np.array([-0.9, -0.6, 0.0])], 0.0
    for t in [0.0, *turns_deg]:
        ang += np.radians(t)
        for _ in range(seg):
            out.append(out[-1] + l * np.array([np.cos(ang), np.sin(ang), 0.0]))
    pts = np.array(out)
    pts[1:-1, :2] += rng.normal(0.0, 0.1 * l, (len(pts) - 2, 2))
    return pts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shallow_corners_below_the_corner_angle_split_into_lines(seed):
    from nervecore.fitting import fit_path

    # 35 degrees: under the 45-degree corner test, so without the split a B-spline
    two = _polyline([35.0], 16, seed)
    curves = fit_path(two, closed=False, resolution=32)
    assert [c.kind for c in curves] == ["line", "line"]
    assert np.allclose(curves[0].end, curves[1].start, rtol=0, atol=1e-12)  # the cut vertex, shared
    assert np.allclose([curves[0].start, curves[1].end], two[[0, -1]], rtol=0, atol=1e-12)
    assert abs(np.linalg.norm(curves[0].end - two[16])) < 2.0 / 32  # at the true corner
    assert [c.kind for c in fit_path(two, closed=False, resolution=32, split_pieces=1)] == ["bspline"]
    # three runs: three pieces are allowed by default, two are not enough
    three = _polyline([35.0, -35.0], 16, seed)
    assert [c.kind for c in fit_path(three, closed=False, resolution=32)] == ["line"] * 3
    assert [c.kind for c in fit_path(three, closed=False, resolution=32, split_pieces=2)] == ["bspline"]
    # a turn below split_turn stays one curve
    assert [c.kind for c in fit_path(two, closed=False, resolution=32, split_turn=60.0)] == ["bspline"]


def _random_chain(seed: int, r: int = 32) -> np.ndarray:
    """Two or three lines and arcs (radius 3-7 l) with kinks of up to 40 degrees between them,
    vertices about a cube apart, jittered by 0.1 l."""
    l = 2.0 / r
    rng = np.random.default_rng(seed)
    out, ang = [np.zeros(3)], 0.0
    for _ in range(rng.integers(2, 4)):
        if rng.random() < 0.5:
            d = np.array([np.cos(ang), np.sin(ang), 0.0])
            for _ in range(rng.integers(5, 14)):
                out.append(out[-1] + d * l)
        else:
            rad, sweep = rng.uniform(3, 7) * l, rng.uniform(0.6, 2.0) * rng.choice([-1, 1])
            n = max(4, int(abs(sweep) * rad / l))
            for _ in range(n):
                ang += sweep / n
                out.append(out[-1] + np.array([np.cos(ang), np.sin(ang), 0.0]) * (abs(sweep) * rad / n))
        ang += np.radians(rng.uniform(-40, 40))
    pts = np.array(out)
    pts[1:-1, :2] += rng.normal(0.0, 0.1 * l, (len(pts) - 2, 2))
    return pts


@pytest.mark.parametrize("seed", [258, 411, 674])
def test_a_cut_inside_an_arc_is_merged_back(seed):
    from nervecore.fitting import fit_path
    from nervecore.fitting.options import FitOptions
    from nervecore.fitting.primitives import prim
    from nervecore.fitting.segmentation import path_pieces

    # the chain's sharpest turn lies inside an arc: the split cuts there, and the two pieces
    # either side of the cut are one arc again
    pts = _random_chain(seed)
    pieces = path_pieces(pts, False, 32)
    assert len(pieces) == 2 and all(p.fit.kind in ("line", "arc") for p in pieces)
    o = FitOptions.build(32, {})
    assert prim(np.concatenate([pieces[0].points, pieces[1].points[1:]]), o.fit_tol_len, o.fit_max_len, o.flat_turn) is None
    assert [c.kind for c in fit_path(pts, False, 32, split_pieces=1)] == ["bspline"]


def test_fitters_hold_ends_and_reject_degenerate_input():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(size=(30, 3)), axis=0)
    for fit in (fit_line, fit_arc):
        c, res = fit(pts)
        if c is not None:
            assert np.allclose(c.start, pts[0]) and np.allclose(c.end, pts[-1])
    assert fit_arc(np.zeros((5, 3)))[0] is None
    assert fit_circle(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 0.0]]))[0] is None
    b = fit_bspline(np.array([[0, 0, 0], [1, 0, 0.0]]))
    assert b.kind == "line"
    b = fit_bspline(np.repeat([[1.0, 2, 3]], 6, axis=0))
    assert np.all(np.isfinite(b.sample(5)))


def test_corners_of_a_zigzag():
    pts = np.concatenate([line_pts([0, 0, 0], [0.2, 0.2, 0])[:-1], line_pts([0.2, 0.2, 0], [0.4, 0, 0])[:-1],
                          line_pts([0.4, 0, 0], [0.6, 0.2, 0])])
    idx = corner_indices(pts, False, 2 * L, 45.0)
    assert np.allclose(pts[idx], [[0.2, 0.2, 0], [0.4, 0, 0]])


# ---------------------------------------------------------------------- encoded curves
@given(st.lists(st.one_of(circles(), helices(), polylines()), min_size=1, max_size=3))
@settings(max_examples=25)
def test_gt_grid_round_trip_is_close(curves):
    grid = nervecore.encode(curves, resolution=R)
    g = refine(nervecore.to_pwl(grid), R, brep=False)
    assume(g.num_edges > 0)  # (curves shorter than a cube can vanish in the refinement)
    cs = extract_curves(g, R)
    assert cs
    pred = np.concatenate([c.sample_spacing(0.25 * L) for c in cs])
    # every curve point is near a graph vertex, and every vertex near a curve: within a cube
    from scipy.spatial import cKDTree

    assert cKDTree(g.vertices).query(pred)[0].max() < 2.0 * L
    assert cKDTree(pred).query(g.vertices)[0].max() < 1.0 * L


def _benchmark():
    """benchmarks/postprocess.py as a module (the slow dev-set test runs the benchmark itself)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "postprocess.py"
    spec = importlib.util.spec_from_file_location("postprocess", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@given(st.lists(st.one_of(circles(), helices(), polylines()), min_size=1, max_size=4), st.integers(0, 1000),
       st.sampled_from([16, 64]))
@settings(max_examples=25)
def test_corrupted_grids_never_break_the_pipeline(curves, seed, r):
    grid = corrupt(nervecore.encode(curves, resolution=r), seed, drop=0.1, spurs=0.1, flips=0.1, jitter=0.5)
    g = refine(nervecore.to_pwl(grid), r)
    for c in extract_curves(g, r):
        assert np.all(np.isfinite(c.sample(9)))


@given(random_graphs(), st.sampled_from([8, 64]))
def test_extract_never_raises_on_random_graphs(g, r):
    for pwl in (g, refine(g, r)):
        for c in extract_curves(pwl, r):
            assert c.kind in ("line", "circle", "arc", "bspline")
            assert np.all(np.isfinite(c.sample(7)))


def test_fit_options_hold_lengths_in_grid_units():
    import dataclasses

    from nervecore.fitting import FIT_DEFAULTS, FitOptions

    o = FitOptions.build(32, {"fit_tol": 0.5})
    assert o.fit_tol_len == 0.5 * 2.0 / 32 and o.fit_max_len == FIT_DEFAULTS["fit_max"] * 2.0 / 32
    assert o.corner_window_len == FIT_DEFAULTS["corner_window"] * 2.0 / 32 and o.l == 2.0 / 32
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.l = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="unknown extract option"):
        FitOptions.build(32, {"tolerance": 1})
    assert FitOptions.build(32, {"tolerance": 1}, check=False) == FitOptions.build(32, {})  # fit_path ignores them


def test_empty_and_bad_input():
    assert extract_curves(PWL.empty(), R) == []
    with pytest.raises(ValueError, match="unknown extract option"):
        extract_curves(PWL.empty(), R, tolerance=1)
    with pytest.raises(TypeError):
        extract_curves([], R)


# ---------------------------------------------------------------------- dev set
@pytest.mark.slow
def test_dev_set_postprocessing_scores(abc_dev_dir):
    bench = _benchmark()
    shapes = []
    for f in sorted(abc_dev_dir.glob("*.npz")):
        with np.load(f) as d:
            shapes.append((f.stem, d["points"].astype(float), d["curves"].astype(float)))
    rows = bench.run(shapes, 64, [0], repeats=1)
    assert np.mean(rows[("clean", "refined")]["f1"]) > np.mean(rows[("clean", "baseline")]["f1"])
    assert np.mean(rows[("corrupted", "refined")]["f1"]) > 0.75


def test_a_slightly_bowed_long_edge_is_a_line_and_a_fillet_stays_an_arc():
    from nervecore.fitting import fit_path

    r = 32
    l = 2.0 / r
    t = np.linspace(0, 1, 29)
    # a straight edge 28 cubes long whose points bow by half a cube (what learned grids do)
    bowed = np.stack([t * 28 * l - 0.9, 0.5 * l * np.sin(np.pi * t), np.zeros_like(t)], axis=1)
    curves = fit_path(bowed, closed=False, resolution=r)
    assert [c.kind for c in curves] == ["line"]
    # a quarter-circle fillet of radius 2 cubes bows by 0.6 cube too, but turns 90 degrees
    a = np.linspace(0, np.pi / 2, 7)
    fillet = np.stack([2 * l * np.cos(a), 2 * l * np.sin(a), np.zeros_like(a)], axis=1)
    assert [c.kind for c in fit_path(fillet, closed=False, resolution=r)] == ["arc"]
