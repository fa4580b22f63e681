"""Ground-truth encoding: geometric invariants (property-based) and exact hand-checked cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import nervecore
from nervecore.metrics import resample

from .strategies import circles, curve_sets, resolutions


def _union_find_groups(cube_sets: list[set]) -> int:
    parent = list(range(len(cube_sets)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(cube_sets)):
        for j in range(i + 1, len(cube_sets)):
            if cube_sets[i] & cube_sets[j]:
                parent[find(i)] = find(j)
    return len({find(i) for i in range(len(cube_sets))})


def _cubes(grid) -> set:
    return set(map(tuple, grid.occupied_indices().tolist()))


def _same_grid(a, b) -> None:
    assert np.array_equal(a.occupancy, b.occupancy)
    assert np.array_equal(a.orientation, b.orientation)
    np.testing.assert_allclose(a.points, b.points, atol=1e-9 * a.cube_size)


@given(curve_sets())
def test_grid_is_valid(case):
    r, curves = case
    grid = nervecore.encode(curves, r)
    grid.validate()  # flags only between occupied cubes, points inside their cubes
    assert grid.num_occupied >= 1
    assert not grid.orientation[0, :, :, 0].any() and not grid.orientation[:, 0, :, 1].any()


@given(curve_sets())
def test_every_curve_is_one_connected_chain(case):
    r, curves = case
    for c in curves:
        pwl = nervecore.to_pwl(nervecore.encode([c], r))
        assert pwl.num_components == 1


@given(curve_sets())
def test_components_match_curves_sharing_cubes(case):
    r, curves = case
    expected = _union_find_groups([_cubes(nervecore.encode([c], r)) for c in curves])
    assert nervecore.to_pwl(nervecore.encode(curves, r)).num_components == expected


@given(curve_sets())
def test_pwl_stays_within_a_cube_diagonal_of_the_curve(case):
    r, curves = case
    l = 2.0 / r
    pwl = nervecore.to_pwl(nervecore.encode(curves, r))
    dense = np.concatenate([resample(c, l / 20) for c in curves])
    d, _ = cKDTree(dense).query(pwl.sample(l / 10))
    assert d.max() <= np.sqrt(3) * l + l / 20  # + the resampling step of the reference curve


@given(curve_sets())
def test_invariant_to_reversal_and_order(case):
    r, curves = case
    base = nervecore.encode(curves, r)
    _same_grid(base, nervecore.encode([c[::-1] for c in curves], r))
    _same_grid(base, nervecore.encode(curves[::-1], r))


@given(curve_sets(max_curves=1))
def test_occupancy_is_the_union_of_single_curves(case):
    r, curves = case
    both = nervecore.encode(curves + curves, r)  # a curve given twice changes nothing
    _same_grid(both, nervecore.encode(curves, r))


@given(circles(), resolutions)
def test_closed_curve_points_lie_on_the_curve(circle, r):
    grid = nervecore.encode([circle], r)
    pts = grid.occupied_points()
    dense = resample(circle, 1e-4)
    d, _ = cKDTree(dense).query(pts)
    # Single-run cubes hold a point of the curve (up to the chord error of the dense sampling);
    # cubes crossed twice hold a mean of two curve points, still within the cube.
    assert np.median(d) < 1e-3
    assert d.max() <= np.sqrt(3) * grid.cube_size


@given(st.integers(8, 128), st.data())
def test_long_segment_crosses_every_cube_on_its_way(r, data):
    # An axis-parallel segment through cube interiors occupies exactly the cubes it spans.
    l = 2.0 / r
    y, z = (data.draw(st.integers(0, r - 1)) + 0.5) * l - 1, (data.draw(st.integers(0, r - 1)) + 0.3) * l - 1
    i0, i1 = sorted(data.draw(st.lists(st.integers(0, r - 1), min_size=2, max_size=2, unique=True)))
    seg = np.array([[(i0 + 0.5) * l - 1, y, z], [(i1 + 0.5) * l - 1, y, z]])
    grid = nervecore.encode([seg], r)
    assert grid.num_occupied == i1 - i0 + 1
    assert grid.orientation[..., 0].sum() == i1 - i0
    pwl = nervecore.to_pwl(grid)
    assert pwl.num_edges == i1 - i0 and pwl.num_components == 1


def test_diagonal_through_cube_corners_stays_connected():
    r = 8
    seg = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])  # passes through every cube corner on the diagonal
    grid = nervecore.encode([seg], r)
    pwl = nervecore.to_pwl(grid)
    assert pwl.num_components == 1
    assert np.array_equal(np.bincount(pwl.degrees()), [0, 2, grid.num_occupied - 2])
    # r diagonal cubes + 2 intermediate cubes per corner crossing (r - 1 corners)
    assert grid.num_occupied == r + 2 * (r - 1)
    grid.validate()
    # Deterministic and reversal-invariant choice of intermediate cubes.
    rev = nervecore.encode([seg[::-1]], r)
    assert np.array_equal(rev.occupancy, grid.occupancy)


def test_edge_crossing_in_a_plane():
    r = 4
    seg = np.array([[-1.0, -1.0, 0.1], [1.0, 1.0, 0.1]])  # crosses cube edges (x and y planes at once)
    grid = nervecore.encode([seg], r)
    assert grid.num_occupied == r + (r - 1)
    assert nervecore.to_pwl(grid).num_components == 1


def test_cube_point_is_the_arc_length_midpoint():
    r = 4  # l = 0.5; cube (2, 2, 2) spans [0, 0.5]^3
    curve = np.array([[0.1, 0.1, 0.1], [0.4, 0.1, 0.1], [0.4, 0.4, 0.1]])  # L-shape inside one cube
    grid = nervecore.encode([np.concatenate([[[-0.4, 0.1, 0.1]], curve, [[0.4, 0.9, 0.1]]])], r)
    # Inside cube (2,2,2): from (0,0.1,0.1) to (0.4,0.1,0.1) to (0.4,0.5,0.1): length 0.8, midpoint (0.4,0.1,0.1)
    np.testing.assert_allclose(grid.points[2, 2, 2], [0.4, 0.1, 0.1], atol=1e-12)


def test_open_curve_end_point_becomes_the_cube_point():
    r = 4
    curve = np.array([[0.1, 0.2, 0.3], [0.9, 0.2, 0.3]])
    grid = nervecore.encode([curve], r)
    np.testing.assert_allclose(grid.points[2, 2, 2], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(grid.points[3, 2, 2], [0.9, 0.2, 0.3])


def test_corner_shared_by_three_curves_takes_the_vertex():
    r = 8
    v = np.array([0.03, -0.02, 0.01])
    curves = [np.stack([v, v + d]) for d in np.eye(3) * 0.7]
    grid = nervecore.encode(curves, r)
    np.testing.assert_allclose(grid.points[tuple(nervecore.grid.cube_index(v, r))], v)
    pwl = nervecore.to_pwl(grid)
    assert pwl.degrees().max() == 3 and pwl.num_components == 1


def test_two_pieces_in_one_cube_average_their_midpoints():
    r = 4  # cube (2,2,2) = [0, 0.5]^3; both curves pass through it, their end points lie elsewhere
    a = np.array([[0.3, 0.1, -0.9], [0.3, 0.1, 0.9]])
    b = np.array([[0.1, -0.9, 0.4], [0.1, 0.9, 0.4]])
    grid = nervecore.encode([a, b], r)
    # Midpoints of the parts in the cube: a -> (0.3, 0.1, 0.25), b -> (0.1, 0.25, 0.4)
    np.testing.assert_allclose(grid.points[2, 2, 2], [0.2, 0.175, 0.325], atol=1e-12)


def test_closed_curve_wrap_around_run_is_one_piece():
    # A square loop starting in the middle of a cube: its first and last runs are one piece.
    r = 2
    sq = np.array([[0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [-0.5, -0.5, 0.5], [-0.5, 0.5, 0.5], [0.5, 0.5, 0.5]])
    grid = nervecore.encode([sq], r)
    assert grid.num_occupied == 4
    # Cube (1,1,1) holds the piece (0, 0.5) -> (0.5, 0.5) -> (0.5, 0): its midpoint is the corner.
    np.testing.assert_allclose(grid.points[1, 1, 1], [0.5, 0.5, 0.5], atol=1e-12)
    pwl = nervecore.to_pwl(grid)
    assert pwl.num_edges == 4 and set(pwl.degrees().tolist()) == {2}


def test_degenerate_inputs_are_deterministic():
    r = 8
    p = np.array([[0.25, 0.25, 0.25]])  # a grid corner
    for curves in ([p], [np.repeat(p, 5, axis=0)], [np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])]):
        g1, g2 = nervecore.encode(curves, r), nervecore.encode(curves, r)
        assert g1.num_occupied == 1
        _same_grid(g1, g2)
        g1.validate()
    assert nervecore.encode([], r).num_occupied == 0
    # Along the boundary faces of the grid.
    edge = np.array([[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, -1.0]])
    grid = nervecore.encode([edge], r).validate()
    assert nervecore.to_pwl(grid).num_components == 1


def test_accepts_a_stacked_array_of_curves():
    t = np.linspace(0, 1, 64)
    stacked = np.stack([np.stack([t - 0.5, 0 * t, 0 * t], 1), np.stack([0 * t, t - 0.5, 0 * t + 0.3], 1)])
    _same_grid(nervecore.encode(stacked, 16), nervecore.encode(list(stacked), 16))


@pytest.mark.parametrize(
    "curves, message",
    [
        ([np.array([[0.0, 0.0, np.nan], [0.1, 0.1, 0.1]])], "curve 0: contains NaN"),
        ([np.zeros((2, 3)), np.array([[0.0, 0.0, np.inf], [0.1, 0.1, 0.1]])], "curve 1: contains NaN or inf"),
        ([np.zeros((3, 2))], r"curve 0: must have shape \(n, 3\)"),
        ([np.zeros((0, 3))], "curve 0: is empty"),
        ([np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]])], "curve 0: leaves the grid"),
        ([["a", "b", "c"]], "curve 0: cannot be read"),
        (np.zeros((5, 3)), "wrap a single polyline in a list"),
        (42, "sequence of"),
    ],
)
def test_bad_input_raises_a_clear_error(curves, message):
    with pytest.raises(ValueError, match=message):
        nervecore.encode(curves, 16)


@pytest.mark.parametrize("r", [0, -3, 2.5, True, "32"])
def test_bad_resolution(r):
    with pytest.raises(ValueError, match="resolution"):
        nervecore.encode([np.zeros((2, 3))], r)


@settings(max_examples=20)
@given(curve_sets())
def test_input_curves_are_not_modified(case):
    r, curves = case
    copies = [c.copy() for c in curves]
    nervecore.encode(curves, r)
    for a, b in zip(curves, copies):
        assert np.array_equal(a, b)
