"""The input policy: one point per l/4 voxel, so density and duplicates stop mattering."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from nervecore.input_policy import voxel_representatives, voxel_representatives_naive
from nervecore.metrics import surface_mask
from nervecore.network import ModelConfig, prepare_inputs

from .shapes import box_shape


@given(n=st.integers(0, 400), dup=st.integers(0, 3), size=st.sampled_from([0.02, 0.05, 0.2]),
       seed=st.integers(0, 2**31 - 1))
def test_fast_matches_naive(n, dup, size, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, (n, 3))
    if dup and n:
        pts = np.concatenate([pts] + [pts[: max(1, n // 3)]] * dup)
    fast = voxel_representatives(pts, size)
    if len(pts):
        assert np.array_equal(fast, voxel_representatives_naive(pts, size))
    # one point per occupied voxel, each kept point from a distinct voxel
    cells = np.floor((pts[fast] + 1.0) / size)
    assert len(np.unique(cells, axis=0)) == len(fast) == len(np.unique(np.floor((pts + 1.0) / size), axis=0))


@given(seed=st.integers(0, 2**31 - 1), repeats=st.integers(2, 16))
def test_duplicates_give_the_unique_points_inputs(seed, repeats):
    """A cloud repeated k times (any order) gives the network the same points as the cloud."""
    pts = box_shape(800, seed=seed % 1000).points.astype(np.float64)
    cfg = ModelConfig(resolution=16, width=8)
    rng = np.random.default_rng(seed)
    many = np.tile(pts, (repeats, 1))[rng.permutation(len(pts) * repeats)]
    a, b = prepare_inputs(pts, cfg), prepare_inputs(many, cfg)
    assert a.transform == b.transform
    assert np.array_equal(np.unique(a.points, axis=0), np.unique(b.points, axis=0))


def test_dense_clouds_converge_and_mask_is_unchanged():
    """Denser samplings of one surface end at about one point per voxel; M_o never changes."""
    cfg = ModelConfig(resolution=16, width=8)
    sizes = []
    for n in (2000, 20000, 80000):
        pts = box_shape(n, seed=1).points.astype(np.float64)
        x = prepare_inputs(pts, cfg)
        plain = prepare_inputs(pts, ModelConfig(resolution=16, width=8, input_voxel=0))
        assert np.array_equal(x.mask_o, plain.mask_o)
        assert np.array_equal(x.mask_o, surface_mask(plain.points, 16))
        sizes.append(x.num_points)
    assert sizes[0] < sizes[1] < sizes[2]
    assert sizes[2] < 1.25 * sizes[1]  # 4x the points, almost no more inputs
    assert sizes[2] < 0.3 * 80000


def test_voxel_off_keeps_every_point():
    pts = box_shape(500, seed=2).points
    assert prepare_inputs(pts, ModelConfig(resolution=16, width=8, input_voxel=0)).num_points == 500


def test_bad_voxel_option():
    import pytest

    with pytest.raises(ValueError, match="input_voxel"):
        ModelConfig(input_voxel=-0.1)
    with pytest.raises(ValueError, match="input_voxel"):
        ModelConfig(input_voxel=float("nan"))


def test_weights_from_before_the_policy_keep_every_point(tmp_path):
    """A weights file whose config predates ``input_voxel`` was trained on every point: it loads
    with the policy off; files written now record their policy."""
    import json

    from nervecore.network import init_weights, read_weights, write_weights

    cfg = ModelConfig(resolution=16, width=8)
    path = write_weights(tmp_path / "new.npz", cfg, init_weights(cfg))
    assert read_weights(path)[0].input_voxel == 0.25
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    old = json.loads(str(arrays["__config__"]))
    del old["input_voxel"]
    arrays["__config__"] = np.array(json.dumps(old))
    np.savez(tmp_path / "old.npz", **arrays)
    assert read_weights(tmp_path / "old.npz")[0].input_voxel == 0.0
