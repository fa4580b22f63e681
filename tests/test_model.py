"""The backend-neutral half of the network (nervecore.network): inputs, masks, weights, registry.

None of these tests needs a framework; the torch backend has its own file.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore import NerveGrid, normalization_for
from nervecore.metrics import surface_mask
from .shapes import box_shape as _box_shape
from nervecore.network import (
    ModelConfig,
    NetworkInputs,
    NetworkOutputs,
    BUILTIN_BACKENDS,
    available_backends,
    check_points,
    create_model,
    default_weights_path,
    init_weights,
    load_model,
    lower_neighbours,
    outputs_to_grid,
    prepare_inputs,
    prepare_targets,
    read_weights,
    weight_shapes,
    write_weights,
)


def box_shape(n: int = 2000, seed: int = 0, size=(2.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0)):
    """(points, edges) of :func:`tests.shapes.box_shape`."""
    shape = _box_shape(n, seed, size, offset)
    return shape.points, shape.curves


small = ModelConfig(resolution=16, width=8)


# ---------------------------------------------------------------------- import hygiene
def test_model_module_imports_no_framework():
    code = textwrap.dedent(
        """
        import sys
        import nervecore, nervecore.model
        nervecore.network.available_backends()
        bad = [m for m in ("torch", "jax", "nervecore_torch", "nervecore_jax") if m in sys.modules]
        assert not bad, bad
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------- config
def test_config_defaults_and_paper_configuration():
    c = ModelConfig()
    assert (c.resolution, c.k, c.point_layers, c.conv_layers, c.decoder_layers) == (32, 8, 4, 3, 5)
    assert c.learning_rate == 5e-4 and c.threshold == 0.5 and c.extent == 0.9
    paper = ModelConfig(width=128)
    assert weight_shapes(paper)["encoder0.conv0.weight"] == (3, 3, 3, 128, 128)
    assert ModelConfig.from_dict(paper.to_dict()) == paper


@pytest.mark.parametrize(
    "bad",
    [{"width": 0}, {"k": -1}, {"resolution": 2.5}, {"input_features": "xyz"}, {"threshold": 0.0},
     {"learning_rate": float("nan")}, {"widht": 3}],
)
def test_config_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="model config"):
        ModelConfig.from_dict(bad)


def test_weight_layout_names_and_shapes():
    c = ModelConfig(width=8, point_layers=2, conv_layers=1, decoder_layers=3, input_features="point")
    shapes = weight_shapes(c)
    assert shapes["encoder0.point0.weight"] == (3, 8)
    assert shapes["encoder0.conv0.weight"] == (3, 3, 3, 8, 8)
    assert shapes["orientation0.weight"] == (16, 8)
    assert shapes["occupancy2.weight"] == (8, 1) and shapes["point2.weight"] == (8, 3)
    assert "encoder1.point0.weight" not in shapes
    sep = weight_shapes(ModelConfig(width=8, separate_encoders=True))
    assert {"encoder0.conv2.bias", "encoder2.conv2.bias"} <= set(sep)
    assert sep["encoder0.point0.weight"] == (6, 8)


def test_init_weights_deterministic_per_seed():
    a, b, c = init_weights(small, 3), init_weights(small, 3), init_weights(small, 4)
    assert all(np.array_equal(a[n], b[n]) for n in a)
    assert any(not np.array_equal(a[n], c[n]) for n in a)
    assert all(v.dtype == np.float32 for v in a.values())
    assert set(a) == set(weight_shapes(small))


# ---------------------------------------------------------------------- weights files
def test_weights_file_round_trip(tmp_path):
    w = init_weights(small, 1)
    opt = {"step": np.array(3.0), **{f"m.{n}": v * 0.5 for n, v in w.items()}, **{f"v.{n}": v**2 for n, v in w.items()}}
    path = tmp_path / "any-name.weights"  # written at exactly this path, no suffix added
    write_weights(path, small, w, opt, {"epochs_trained": 2})
    assert path.is_file() and list(tmp_path.iterdir()) == [path]
    cfg, w2, opt2, extra = read_weights(path)
    assert cfg == small and extra == {"epochs_trained": 2}
    assert all(np.array_equal(w[n], w2[n]) for n in w)
    assert set(opt2) == set(opt) and float(opt2["step"]) == 3.0
    # A plain .npz: any NumPy program can read the named float32 arrays and the JSON config.
    with np.load(path) as d:
        assert json.loads(str(d["__config__"]))["width"] == 8
        assert d["encoder0.point0.weight"].dtype == np.float32


def test_weights_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no weights file"):
        read_weights(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a nervecore weights file"):
        read_weights(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot read weights file"):
        read_weights(tmp_path / "junk.npz")
    w = init_weights(small)
    w["occupancy0.weight"] = w["occupancy0.weight"][:, :3]
    with pytest.raises(ValueError, match="occupancy0.weight has shape"):
        write_weights(tmp_path / "x.npz", small, w)
    w = init_weights(small)
    del w["point0.bias"]
    with pytest.raises(ValueError, match="missing point0.bias"):
        write_weights(tmp_path / "x.npz", small, w)


# ---------------------------------------------------------------------- registry
def test_registry_errors(monkeypatch, tmp_path):
    assert {"torch", "jax"} <= set(available_backends())
    with pytest.raises(ValueError, match="unknown backend 'tensorflow'"):
        create_model("tensorflow")
    monkeypatch.setitem(BUILTIN_BACKENDS, "fake", ("nervecore_fake_backend_xyz:Model", "fake", "fakeframework"))
    with pytest.raises(ImportError, match=r"pip install nervecore\[fake\]"):
        create_model("fake")
    # The backend package exists but its framework does not.
    pkg = tmp_path / "nervecore_fake_backend_abc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("import fakeframework_not_installed_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(
        BUILTIN_BACKENDS, "fake2", ("nervecore_fake_backend_abc:Model", "fake2", "fakeframework_not_installed_xyz")
    )
    with pytest.raises(ImportError, match=r"needs fakeframework_not_installed_xyz.*pip install nervecore\[fake2\]"):
        create_model("fake2")


def test_load_model_without_weights_is_a_clear_error(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    import nervecore.network.registry as model_module

    monkeypatch.setattr(model_module, "WEIGHTS_DIR", tmp_path)  # a checkout without the weights
    with pytest.raises(FileNotFoundError, match="packaged default weights are missing.*default-r32.npz"):
        load_model("torch")


# ---------------------------------------------------------------------- inputs
def test_prepare_inputs_shapes_and_masks():
    pts, _ = box_shape(3000)
    x = prepare_inputs(pts, small)
    r = small.resolution
    n = x.num_points  # after the input policy: one point per l/4 voxel
    assert 0 < n <= 3000
    assert x.features.shape == (n, 8, 6) and x.features.dtype == np.float32
    assert x.cube.shape == (n,) and x.cube.min() >= 0 and x.cube.max() < r**3
    assert x.mask_o.shape == (r, r, r) and x.mask_o.dtype == bool
    # Normalised as the paper: bbox centre at 0, longest side spanning [-0.9, 0.9].
    assert np.allclose(x.points.min(0)[0], -0.9) and np.allclose(x.points.max(0)[0], 0.9)
    assert x.transform == normalization_for(pts)
    # The first neighbour is the point itself; (neighbour - point) rows are zero there.
    assert np.all(x.features[:, 0, :3] == 0)
    # Mean pooling weights: 1 / count in cubes with points, 0 elsewhere.
    counts = np.bincount(x.cube, minlength=r**3)
    assert np.allclose(x.inverse_count[counts > 0] * counts[counts > 0], 1.0)
    assert np.all(x.inverse_count[counts == 0] == 0)
    # M_o = cubes with points dilated by the 6 face neighbours.
    occ = counts.reshape(r, r, r) > 0
    assert np.array_equal(x.mask_o, surface_mask(x.points, r))
    assert np.all(x.mask_o[occ]) and x.mask_o.sum() > occ.sum()


def test_point_only_features():
    pts, _ = box_shape(500)
    x = prepare_inputs(pts, ModelConfig(resolution=16, width=8, input_features="point", k=4, input_voxel=0))
    assert x.features.shape == (500, 4, 3)


def test_fewer_points_than_neighbours():
    x = prepare_inputs(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), small)
    assert x.features.shape == (3, 8, 6) and np.all(np.isfinite(x.features))
    one = prepare_inputs(np.array([[5.0, 5, 5]]), small)
    assert one.features.shape == (1, 8, 6) and np.all(one.features[:, :, :3] == 0)


@settings(max_examples=25)
@given(
    scale=st.floats(0.01, 100.0),
    shift=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    seed=st.integers(0, 2**16),
)
def test_inputs_invariant_to_similarity_of_the_cloud(scale, shift, seed):
    """The model normalises internally: a scaled, shifted cloud gives the same network inputs."""
    pts, _ = box_shape(300, seed=seed)
    a = prepare_inputs(pts, small)
    b = prepare_inputs(pts * scale + np.asarray(shift), small)
    assert np.allclose(a.points, b.points, atol=1e-9)
    assert np.array_equal(a.mask_o, b.mask_o) and np.array_equal(a.cube, b.cube)
    # Neighbours at near-equal distances may swap order: compare per-channel sorted values.
    assert np.allclose(np.sort(a.features, axis=1), np.sort(b.features, axis=1), atol=1e-3)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 3)), "empty"),
        (np.zeros((10, 2)), r"\(N, 3\).*\(10, 2\)"),
        (np.zeros(9), r"\(N, 3\)"),
        (np.array([[0.0, 0, 0], [np.nan, 0, 0]]), "NaN or inf in 1 of 2 rows"),
        (np.array([[0.0, 0, 0], [np.inf, 0, 0]]), "NaN or inf"),
        ([["a", "b", "c"]], "cannot be read as numbers"),
    ],
)
def test_bad_points(bad, match):
    with pytest.raises(ValueError, match=match):
        check_points(bad)
    with pytest.raises(ValueError, match=match):
        prepare_inputs(bad, small)


def test_lower_neighbours():
    r = 4
    flat = np.arange(r**3)
    low = lower_neighbours(flat, r)
    ijk = np.stack(np.unravel_index(flat, (r, r, r)), axis=1)
    for axis in range(3):
        inside = ijk[:, axis] > 0
        expect = ijk.copy()
        expect[:, axis] -= 1
        assert np.array_equal(low[inside, axis], np.ravel_multi_index(expect[inside].T, (r, r, r)))
        assert np.all(low[~inside, axis] == r**3)


# ---------------------------------------------------------------------- targets
def test_targets_from_curves_in_the_input_frame():
    pts, curves = box_shape(2000, offset=(10.0, -3.0, 5.0), size=(4.0, 2.0, 2.0))
    x = prepare_inputs(pts, small)
    t = prepare_targets(curves, x.transform, small.resolution)
    assert t.grid.transform == x.transform
    assert t.mask_e.sum() > 0 and np.array_equal(t.mask_e, t.occupancy > 0)
    assert np.all(np.abs(t.points) <= 1.0) and np.all(t.points[~t.mask_e] == 0)
    assert np.all(t.orientation[~t.mask_e] == 0)
    # The box edges lie on the surface: every GT cube is in M_o.
    assert np.all(x.mask_o[t.mask_e])
    with pytest.raises(ValueError, match="curve 0"):
        prepare_targets([np.full((4, 3), np.nan)], x.transform, 16)
    with pytest.raises(ValueError, match="sequence of"):
        prepare_targets(np.zeros((4, 3)), x.transform, 16)


# ---------------------------------------------------------------------- outputs -> grid
@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), threshold=st.floats(0.05, 0.95))
def test_outputs_always_give_a_valid_grid(seed, threshold):
    rng = np.random.default_rng(seed)
    r = 6
    pts = rng.uniform(-0.9, 0.9, (40, 3))
    x = prepare_inputs(pts, ModelConfig(resolution=r, width=4), transform=normalization_for(pts, 1.0))
    out = NetworkOutputs(
        occupancy_prob=rng.uniform(0, 1, (r, r, r)).astype(np.float32),
        orientation_prob=rng.uniform(0, 1, (r, r, r, 3)).astype(np.float32),
        points=rng.uniform(-1.5, 1.5, (r, r, r, 3)).astype(np.float32),
        mask_e=np.ones((r, r, r), bool),
    )
    g = outputs_to_grid(out, x, threshold)
    assert isinstance(g, NerveGrid)
    g.validate()
    assert np.all(g.occupancy <= x.mask_o)
    assert np.array_equal(g.occupancy, (g.occupancy_prob >= threshold))
    assert np.all(g.occupancy_prob[~x.mask_o] == 0)
    assert np.all(g.points[~g.occupancy] == 0)
    assert g.transform == x.transform


@settings(max_examples=40)
@given(
    n=st.integers(1, 60),
    kind=st.sampled_from(["random", "same", "line", "plane", "duplicates"]),
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(1e-6, 1e6),
)
def test_inputs_of_any_cloud(n, kind, seed, scale):
    """Degenerate clouds (one point, collinear, planar, repeated points) give well-formed inputs."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3))
    if kind == "same":
        pts[:] = pts[0]
    elif kind == "line":
        pts = np.outer(rng.normal(size=n), rng.normal(size=3))
    elif kind == "plane":
        pts[:, 2] = 0.0
    elif kind == "duplicates":
        pts = np.concatenate([pts, pts])
    pts = pts * scale + 3.0
    x = prepare_inputs(pts, small)
    r = small.resolution
    unique = len(np.unique(x.transform.to_grid(pts), axis=0))
    assert 1 <= x.num_points <= unique  # the input policy merges duplicates, never adds points
    assert x.features.shape == (x.num_points, small.k, 6) and np.all(np.isfinite(x.features))
    assert np.abs(x.points).max() <= 0.9 + 1e-9
    flat_mask = x.mask_o.ravel()
    assert np.all(flat_mask[x.cube])  # every point's cube is in M_o
    counts = np.bincount(x.cube, minlength=r**3)
    assert np.allclose(x.inverse_count * counts, (counts > 0).astype(float), atol=1e-6)
