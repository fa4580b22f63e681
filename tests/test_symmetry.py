"""The 48 signed axis permutations are exact symmetries of NerVE grids (augmentation and TTA)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nervecore
from nervecore.data import AxisSymmetry
from nervecore.data.shape import Shape
from nervecore.grid import Normalization
from nervecore.symmetry import apply_to_cubes, apply_to_grid_arrays, invert, signed_permutations

from .shapes import box_shape

MATS = signed_permutations()


def _local(grid):
    loc = np.zeros(grid.occupancy.shape + (3,))
    loc[grid.occupancy] = grid.grid_to_local(grid.occupied_points(), grid.occupied_indices())
    return loc


def test_the_group():
    assert len(MATS) == 48 and np.array_equal(MATS[0], np.eye(3))
    keys = {tuple(m.ravel()) for m in MATS}
    assert len(keys) == 48
    for m in MATS:
        assert np.allclose(m @ m.T, np.eye(3)) and set(np.abs(m).sum(0)) == {1.0}
        assert tuple((m @ MATS[5]).ravel()) in keys  # closed under composition
    # small K spreads over flips first
    assert all(np.allclose(np.abs(m), np.eye(3)) for m in MATS[:8])


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, 47), r=st.sampled_from([8, 16]))
def test_encode_commutes_with_every_symmetry(seed, which, r):
    """encode(P curves) == P(encode(curves)): occupancy, face flags and cube-local points."""
    rng = np.random.default_rng(seed)
    curves = [np.clip(np.cumsum(rng.normal(0, 0.15, (int(rng.integers(2, 12)), 3)), 0) * 0.5, -0.95, 0.95)
              for _ in range(3)]
    m = MATS[which]
    g, g2 = nervecore.encode(curves, r), nervecore.encode([c @ m.T for c in curves], r)
    occ, ori, loc = apply_to_grid_arrays(g.occupancy, g.orientation, _local(g), m)
    assert np.array_equal(occ, g2.occupancy)
    assert np.array_equal(ori, g2.orientation)
    assert np.allclose(loc, _local(g2), atol=1e-9)
    # and back
    back = apply_to_grid_arrays(occ, ori, loc, invert(m))
    assert np.array_equal(back[0], g.occupancy) and np.array_equal(back[1], g.orientation)


def test_a_flip_moves_face_flags_to_the_neighbour():
    occ = np.zeros((4, 4, 4), bool)
    occ[1:3, 1, 1] = True
    ori = np.zeros((4, 4, 4, 3), bool)
    ori[2, 1, 1, 0] = True  # the face between cubes 1 and 2 along axis 0
    flip = np.diag([-1.0, 1.0, 1.0])
    o, f, _ = apply_to_grid_arrays(occ, ori, np.zeros((4, 4, 4, 3)), flip)
    assert np.array_equal(np.argwhere(o)[:, 0], [1, 2])  # cubes 1, 2 -> 2, 1
    assert np.argwhere(f).tolist() == [[2, 1, 1, 0]]  # the same face: lower face of cube 2
    assert np.array_equal(apply_to_cubes(occ, flip), occ[::-1])


@pytest.mark.parametrize("index", [1, 7, 30, 47])
def test_axis_symmetry_augmentation(index):
    """The augmentation step moves points, normals and curves and keeps the way back."""
    box = box_shape(300, seed=index, size=(2.0, 1.0, 0.5))
    shape = Shape(points=(box.points - np.float32([1.0, 0.5, 0.25])) * 0.9, curves=[(c - [1.0, 0.5, 0.25]) * 0.9 for c in box.curves],
                  kinds=["line"] * len(box.curves), normals=np.tile(np.float32([0, 0, 1]), (300, 1)),
                  transform=Normalization(center=[1.0, 0.5, 0.25], scale=0.9))
    out = AxisSymmetry(index)(shape, np.random.default_rng(0))
    m = MATS[index]
    assert np.allclose(out.points, shape.points @ m.T.astype(np.float32), atol=1e-6)
    for a, b in zip(out.curves, shape.curves):
        assert np.allclose(a, b @ m.T)
    assert np.allclose(out.normals, shape.normals @ m.T.astype(np.float32))
    assert np.allclose(out.shape_to_source(out.points), box.points, atol=1e-5)
    drawn = {tuple(np.round(AxisSymmetry()(shape, np.random.default_rng(s)).points[0], 5)) for s in range(40)}
    assert len(drawn) > 10  # random draws spread over the group
    with pytest.raises(ValueError, match="0..47"):
        AxisSymmetry(48)
