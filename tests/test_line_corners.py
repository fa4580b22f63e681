"""Line corners from whole lines (nervecore.fitting.line_corners): corners of line pieces move to
where their least-squares lines meet, every line still fits its vertices, shared ends stay shared."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore.fitting import FitOptions, Piece, extract_curves
from nervecore.fitting.fit import Fit
from nervecore.fitting.line_corners import (MAX_SHIFT, nearest_point_to_lines, principal_line,
                                            principal_lines, snap_line_corners)
from nervecore.fitting.lines import line_fit
from nervecore.grid import PWL

R = 32
O = FitOptions.build(R, {})
L = O.l


def line_piece(pts: np.ndarray) -> Piece:
    return Piece(line_fit(pts), pts)


def side(a, b, n, rng, noise):
    """n vertices from a to b with noise across the line, the ends exactly a and b."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = a + t * (b - a) + rng.normal(0.0, noise, (n, 3))
    pts[0], pts[-1] = a, b
    return pts


def test_grouped_nearest_points_are_each_groups_nearest_point():
    from nervecore.fitting.line_corners import _nearest_points

    rng = np.random.default_rng(3)
    centres, dirs = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    groups = [[0, 1], [2, 3, 4], [5, 6, 0]]
    prior = rng.normal(size=(3, 3))
    got = _nearest_points(centres, dirs, groups, prior)
    for g, x, p in zip(groups, got, prior):
        assert np.allclose(x, nearest_point_to_lines(centres[g], dirs[g], p), atol=1e-9)


def test_nearest_point_to_two_crossing_lines_is_their_crossing():
    c = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    d = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert np.allclose(nearest_point_to_lines(c, d, np.array([5.0, 5.0, 5.0])), [1.0, 0.0, 0.0], atol=1e-5)
    centre, direction = principal_line(np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]))
    assert np.allclose(centre, [1.0, 0, 0]) and abs(abs(direction[0]) - 1.0) < 1e-12


@settings(max_examples=30)
@given(st.lists(st.integers(2, 12), min_size=1, max_size=6), st.integers(0, 2**16))
def test_principal_lines_is_principal_line_of_each_set(sizes, seed):
    """The batched eigh form (fast path) against the SVD of each set (reference)."""
    rng = np.random.default_rng(seed)
    sets = [rng.normal(size=(n, 3)) * [3.0, 1.0, 0.2] + rng.normal(size=3) for n in sizes]
    centres, dirs = principal_lines(sets)
    for s, c, d in zip(sets, centres, dirs):
        c0, d0 = principal_line(s)
        assert np.allclose(c, c0) and np.allclose(abs(d @ d0), 1.0, atol=1e-6)


@settings(max_examples=40)
@given(st.floats(30.0, 150.0), st.floats(-0.45, 0.45), st.floats(-0.45, 0.45), st.integers(0, 2**16))
def test_a_corner_off_its_lines_moves_to_their_crossing(angle, du, dv, seed):
    """Two straight sides 16 cubes long meeting at a corner vertex up to ~0.6 l off the true
    corner: the shared end moves to where the sides' lines cross, both still fit, still shared."""
    rng = np.random.default_rng(seed)
    corner = np.array([0.1, -0.2, 0.05])
    a = np.radians(angle)
    u, v = np.array([1.0, 0.0, 0.0]), np.array([np.cos(a), np.sin(a), 0.0])
    off = corner + (du * u + dv * np.array([0.0, 1.0, 0.0])) * L
    p1 = side(corner + 16 * L * u, corner, 17, rng, 0.03 * L)  # the sides run to the true corner,
    p2 = side(corner, corner + 16 * L * v, 17, rng, 0.03 * L)
    p1[-1] = p2[0] = off  # and their shared vertex sits off it
    out = snap_line_corners([line_piece(p1), line_piece(p2)], O)
    end1, start2 = out[0].fit.params["end"], out[1].fit.params["start"]
    assert np.array_equal(end1, start2)  # still one shared point
    # where the sides' lines cross, up to their noise (0.03 l), amplified at shallow angles
    assert np.linalg.norm(end1 - corner) < 0.1 * L / np.sin(a)
    for p in out:
        assert float(line_fit(p.points).residuals.max()) <= O.fit_max_len


def test_ends_shared_with_an_arc_and_short_lines_stay():
    rng = np.random.default_rng(0)
    b = np.array([16 * L, 0.0, 0.0])
    off = np.array([0.3 * L, 0.3 * L, 0.0])
    long_line = line_piece(side(b, off, 17, rng, 0.0))
    short = line_piece(np.array([off, off + [0.0, L, 0.0], off + [0.0, 2 * L, 0.0]]))
    out = snap_line_corners([long_line, short], O)
    assert np.array_equal(out[0].fit.params["end"], off) and np.array_equal(out[1].fit.params["start"], off)
    arc_fit = Fit("arc", {}, np.zeros(3))
    arc = Piece(arc_fit, np.array([off, off + [0.0, L, L], off + [0.0, 2 * L, 0.0]]))
    out = snap_line_corners([long_line, arc], O)
    assert np.array_equal(out[0].fit.params["end"], off)


def test_a_move_that_breaks_the_fit_or_goes_too_far_is_not_made():
    """A corner vertex 3 l from the sides' crossing stays where it is."""
    corner = np.zeros(3)
    u, v = np.array([1.0, 0, 0]), np.array([0.0, 1.0, 0])
    off = corner + np.array([1.0, 1.0, 0.0]) * 3 * L / np.sqrt(2)
    p1 = np.concatenate([corner + np.linspace(16 * L, L, 16)[:, None] * u, off[None]])
    p2 = np.concatenate([off[None], corner + np.linspace(L, 16 * L, 16)[:, None] * v])
    out = snap_line_corners([line_piece(p1), line_piece(p2)], O)
    assert np.array_equal(out[0].fit.params["end"], off)
    assert MAX_SHIFT * L < 3 * L


def square_pwl(offset: float) -> PWL:
    """A square loop of side 24 cubes whose 4 corner vertices sit ``offset`` l inside."""
    s = 24 * L
    corners = np.array([[0, 0, 0], [s, 0, 0], [s, s, 0], [0, s, 0]], dtype=float)
    inward = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]], dtype=float) / np.sqrt(2)
    verts = []
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        verts.append(a + offset * L * inward[i])
        verts += [a + t * (b - a) for t in np.linspace(0, 1, 25)[1:-1]]
    v = np.array(verts)
    e = np.stack([np.arange(len(v)), (np.arange(len(v)) + 1) % len(v)], axis=1)
    return PWL(v, e), corners


def test_extract_puts_the_corners_of_a_square_where_its_sides_meet():
    pwl, corners = square_pwl(0.5)
    snapped = extract_curves(pwl, R)
    plain = extract_curves(pwl, R, snap_corners=False)
    assert [c.kind for c in snapped] == ["line"] * 4 and [c.kind for c in plain] == ["line"] * 4

    def worst(curves):
        ends = np.array([c.params[k] for c in curves for k in ("start", "end")])
        return max(np.linalg.norm(ends - c, axis=1).min() for c in corners)

    assert worst(plain) > 0.3 * L and worst(snapped) < 1e-6
