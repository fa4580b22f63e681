"""NerveGrid: construction checks, geometry validation, coordinates, sparse views, save/load."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import nervecore
from nervecore import NerveGrid, Normalization
from nervecore.grid import cube_centers, cube_index

from .strategies import curve_sets


def test_construction_checks_shapes_and_dtypes():
    g = NerveGrid.empty(4)
    with pytest.raises(ValueError, match="occupancy must have shape"):
        dataclasses.replace(g, occupancy=np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match="occupancy must be a bool"):
        dataclasses.replace(g, occupancy=np.zeros((4, 4, 4)))
    with pytest.raises(ValueError, match="orientation must have shape"):
        dataclasses.replace(g, orientation=np.zeros((4, 4, 4), bool))
    with pytest.raises(ValueError, match="points must be a float"):
        dataclasses.replace(g, points=np.zeros((4, 4, 4, 3), int))
    with pytest.raises(ValueError, match="occupancy_prob"):
        dataclasses.replace(g, occupancy_prob=np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="resolution"):
        NerveGrid.empty(0)
    with pytest.raises(ValueError, match="transform"):
        dataclasses.replace(g, transform="identity")
    # dataclasses.replace works and keeps the other fields.
    g2 = dataclasses.replace(g, occupancy_prob=np.full((4, 4, 4), 0.5))
    assert g2.resolution == 4 and g2.occupancy_prob.shape == (4, 4, 4)


def test_validate_finds_geometric_problems():
    g = NerveGrid.empty(4)
    g.occupancy[1, 1, 1] = True
    g.points[1, 1, 1] = g.cube_centers()[1, 1, 1]
    g.validate()
    g.orientation[1, 1, 1, 0] = True  # lower neighbour (0,1,1) is empty
    with pytest.raises(ValueError, match="joins an unoccupied cube"):
        g.validate()
    g.occupancy[0, 1, 1] = True
    g.points[0, 1, 1] = g.cube_centers()[0, 1, 1]
    g.validate()
    g.points[0, 1, 1] += [g.cube_size, 0, 0]
    with pytest.raises(ValueError, match="outside its cube"):
        g.validate()
    h = NerveGrid.empty(4)
    h.occupancy[0, 0, 0] = True
    h.orientation[0, 0, 0, 2] = True
    with pytest.raises(ValueError, match="grid boundary"):
        h.validate()


@given(st.integers(1, 64), st.data())
def test_cube_index_and_centres_agree(r, data):
    idx = np.array([data.draw(st.integers(0, r - 1)) for _ in range(3)])
    c = cube_centers(idx, r)
    assert np.array_equal(cube_index(c, r), idx)
    assert np.array_equal(cube_index(np.ones(3), r), [r - 1] * 3)  # upper boundary clamps
    assert np.array_equal(cube_index(-np.ones(3), r), [0, 0, 0])


@given(curve_sets(max_curves=2))
def test_local_grid_coordinates_round_trip(case):
    r, curves = case
    grid = nervecore.encode(curves, r)
    idx = grid.occupied_indices()
    local = grid.grid_to_local(grid.occupied_points(), idx)
    assert np.abs(local).max() <= 1.0 + 1e-9  # the network's targets lie in [-1, 1]^3
    np.testing.assert_allclose(grid.local_to_grid(local, idx), grid.occupied_points(), atol=1e-12)
    dense = grid.grid_to_local(grid.points)
    np.testing.assert_allclose(grid.local_to_grid(dense), grid.points, atol=1e-12)


def test_sparse_views_are_consistent():
    t = np.linspace(0, 2 * np.pi, 50)
    c = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), 0 * t + 0.1], 1)
    c[-1] = c[0]
    g = nervecore.encode([c], 16)
    idx = g.occupied_indices()
    assert len(idx) == g.num_occupied == len(g.occupied_points()) == len(g.occupied_orientation())
    assert np.array_equal(g.points[tuple(idx.T)], g.occupied_points())


@given(curve_sets(max_curves=2))
def test_save_load_round_trip(tmp_path_factory, case):
    r, curves = case
    grid = nervecore.encode(curves, r)
    rng = np.random.default_rng(0)
    grid = dataclasses.replace(
        grid,
        occupancy_prob=rng.random((r, r, r)),
        transform=Normalization(center=[0.1, -2.0, 3.0], scale=0.25),
    )
    path = tmp_path_factory.mktemp("grid") / "g.npz"
    grid.save(path)
    back = NerveGrid.load(path)
    assert back.resolution == r
    assert np.array_equal(back.occupancy, grid.occupancy)
    assert np.array_equal(back.orientation, grid.orientation)
    assert np.array_equal(back.points, grid.points)
    assert np.array_equal(back.occupancy_prob, grid.occupancy_prob)
    assert back.orientation_prob is None
    assert back.transform == grid.transform


def test_save_keeps_dense_points_when_needed(tmp_path):
    g = NerveGrid.empty(4)
    g.points[0, 0, 0] = [0.5, 0.5, 0.5]  # an unoccupied cube with a (network) value
    back = NerveGrid.load(g.save(tmp_path / "dense.npz"))
    assert np.array_equal(back.points, g.points)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        NerveGrid.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a nervecore grid"):
        NerveGrid.load(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot read grid file"):
        NerveGrid.load(tmp_path / "junk.npz")


def test_normalization_round_trip_and_errors():
    pts = np.random.default_rng(1).normal(size=(100, 3)) * 5 + 3
    n = nervecore.normalization_for(pts)
    g = n.to_grid(pts)
    assert np.isclose(np.abs(g).max(), 0.9)
    np.testing.assert_allclose((g.max(0) + g.min(0)) / 2, 0, atol=1e-12)
    np.testing.assert_allclose(n.to_input(g), pts)
    assert Normalization.from_dict(n.to_dict()) == n
    assert Normalization().is_identity
    with pytest.raises(ValueError, match="scale"):
        Normalization(scale=0.0)
    with pytest.raises(ValueError, match="NaN"):
        nervecore.normalization_for(np.array([[0, 0, np.nan]]))
    with pytest.raises(ValueError, match="non-empty"):
        nervecore.normalization_for(np.zeros((0, 3)))
    assert nervecore.normalization_for(np.zeros((5, 3))).scale == 1.0
