"""Surface variation as input channels (``ModelConfig.crease_features``): the fast path against
the plain reference, the invariants of the indicator, and a network that gains the channels
without changing what it computes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.network import ModelConfig, backend_class, init_weights, prepare_inputs
from nervecore.network.config import CREASE_RADII, CREASE_SCALE
from nervecore.network.variation import cloud_variation, surface_variation
from nervecore.network.widen import add_crease_inputs
from nervecore.symmetry import signed_permutations

from .shapes import box_shape


def _cloud(seed: int, n: int) -> np.ndarray:
    """Points on two planes meeting at a right angle plus a loose blob: planes, a crease and clutter."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, 3))
    a[: n // 3, 2] = 0.0
    a[n // 3 : 2 * n // 3, 0] = 0.0
    return a


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 400), radius=st.floats(0.05, 0.6))
def test_the_fast_path_matches_the_ball_query_reference(seed, n, radius):
    cloud = _cloud(seed, n)
    fast, fast_counts = cloud_variation(cloud, [radius, radius / 2], return_counts=True)
    for c, r in enumerate((radius, radius / 2)):
        ref, counts = surface_variation(cloud, r)
        assert counts.min() >= 1  # every ball holds its centre
        np.testing.assert_allclose(fast[:, c], ref, atol=1e-6)
        np.testing.assert_array_equal(fast_counts[:, c], counts)


def test_planes_read_zero_and_a_crease_reads_high():
    g = np.linspace(-1, 1, 41)
    plane = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)
    v = cloud_variation(plane, [0.2])[:, 0]
    assert np.abs(v).max() < 1e-6
    half = plane[plane[:, 0] <= 0]
    wall = half[:, [2, 1, 0]] * [1, 1, -1]  # the plane x = 0, z >= 0
    corner = np.concatenate([half, wall])
    v = cloud_variation(corner, [0.2])[:, 0]
    on_crease = (np.abs(corner[:, 0]) < 1e-9) & (np.abs(corner[:, 2]) < 1e-9) & (np.abs(corner[:, 1]) < 0.7)
    far = (np.abs(corner[:, 0]) > 0.5) | (corner[:, 2] > 0.5)
    assert v[on_crease].min() > 0.04 and np.abs(v[far]).max() < 1e-6
    assert v.max() <= 1 / 3 + 1e-6


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), index=st.integers(0, 47), shift=st.floats(-0.5, 0.5))
def test_variation_survives_isometries_and_order(seed, index, shift):
    cloud = _cloud(seed, 300)
    base = cloud_variation(cloud, [0.3])
    moved = cloud @ signed_permutations()[index].T + shift
    order = np.random.default_rng(seed).permutation(len(cloud))
    np.testing.assert_allclose(cloud_variation(moved[order], [0.3]), base[order], atol=1e-6)


def test_inputs_carry_the_neighbours_channels_after_the_coordinates():
    config = ModelConfig(resolution=16, width=8, crease_features=True)
    assert config.in_features == 6 + len(CREASE_RADII)
    inputs = prepare_inputs(box_shape(3000, seed=1).points, config)
    assert inputs.features.shape[-1] == config.in_features
    plain = prepare_inputs(box_shape(3000, seed=1).points, dataclasses.replace(config, crease_features=False))
    np.testing.assert_array_equal(inputs.features[..., :6], plain.features)
    cube = 2.0 / config.resolution
    want = CREASE_SCALE * cloud_variation(inputs.points, [f * cube for f in CREASE_RADII])
    np.testing.assert_allclose(inputs.variation, want)
    # each neighbour row carries that neighbour's channels; the point itself is its first neighbour
    np.testing.assert_allclose(inputs.features[:, 0, 6:], want)
    assert plain.variation is None


@pytest.mark.parametrize("separate", [False, True])
def test_added_channels_start_at_zero_and_change_nothing(separate):
    config = ModelConfig(resolution=8, width=8, separate_encoders=separate)
    w = init_weights(config, 3)
    wide, ww = add_crease_inputs(w, config)
    assert wide == dataclasses.replace(config, crease_features=True)
    pts = box_shape(800, seed=2).points
    out_a = backend_class("numpy")(config, weights=w).predict_inputs(prepare_inputs(pts, config))
    out_b = backend_class("numpy")(wide, weights=ww).predict_inputs(prepare_inputs(pts, wide))
    for key in ("occupancy_prob", "orientation_prob", "points"):
        np.testing.assert_allclose(np.asarray(getattr(out_a, key)), np.asarray(getattr(out_b, key)), atol=1e-5)
    with pytest.raises(ValueError, match="already has crease_features"):
        add_crease_inputs(ww, wide)


def test_symmetric_copies_reuse_the_channels_and_match_fresh_ones():
    config = ModelConfig(resolution=8, width=8, crease_features=True)
    model = backend_class("numpy")(config, weights=init_weights(config, 4))
    pts = box_shape(900, seed=3).points
    grid_tta = model.predict(pts, tta=4)
    assert grid_tta.occupancy.shape == (8, 8, 8)
    from nervecore.network.inputs import _inputs_from_neighbours, _prepare

    inputs, nn = _prepare(pts, config)
    m = signed_permutations()[3]
    reused = _inputs_from_neighbours(inputs.points @ m.T, nn, config, inputs.transform, variation=inputs.variation)
    fresh = _inputs_from_neighbours(inputs.points @ m.T, nn, config, inputs.transform)
    np.testing.assert_allclose(reused.features, fresh.features, atol=1e-5)


def test_the_config_option_is_checked():
    with pytest.raises(ValueError, match="crease_features"):
        ModelConfig(crease_features="yes")
    assert ModelConfig.from_dict(ModelConfig(crease_features=True).to_dict()).crease_features


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), rank=st.integers(0, 3), scale=st.floats(1e-6, 10.0))
def test_the_closed_form_smallest_eigenvalue_matches_eigvalsh(seed, rank, scale):
    from nervecore.network.variation import _smallest_eigenvalue

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(64, 5, 3)) * scale
    if rank < 3:  # flat (rank 2), line-like (rank 1) or single-point (rank 0) neighbourhoods
        x[..., rank:] = 0.0
    cov = np.einsum("nki,nkj->nij", x, x) / 5
    cov[:4] = np.eye(3) * scale  # isotropic: all three eigenvalues equal
    want = np.linalg.eigvalsh(cov)[:, 0]
    trace = np.trace(cov, axis1=1, axis2=2)
    # repeated eigenvalues (line-like, isotropic) cost the arccos half its digits: 1e-7 of the trace
    assert (np.abs(_smallest_eigenvalue(cov) - want) <= 1e-7 * trace + 1e-300).all()
