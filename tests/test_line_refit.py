"""Lines on their vertices' axis (nervecore.fitting.line_refit): ends of long line pieces move onto
the least-squares line of their interior vertices; shared ends stay shared, every curve still fits,
T junctions and corners stay."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore.fitting import FitOptions, Piece, extract_curves
from nervecore.fitting.arcs import arc_fit
from nervecore.fitting.line_refit import MAX_SHIFT, distance_to_fit, refit_line_ends
from nervecore.fitting.lines import line_fit
from nervecore.grid import PWL

R = 32
O = FitOptions.build(R, {})
L = O.l


def line_piece(pts: np.ndarray) -> Piece:
    return Piece(line_fit(pts), pts)


def straight(a, b, n, rng=None, noise=0.0):
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = a + t * (b - a)
    if rng is not None:
        pts = pts + rng.normal(0.0, noise, pts.shape)
    return pts


def off_line(p, a, b):
    """Distance of p from the infinite line through a and b."""
    d = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return float(np.linalg.norm(r - (r @ d) * d))


def ends(piece):
    return piece.points[0], piece.points[-1]


def test_a_tilted_end_moves_onto_the_axis_of_the_interior():
    """A 20-cube line whose first vertex sits 0.6 l off the edge (the start of a fillet): the
    chord tilts; after the refit both ends lie on the edge's line and the line still fits."""
    a, b = np.array([0.0, 0.0, 0.0]), np.array([20 * L, 0.0, 0.0])
    pts = straight(a, b, 21)
    pts[0] = a + [0.0, 0.6 * L, 0.0]
    (out,) = refit_line_ends([line_piece(pts)], O)
    s, e = out.fit.params["start"], out.fit.params["end"]
    assert off_line(s, a, b) < 1e-6 and off_line(e, a, b) < 1e-6
    assert float(line_fit(out.points).residuals.max()) <= O.fit_max_len
    assert np.array_equal(out.points[0], s) and np.array_equal(out.points[-1], e)


def test_an_end_shared_with_an_arc_stays_shared_and_the_arc_is_refitted():
    """A line ending in a tangent fillet arc (radius 3 l), the shared vertex 0.4 l off the line's
    axis: it moves onto the axis, the arc is refitted through it and still fits its vertices."""
    r = 3 * L
    centre = np.array([0.0, r, 0.0])
    th = np.linspace(-np.pi / 2, 0.0, 7)
    arc_pts = centre + r * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)  # from (0, 0, 0) up
    line_pts = straight(np.array([-20 * L, 0.0, 0.0]), np.zeros(3), 21)
    shared = np.array([0.0, 0.4 * L, 0.0])
    line_pts[-1] = arc_pts[0] = shared
    arc = Piece(arc_fit(arc_pts), arc_pts)
    out = refit_line_ends([line_piece(line_pts), arc], O)
    moved = out[0].fit.params["end"]
    assert np.array_equal(moved, out[1].points[0])  # still one shared point
    assert abs(moved[1]) < 1e-6  # on the line's axis (y = 0)
    assert out[1].fit.kind == "arc" and float(out[1].fit.residuals.max()) <= O.fit_max_len


def test_a_t_junction_end_on_a_through_line_stays():
    through = line_piece(straight(np.array([-10 * L, 0, 0]), np.array([10 * L, 0, 0]), 21))
    foot = np.array([0.3 * L, 0.0, 0.0])  # exactly on the through line
    stem_pts = straight(np.array([0.0, 15 * L, 0.0]), np.array([0.0, 0.0, 0.0]), 16)
    stem_pts[-1] = foot  # the stem's chord is tilted by the foot
    out = refit_line_ends([through, line_piece(stem_pts)], O)
    assert np.array_equal(out[1].points[-1], foot)
    assert off_line(out[1].points[0], np.array([0.0, 15 * L, 0]), np.zeros(3)) < 0.3 * L + 1e-9


def test_a_t_junction_follows_its_moved_through_line():
    """The through line's free end is tilted by 0.6 l: the line moves onto its axis, and the
    stem's foot moves with it, staying exactly on the line (and the stem still fits)."""
    a, b = np.array([-10 * L, 0, 0]), np.array([10 * L, 0, 0])
    bar = straight(a, b, 21)
    bar[0] = a + [0.0, 0.6 * L, 0.0]
    through = line_piece(bar)
    chord = through.fit.params
    foot = chord["start"] + 0.55 * (chord["end"] - chord["start"])  # on the tilted chord
    stem = straight(np.array([foot[0], 15 * L, 0.0]), foot, 16)
    stem[-1] = foot
    out = refit_line_ends([through, line_piece(stem)], O)
    s, e = out[0].fit.params["start"], out[0].fit.params["end"]
    assert off_line(s, a, b) < 1e-6 and off_line(e, a, b) < 1e-6  # the bar moved onto its axis
    new_foot = out[1].points[-1]
    assert not np.array_equal(new_foot, foot)
    t = (new_foot - s) @ (e - s) / ((e - s) @ (e - s))
    assert np.linalg.norm(s + t * (e - s) - new_foot) < 1e-12  # still exactly on the bar
    assert np.array_equal(out[1].fit.params["end"], new_foot)
    assert float(line_fit(out[1].points).residuals.max()) <= O.fit_max_len


def test_corners_of_crossing_lines_are_left_to_line_corners():
    a = straight(np.array([16 * L, 0, 0]), np.zeros(3), 17)
    b = straight(np.zeros(3), np.array([0, 16 * L, 0]), 17)
    a[-1] = b[0] = np.array([0.4 * L, 0.4 * L, 0.0])
    out = refit_line_ends([line_piece(a), line_piece(b)], O)
    assert np.array_equal(out[0].points[-1], a[-1]) and np.array_equal(out[1].points[0], b[0])


def test_a_move_beyond_max_shift_or_breaking_a_fit_is_not_made():
    """An end vertex 3 l off the axis stays; so does one whose move would break its arc."""
    a, b = np.zeros(3), np.array([20 * L, 0.0, 0.0])
    pts = straight(a, b, 21)
    pts[0] = [0.0, 3 * L, 0.0]
    (out,) = refit_line_ends([line_piece(pts)], O)
    assert np.array_equal(out.points[0], pts[0]) and MAX_SHIFT < 3


def test_a_move_that_would_break_a_short_line_ending_there_is_dropped():
    """The shared end sits 0.95 l off the long line's axis; moving it would leave the short
    line's chord 0.9 l from its middle vertex (over fit_max), so the point stays."""
    shared = np.array([0.0, 0.95 * L, 0.0])
    long_pts = straight(np.array([-20 * L, 0.0, 0.0]), np.zeros(3), 21)
    long_pts[-1] = shared
    short_pts = np.array([shared, [0.05 * L, 0.95 * L, 0.0], [10 * L, 0.95 * L, 0.0]])
    out = refit_line_ends([line_piece(long_pts), line_piece(short_pts)], O)
    assert np.array_equal(out[0].points[-1], shared) and np.array_equal(out[1].points[0], shared)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.floats(0.0, 0.2), st.integers(0, 2**16))
def test_refit_keeps_shared_ends_shared_and_every_curve_fitting(n_sides, noise, seed):
    """A random open polyline of long line sides (random turns) with noisy vertices and ends
    jittered: after the refit, ends that were shared are still shared, no end moved more than
    MAX_SHIFT l, and every line still fits its vertices within fit_max."""
    rng = np.random.default_rng(seed)
    corners = np.cumsum(rng.normal(size=(n_sides + 1, 3)) * 10 * L, axis=0)
    pieces = []
    for i in range(n_sides):
        n = int(np.linalg.norm(corners[i + 1] - corners[i]) / L) + 2
        pts = straight(corners[i], corners[i + 1], max(n, 5), rng, noise * L)
        pieces.append(pts)
    for i in range(n_sides - 1):  # shared ends, jittered by up to ~0.4 l
        j = corners[i + 1] + rng.uniform(-0.25, 0.25, 3) * L
        pieces[i][-1] = pieces[i + 1][0] = j
    pieces[0][0] = corners[0] + rng.uniform(-0.25, 0.25, 3) * L
    pieces[-1][-1] = corners[-1] + rng.uniform(-0.25, 0.25, 3) * L
    before = [line_piece(p) for p in pieces]
    before = [p for p in before if float(p.fit.residuals.max()) <= O.fit_max_len]
    if not before:
        return
    after = refit_line_ends(before, O)
    for x, y in zip(before, after):
        assert float(line_fit(y.points).residuals.max()) <= O.fit_max_len + 1e-12
        for p0, p1 in zip(ends(x), ends(y)):
            assert np.linalg.norm(p1 - p0) <= MAX_SHIFT * L + 1e-12
        assert np.array_equal(y.fit.params["start"], y.points[0]) and np.array_equal(y.fit.params["end"], y.points[-1])
    for i in range(len(before)):
        for j in range(len(before)):
            for si in range(2):
                for sj in range(2):
                    if i != j and np.array_equal(ends(before[i])[si], ends(before[j])[sj]):
                        assert np.array_equal(ends(after[i])[si], ends(after[j])[sj])


def test_extract_curves_fits_a_long_edge_with_a_tilted_end_on_its_axis():
    """A long straight path between two junction-free ends whose first two vertices bow by half
    a cube: with the refit (the default) the line lies on the edge; without it, it tilts."""
    rng = np.random.default_rng(1)
    a, b = np.array([-0.6, 0.1, 0.2]), np.array([0.6, 0.1, 0.2])
    v = straight(a, b, 20, rng, 0.05 * L)
    v[0, 1] += 0.6 * L
    v[1, 1] += 0.3 * L
    pwl = PWL(v, np.stack([np.arange(19), np.arange(1, 20)], axis=1))
    on = extract_curves(pwl, R)
    off = extract_curves(pwl, R, line_axes=False)
    assert [c.kind for c in on] == ["line"] and [c.kind for c in off] == ["line"]
    worst = lambda c: max(off_line(c.params[k], a, b) for k in ("start", "end"))  # noqa: E731
    assert worst(on[0]) < 0.15 * L < 0.5 * L < worst(off[0])


@settings(max_examples=30)
@given(st.sampled_from(["line", "arc", "circle"]), st.integers(0, 2**16))
def test_distance_to_fit_matches_dense_sampling(kind, seed):
    """distance_to_fit (closed forms) against the nearest of 20001 samples of the curve."""
    rng = np.random.default_rng(seed)
    if kind == "line":
        a, b = rng.normal(size=3), rng.normal(size=3)
        fit = line_fit(np.array([a, (a + b) / 2, b]))
        dense = a + np.linspace(0, 1, 20001)[:, None] * (b - a)
    else:
        r = rng.uniform(0.2, 1.0)
        th = np.linspace(0.0, rng.uniform(0.5, 5.0) if kind == "arc" else 2 * np.pi, 40)
        pts = np.stack([r * np.cos(th), r * np.sin(th), 0 * th], axis=1) + rng.normal(size=3)
        fit = arc_fit(pts)
        assert fit is not None and fit.kind == kind
        q = fit.params
        y = np.cross(q["normal"], q["x_axis"])
        t = np.linspace(q["angles"][0], q["angles"][1] if kind == "arc" else q["angles"][0] + 2 * np.pi, 20001)
        dense = q["center"] + q["radius"] * (np.cos(t)[:, None] * q["x_axis"] + np.sin(t)[:, None] * y)
    p = rng.normal(size=3)
    ref = float(np.linalg.norm(dense - p, axis=1).min())
    assert abs(distance_to_fit(fit, p) - ref) < 1e-3
