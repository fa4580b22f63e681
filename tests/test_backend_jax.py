"""The JAX backend through the shared interface: predict, fit, save/load, resume, buckets, jit reuse.

Compilation is the slow part, so the tests share a few tiny configurations (r = 8 or 16,
width 8) whose compiled functions JAX caches across models of one configuration.
"""

from __future__ import annotations

import dataclasses
import importlib
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

jax = pytest.importorskip("jax")
pytest.importorskip("optax")

from nervecore import NerveGrid  # noqa: E402
from nervecore.cli import main  # noqa: E402
from nervecore.network import (  # noqa: E402
    Model,
    backend_class,
    create_model,
    init_weights,
    load_model,
    lower_neighbours,
    prepare_inputs,
    read_weights,
)
from .shapes import Shape, box_shape  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

backend_class("jax")  # imports backends/nervecore_jax from a source checkout when not installed
njax = importlib.import_module("nervecore_jax")
network = importlib.import_module("nervecore_jax.network")




def tiny(**config) -> Model:
    return create_model("jax", resolution=config.pop("resolution", 16), width=config.pop("width", 8), **config)


@pytest.fixture(scope="module")
def trained():
    """A tiny model after 3 steps on one shape (shared by the save/load tests)."""
    shape = box_shape(2000, seed=2)
    model = tiny()
    model.fit([shape] * 3)
    return model, shape


# ---------------------------------------------------------------------- buckets
@given(st.integers(1, 10**7))
def test_point_bucket_bounds(n):
    b = njax.point_bucket(n)
    assert b >= n and b >= 256
    if n > 256:
        assert b <= 1.25 * n + 1  # at most a quarter of padding
    m = b >> (b.bit_length() - 3)  # leading three bits: 4, 5, 6 or 7 times a power of two
    assert m in (4, 5, 6, 7) and b == m << (b.bit_length() - 3)
    assert njax.point_bucket(b) == b and njax.point_bucket(n + 1) >= b


@given(st.integers(6, 40), st.data())
def test_cube_bucket_bounds(r, data):
    n = data.draw(st.integers(0, r**3))
    b = njax.cube_bucket(n, r)
    assert max(n, 1) <= b <= r**3
    assert b == r**3 or (b >= 64 and b & (b - 1) == 0)


# ---------------------------------------------------------------------- predict
def test_create_model_is_deterministic_and_backend_neutral():
    a, b = tiny(seed=3), tiny(seed=3)
    wa, wb = a.get_weights(), b.get_weights()
    w0 = init_weights(a.config, 3)
    assert set(wa) == set(w0)
    assert all(np.array_equal(wa[n], w0[n]) and np.array_equal(wb[n], w0[n]) for n in wa)
    assert a.backend == "jax" and isinstance(a, Model)


def test_predict_shapes_and_masks():
    shape = box_shape(3000)
    model = tiny()
    g = model.predict(shape.points)
    r = 16
    assert isinstance(g, NerveGrid) and g.resolution == r
    assert g.occupancy_prob.shape == (r, r, r) and g.orientation_prob.shape == (r, r, r, 3)
    assert np.all((g.occupancy_prob >= 0) & (g.occupancy_prob <= 1))
    g.validate()
    x = prepare_inputs(shape.points, model.config)
    out = model.predict_inputs(x)
    assert np.all(out.occupancy_prob[~x.mask_o] == 0)
    assert np.array_equal(out.mask_e, out.occupancy_prob >= 0.5)
    assert np.all(out.orientation_prob[~out.mask_e] == 0) and np.all(out.points[~out.mask_e] == 0)
    assert np.all(np.abs(out.points) <= 1)
    plain = model.predict(shape.points, recover={"enabled": False})
    assert np.array_equal(plain.occupancy, out.mask_e & x.mask_o)
    assert not (plain.occupancy & ~g.occupancy).any()  # crease recovery only adds cubes
    assert np.all(g.occupancy_prob[g.occupancy & ~plain.occupancy] >= 0.3)
    assert np.allclose(g.transform.center, [1.0, 0.5, 0.5]) and np.isclose(g.transform.scale, 0.9)
    m = np.zeros((r, r, r), bool)
    m[8, 8, 8] = True
    out2 = model.predict_inputs(x, m)
    assert np.array_equal(out2.mask_e, m)
    assert np.count_nonzero(out2.orientation_prob.any(axis=-1)) <= 1
    with pytest.raises(ValueError, match="mask_e must have shape"):
        model.predict_inputs(x, np.zeros((4, 4, 4), bool))


@pytest.mark.parametrize("n", [64, 1000, 100_000])
def test_predict_on_cloud_sizes(n):
    shape = box_shape(n, seed=n)
    g = tiny(resolution=32, width=8).predict(shape.points)
    assert g.resolution == 32 and np.all(np.isfinite(g.occupancy_prob))
    g.validate()


def test_padding_changes_nothing():
    """The padded, jit-compiled forward equals the network run on the exact, unpadded arrays."""
    shape = box_shape(1100, seed=7)  # padded to 1280 points
    model = tiny(resolution=8)
    cfg = model.config
    x = prepare_inputs(shape.points, cfg)
    assert njax.point_bucket(x.num_points) > x.num_points
    mask = x.mask_o
    out = model.predict_inputs(x, mask)
    flat = np.flatnonzero(mask).astype(np.int32)
    lower = lower_neighbours(flat, 8).astype(np.int32)

    @jax.jit
    def exact(p, features, cube, inverse_count):
        feat = network.encode(p, features, cube, inverse_count, cfg)[0]
        return (
            jax.nn.sigmoid(network.decode_occupancy(p, feat, flat, cfg)),
            jax.nn.sigmoid(network.decode_orientation(p, feat, flat, lower, cfg)),
            jax.numpy.clip(network.decode_point(p, feat, flat, cfg), -1, 1),
        )

    occ, ori, pnt = exact(model.params, x.features, x.cube.astype(np.int32), x.inverse_count)
    assert np.allclose(out.occupancy_prob.reshape(-1)[flat], occ, atol=1e-6)
    assert np.allclose(out.orientation_prob.reshape(-1, 3)[flat], ori, atol=1e-6)
    assert np.allclose(out.points.reshape(-1, 3)[flat], pnt, atol=1e-6)


@pytest.mark.parametrize("volume", [False, True])
def test_occupancy_rows_give_the_dense_losses(volume):
    """The training batch decodes occupancy on M_o padded to r^3 / 2 rows (r^3 when M_o is
    larger: a cloud filling the volume); its losses and gradients equal those of the dense
    form (every cube, weight M_o)."""
    shape = box_shape(1500, seed=5)  # a 2 x 1 x 1 box's surface
    if volume:  # points throughout a unit cube: most of the grid is in M_o
        cube = box_shape(10, seed=5, size=(1.0, 1.0, 1.0))
        shape = Shape(np.random.default_rng(5).uniform(0, 1, (3000, 3)), cube.curves)
    model = tiny(resolution=8)
    x, t = model.prepare(shape)
    batch = model._batch(x, t)
    r3 = 8**3
    m_o = int(x.mask_o.sum())
    assert (m_o > r3 // 2) == volume
    assert len(batch["idx_o"]) == (r3 if volume else r3 // 2) and batch["w_o"].sum() == m_o
    dense = dict(batch, idx_o=np.arange(r3, dtype=np.int32), w_o=x.mask_o.reshape(-1).astype(np.float32),
                 gt_occ=t.occupancy.reshape(-1).astype(np.float32))
    loss = lambda p, b: network.losses(p, b, model.config)["loss"]  # noqa: E731
    (la, ga), (lb, gb) = (jax.value_and_grad(loss)(model.params, b) for b in (batch, dense))
    assert abs(float(la) - float(lb)) < 1e-6 * max(1.0, abs(float(lb)))
    for name in ga:
        assert np.allclose(ga[name], gb[name], atol=1e-6 * (1 + float(np.abs(gb[name]).max()))), name


def test_clouds_in_one_bucket_reuse_the_compiled_functions():
    model = tiny(resolution=8, seed=5)
    a, b = box_shape(1100, seed=11), box_shape(1250, seed=12)  # both pad to 1280 points
    cfg = dataclasses.replace(model.config, input_voxel=0.0)  # keep every point: sizes as chosen
    xa, xb = prepare_inputs(a.points, cfg), prepare_inputs(b.points, cfg)
    assert njax.point_bucket(xa.num_points) == njax.point_bucket(xb.num_points)
    assert njax.cube_bucket(xa.mask_o.sum(), 8) == njax.cube_bucket(xb.mask_o.sum(), 8)
    mask = np.zeros((8, 8, 8), bool)
    mask[2:5, 3, 4] = True
    model.predict_inputs(xa, mask)
    before = njax.trace_counts()
    out = model.predict_inputs(xb, mask)
    assert njax.trace_counts() == before  # no new trace for a second cloud size in the bucket
    assert np.all(np.isfinite(out.occupancy_prob))
    # Another model of the same configuration shares the compiled functions too.
    tiny(resolution=8, seed=6).predict_inputs(xa, mask)
    assert njax.trace_counts() == before
    # A cloud in the next bucket compiles the encoder once more.
    xc = prepare_inputs(box_shape(1400, seed=13).points, model.config)
    model.predict_inputs(xc, mask)
    after = njax.trace_counts()
    assert after["encode"] == before["encode"] + 1


def test_predict_in_any_frame():
    shape = box_shape(1500, seed=5)
    model = tiny()
    a = model.predict(shape.points)
    b = model.predict(shape.points * 7.5 + np.array([100.0, -20.0, 3.0]))
    assert np.allclose(a.occupancy_prob, b.occupancy_prob, atol=1e-4)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 3)), "empty"),
        (np.zeros((50, 2)), r"\(N, 3\)"),
        (np.array([[0.0, 1.0, np.nan]] * 10), "NaN"),
    ],
)
def test_predict_bad_inputs(bad, match):
    with pytest.raises(ValueError, match=match):
        tiny().predict(bad)


# ---------------------------------------------------------------------- training
def test_tiny_overfit_halves_the_loss_within_40_steps():
    shape = box_shape(2000, seed=1)
    model = tiny(width=32)
    steps = []
    history = model.fit([shape] * 40, epochs=1, progress=lambda i, n, parts: steps.append(parts))
    assert len(steps) == 40 and len(history) == 1
    assert set(steps[0]) == {"loss", "occupancy", "orientation", "point"}
    first, last = steps[0]["loss"], np.mean([s["loss"] for s in steps[-3:]])
    assert last < 0.5 * first, (first, last)
    assert model.steps_trained == 40 and model.epochs_trained == 1


def test_fit_is_reproducible_and_resumes_from_a_checkpoint(tmp_path):
    """fit(s, 2) == fit(s, 1) twice == fit(s, 1), save with Adam state, load, fit(s, 1)."""
    shapes = [box_shape(1000, seed=s) for s in range(2)]
    straight = tiny(seed=4)
    h = straight.fit(shapes, epochs=2)
    split = tiny(seed=4)
    h2 = split.fit(shapes, epochs=1) + split.fit(shapes, epochs=1)
    assert len(h) == 2 and np.allclose(h, h2, rtol=1e-6)
    first = tiny(seed=4)
    first.fit(shapes, epochs=1)
    first.save(tmp_path / "ckpt.npz", optimizer=True)
    _, _, opt, _ = read_weights(tmp_path / "ckpt.npz")
    assert float(opt["step"]) == 2 and set(opt) == {"step"} | {f"{w}.{n}" for n in first.get_weights() for w in "mv"}
    resumed = load_model("jax", weights=tmp_path / "ckpt.npz")
    assert resumed.epochs_trained == 1 and resumed.steps_trained == 2
    resumed.fit(shapes, epochs=1)
    ws, wr, wp = straight.get_weights(), resumed.get_weights(), split.get_weights()
    assert all(np.allclose(ws[n], wr[n], atol=1e-6) and np.allclose(ws[n], wp[n], atol=1e-6) for n in ws)
    # A fresh model has no Adam state to save; an incomplete one is refused.
    assert tiny()._get_optimizer_state() is None
    with pytest.raises(ValueError, match="optimizer state incomplete"):
        tiny()._set_optimizer_state({"step": np.array(1.0)})


def test_fit_errors_and_a_shape_without_curves():
    model = tiny()
    with pytest.raises(ValueError, match="no training samples"):
        model.fit([])
    with pytest.raises(ValueError, match=r"\.points and \.curves"):
        model.fit([object()])
    h = model.fit([Shape(box_shape(1000).points, [])])
    assert np.isfinite(h[0])


def test_separate_encoders_and_point_features():
    shape = box_shape(800)
    model = tiny(resolution=8, separate_encoders=True, input_features="point", k=4, point_layers=2,
                 conv_layers=1, decoder_layers=2)
    assert np.isfinite(model.fit([shape])[0])
    model.predict(shape.points).validate()
    assert {"encoder2.conv0.weight", "encoder1.point1.bias"} <= set(model.get_weights())


# ---------------------------------------------------------------------- weights
def test_save_load_gives_identical_predictions(trained, tmp_path):
    model, shape = trained
    path = tmp_path / "model.weights"
    model.save(path)
    loaded = load_model("jax", weights=path)
    assert loaded.config == model.config
    a, b = model.predict(shape.points), loaded.predict(shape.points)
    assert np.array_equal(a.occupancy_prob, b.occupancy_prob)
    assert np.array_equal(a.orientation_prob, b.orientation_prob)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.occupancy, b.occupancy)
    _, _, opt, extra = read_weights(path)
    assert opt is None and extra["epochs_trained"] == 1 and extra["backend"] == "jax"


def test_set_weights_checks_the_layout(trained):
    model, _ = trained
    w = model.get_weights()
    w["encoder0.conv0.weight"] = np.zeros((3, 3, 3, 8, 4), np.float32)
    with pytest.raises(ValueError, match="encoder0.conv0.weight has shape"):
        model.set_weights(w)


def test_layout_meaning_matches_a_numpy_reference():
    """Dense x @ W + b and the DHWIO cross-correlation with zero padding, as the shared layout says."""
    rng = np.random.default_rng(0)
    grid = rng.normal(size=(5, 4, 6, 3)).astype(np.float32)
    w = rng.normal(size=(3, 3, 3, 3, 2)).astype(np.float32)
    got = np.asarray(network.conv3x3x3(grid, w))
    pad = np.pad(grid, ((1, 1), (1, 1), (1, 1), (0, 0)))
    ref = sum(pad[a : a + 5, b : b + 4, c : c + 6] @ w[a, b, c] for a in range(3) for b in range(3) for c in range(3))
    assert np.allclose(got, ref, atol=1e-4)
    x = rng.normal(size=(7, 3)).astype(np.float32)
    params = {"d0.weight": rng.normal(size=(3, 4)).astype(np.float32), "d0.bias": np.ones(4, np.float32)}
    y = x @ params["d0.weight"] + 1
    assert np.allclose(network.mlp(x, params, "d", 1, 0.1, True), np.where(y > 0, y, 0.1 * y), atol=1e-5)
    # torch's LeakyReLU gradient at exactly 0 (the slope), which the first step of training sees.
    assert float(jax.grad(lambda v: network.leaky_relu(v, 0.1))(0.0)) == pytest.approx(0.1)


@settings(max_examples=8)  # each example compiles its own shapes
@given(st.integers(1, 5), st.integers(1, 5), st.integers(1, 6), st.integers(1, 4), st.integers(1, 3),
       st.integers(0, 2**16))
@example(4, 3, 5, 2, 3, 0)  # the filter gradient's row blocks: several
@example(1, 1, 1, 1, 1, 1)  # a single cube
def test_conv_gradients_match_xla_autodiff(n0, n1, n2, c_in, c_out, seed):
    """conv3x3x3's own gradients (flipped-kernel input gradient, scanned filter gradient) equal
    XLA's autodiff of the plain three-2D-convolution form, on any grid shape."""
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(n0, n1, n2, c_in)).astype(np.float32)
    w = rng.normal(size=(3, 3, 3, c_in, c_out)).astype(np.float32)
    dy = rng.normal(size=(n0, n1, n2, c_out)).astype(np.float32)
    fast = jax.grad(lambda g, w: (network.conv3x3x3(g, w) * dy).sum(), argnums=(0, 1))(g, w)
    plain = jax.grad(lambda g, w: (network._conv2d_sum(g, w) * dy).sum(), argnums=(0, 1))(g, w)
    for got, ref in zip(fast, plain):
        assert np.allclose(got, ref, atol=1e-4 * (1 + np.abs(ref).max()))


@settings(max_examples=8)  # each example compiles its own shapes
@given(st.integers(1, 40), st.integers(1, 5), st.integers(1, 3), st.booleans(), st.integers(0, 2**16))
def test_point_mlp_max_matches_the_plain_mlp_and_max(n, k, layers, ties, seed):
    """The blocked per-neighbour MLP + max (map forward, recomputing scan backward) gives the
    plain ``mlp(...).max(axis=1)`` and its autodiff gradients, ties in the max included (the
    gradient split equally among them, as jnp.max's)."""
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, k, 4)).astype(np.float32)
    if ties:  # repeated neighbours: exact ties in the max
        features[:, -1] = features[:, 0]
    sizes = [4] + [6] * layers
    params = {}
    for i in range(layers):
        params[f"e.point{i}.weight"] = rng.normal(size=(sizes[i], sizes[i + 1])).astype(np.float32)
        params[f"e.point{i}.bias"] = rng.normal(size=sizes[i + 1]).astype(np.float32)
    grad_out = rng.normal(size=(n, 6)).astype(np.float32)

    def fast(p):
        stack = tuple((p[f"e.point{i}.weight"], p[f"e.point{i}.bias"]) for i in range(layers))
        return network.point_mlp_max(stack, features, 0.1)

    def plain(p):
        return network.mlp(features, p, "e.point", layers, 0.1, True).max(axis=1)

    assert np.allclose(fast(params), plain(params), atol=1e-5)
    g_fast = jax.grad(lambda p: (fast(p) * grad_out).sum())(params)
    g_plain = jax.grad(lambda p: (plain(p) * grad_out).sum())(params)
    for name in params:
        assert np.allclose(g_fast[name], g_plain[name], atol=1e-4 * (1 + np.abs(g_plain[name]).max())), name


def test_point_block_divides_every_bucket():
    from nervecore_jax.model import point_bucket

    for n in [1, 3, 256, 320, 448, 20480, 28672, 65536]:
        b = network.point_block(point_bucket(n))
        assert point_bucket(n) % b == 0 and b & (b - 1) == 0 and b <= 2048
    assert network.point_block(20480) == 2048 and network.point_block(320) == 64 and network.point_block(28672) == 2048


# ---------------------------------------------------------------------- CLI
def test_nervecore_train_with_the_jax_backend(tmp_path, capsys):
    d = tmp_path / "data"
    d.mkdir()
    for s in range(2):
        shape = box_shape(1500, seed=s, size=(1.0 + 0.3 * s, 1.0, 0.6))
        np.savez(d / f"box{s}.npz", points=shape.points.astype(np.float32),
                 curves=np.stack([np.asarray(c) for c in shape.curves]).astype(np.float32))
    run = tmp_path / "run"
    args = ["train", "--data", str(d), "--out", str(run), "--backend", "jax", "--epochs", "1",
            "--resolution", "16", "--width", "8", "--val", "none", "--quiet"]
    assert main(args) == 0
    assert capsys.readouterr().out.strip() == str(run / "model.npz")
    model = load_model("jax", weights=run / "model.npz")
    assert model.steps_trained == 2 and model.config.width == 8
    _, _, _, extra = read_weights(run / "model.npz")
    assert extra["backend"] == "jax"
    # Resume to epoch 2 from the checkpoint (Adam state restored in JAX).
    assert main(args[:8] + ["2"] + args[9:] + ["--resume"]) == 0
    assert load_model("jax", weights=run / "model.npz").steps_trained == 4


def test_missing_jax_or_optax_names_the_extra():
    """Without jax (or with jax but no optax) the backend says which extra to install."""
    code = textwrap.dedent(
        """
        import sys
        from nervecore.network import create_model
        for missing in ("jax", "optax"):
            for m in [m for m in sys.modules if m.split(".")[0] in (missing, "nervecore_jax")]:
                del sys.modules[m]
            sys.modules[missing] = None  # makes `import missing` fail
            try:
                create_model("jax", resolution=8, width=4)
            except ImportError as exc:
                assert "pip install nervecore[jax]" in str(exc), exc
                print(missing, "ok")
            del sys.modules[missing]
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(REPO))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["jax", "ok", "optax", "ok"]
