"""The torch backend through the shared interface: predict, fit, save/load, resume, bad inputs."""

from __future__ import annotations


import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nervecore import NerveGrid  # noqa: E402
from nervecore.network import (  # noqa: E402
    Model,
    ModelConfig,
    create_model,
    init_weights,
    load_model,
    prepare_inputs,
    read_weights,
)
from .shapes import Shape, box_shape  # noqa: E402




def tiny(**config) -> Model:
    return create_model("torch", resolution=config.pop("resolution", 16), width=config.pop("width", 8), **config)


def test_create_model_is_deterministic_and_backend_neutral():
    a, b = tiny(seed=3), tiny(seed=3)
    wa, wb = a.get_weights(), b.get_weights()
    assert set(wa) == set(init_weights(a.config))
    assert all(np.array_equal(wa[n], wb[n]) for n in wa)
    # The weights in the shared layout are exactly the NumPy initialisation.
    w0 = init_weights(a.config, 3)
    assert all(np.array_equal(wa[n], w0[n]) for n in wa)
    assert a.backend == "torch" and isinstance(a, Model)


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
    # Occupancy is decoded on M_o only; orientations and points on predicted occupancy only.
    assert np.all(out.occupancy_prob[~x.mask_o] == 0)
    assert np.array_equal(out.mask_e, (out.occupancy_prob >= 0.5))
    assert np.all(out.orientation_prob[~out.mask_e] == 0) and np.all(out.points[~out.mask_e] == 0)
    assert np.all(np.abs(out.points) <= 1)
    plain = model.predict(shape.points, recover={"enabled": False})
    assert np.array_equal(plain.occupancy, out.mask_e & x.mask_o)
    assert not (plain.occupancy & ~g.occupancy).any()  # crease recovery only adds cubes
    assert np.all(g.occupancy_prob[g.occupancy & ~plain.occupancy] >= 0.3)
    # The grid carries the input normalisation (bbox centre, longest side to 0.9).
    assert np.allclose(g.transform.center, [1.0, 0.5, 0.5]) and np.isclose(g.transform.scale, 0.9)
    # A given mask_e (training uses the GT cubes) is honoured.
    m = np.zeros((r, r, r), bool)
    m[8, 8, 8] = True
    out2 = model.predict_inputs(x, m)
    assert np.array_equal(out2.mask_e, m)
    assert np.count_nonzero(out2.orientation_prob.any(axis=-1)) <= 1


@pytest.mark.parametrize("n", [64, 1000, 100_000])
def test_predict_on_cloud_sizes(n):
    shape = box_shape(n, seed=n)
    g = tiny(resolution=32, width=8).predict(shape.points)
    assert g.resolution == 32 and np.all(np.isfinite(g.occupancy_prob))
    g.validate()


def test_predict_in_any_frame():
    """Points and their similarity transform give the same grid (up to float noise)."""
    shape = box_shape(1500, seed=5)
    model = tiny()
    a = model.predict(shape.points)
    b = model.predict(shape.points * 7.5 + np.array([100.0, -20.0, 3.0]))
    assert np.allclose(a.occupancy_prob, b.occupancy_prob, atol=1e-4)
    both = a.occupancy & b.occupancy
    assert both.sum() > 0
    # Mapped back to their input frames, the edge points coincide.
    pa = a.transform.to_input(a.points[both]) * 7.5 + np.array([100.0, -20.0, 3.0])
    assert np.allclose(pa, b.transform.to_input(b.points[both]), atol=1e-3)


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


def test_fit_returns_one_mean_per_epoch_and_is_reproducible():
    shapes = [box_shape(800, seed=s, size=(1 + s, 1, 1)) for s in range(3)]
    a, b = tiny(seed=1), tiny(seed=1)
    ha = a.fit(shapes, epochs=2)
    hb = b.fit(shapes, epochs=1) + b.fit(shapes, epochs=1)
    assert len(ha) == 2 and np.allclose(ha, hb, rtol=1e-5)
    wa, wb = a.get_weights(), b.get_weights()
    assert all(np.allclose(wa[n], wb[n], atol=1e-6) for n in wa)
    # A one-shot generator works for several epochs (it is materialised).
    c = tiny(seed=1)
    assert len(c.fit((s for s in shapes), epochs=2)) == 2


def test_fit_errors():
    model = tiny()
    with pytest.raises(ValueError, match="no training samples"):
        model.fit([])
    with pytest.raises(ValueError, match=r"\.points and \.curves"):
        model.fit([object()])
    with pytest.raises(ValueError, match="epochs"):
        model.fit([box_shape(100)], epochs=-1)
    bad = box_shape(200)
    bad.points[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.fit([bad])


def test_shape_without_curves_trains_occupancy_only():
    model = tiny()
    h = model.fit([Shape(box_shape(500).points, [])])
    assert np.isfinite(h[0])


def test_save_load_gives_identical_predictions(tmp_path):
    shape = box_shape(2000, seed=2)
    model = tiny(width=16)
    model.fit([shape] * 3)
    path = tmp_path / "model.weights"
    model.save(path)
    assert path.is_file()
    loaded = load_model("torch", weights=path)
    assert loaded.config == model.config
    a, b = model.predict(shape.points), loaded.predict(shape.points)
    assert np.array_equal(a.occupancy_prob, b.occupancy_prob)
    assert np.array_equal(a.orientation_prob, b.orientation_prob)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.occupancy, b.occupancy)
    _, _, opt, extra = read_weights(path)
    assert opt is None and extra["epochs_trained"] == 1 and extra["backend"] == "torch"


def test_checkpoint_resume_equals_uninterrupted_training(tmp_path):
    shapes = [box_shape(600, seed=s) for s in range(2)]
    straight = tiny(seed=4)
    straight.fit(shapes, epochs=2)
    first = tiny(seed=4)
    first.fit(shapes, epochs=1)
    first.save(tmp_path / "ckpt.npz", optimizer=True)
    resumed = load_model("torch", weights=tmp_path / "ckpt.npz")
    assert resumed.epochs_trained == 1 and resumed.steps_trained == 2
    resumed.fit(shapes, epochs=1)
    ws, wr = straight.get_weights(), resumed.get_weights()
    assert all(np.allclose(ws[n], wr[n], atol=1e-6) for n in ws)


def test_separate_encoders_and_point_features():
    shape = box_shape(800)
    for cfg in ({"separate_encoders": True}, {"input_features": "point", "k": 4, "point_layers": 2,
                                               "conv_layers": 1, "decoder_layers": 2}):
        model = tiny(**cfg)
        assert np.isfinite(model.fit([shape])[0])
        model.predict(shape.points).validate()


def test_set_weights_checks_the_layout():
    model = tiny()
    w = model.get_weights()
    w["encoder0.conv0.weight"] = np.zeros((3, 3, 3, 8, 4), np.float32)
    with pytest.raises(ValueError, match="encoder0.conv0.weight has shape"):
        model.set_weights(w)
    w = model.get_weights()
    w["point0.bias"] = w["point0.bias"] + 1.0
    model.set_weights(w)
    assert np.array_equal(model.get_weights()["point0.bias"], w["point0.bias"])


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


def test_layout_conversion_matches_a_numpy_reference():
    """The shared layout's meaning (x @ W + b; DHWIO cross-correlation) is what torch computes."""
    model = tiny(width=4, resolution=4, point_layers=1, conv_layers=1, decoder_layers=1)
    w = model.get_weights()
    x = prepare_inputs(box_shape(300).points, model.config)
    enc = model.net.encoders[0]
    feats = torch.from_numpy(x.features)
    with torch.no_grad():
        got = enc.point(feats).numpy()
    want = np.maximum(x.features @ w["encoder0.point0.weight"] + w["encoder0.point0.bias"], 0) + 0.01 * np.minimum(
        x.features @ w["encoder0.point0.weight"] + w["encoder0.point0.bias"], 0
    )
    assert np.allclose(got, want, atol=1e-5)
    grid = np.random.default_rng(0).normal(size=(4, 4, 4, 4)).astype(np.float32)  # (i, j, k, C)
    with torch.no_grad():
        conv = enc.conv[0](torch.from_numpy(grid).permute(3, 0, 1, 2)[None])[0].permute(1, 2, 3, 0).numpy()
    pad = np.pad(grid, ((1, 1), (1, 1), (1, 1), (0, 0)))
    W, b = w["encoder0.conv0.weight"], w["encoder0.conv0.bias"]
    ref = np.zeros_like(grid)
    for di in range(3):
        for dj in range(3):
            for dk in range(3):
                ref += pad[di : di + 4, dj : dj + 4, dk : dk + 4] @ W[di, dj, dk]
    assert np.allclose(conv, ref + b, atol=1e-4)


def test_load_model_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_model("torch", weights=tmp_path / "nope.npz")
    np.savez(tmp_path / "x.npz", points=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not a nervecore weights file"):
        load_model("torch", weights=tmp_path / "x.npz")


def numpy_forward(w, cfg: ModelConfig, x, mask_e):
    """The whole network in NumPy, straight from the shared layout's definition (a parity oracle)."""
    r, s = cfg.resolution, cfg.negative_slope
    act = lambda z: np.where(z > 0, z, s * z)  # noqa: E731

    def mlp(v, name):
        for i in range(cfg.decoder_layers):
            v = v @ w[f"{name}{i}.weight"] + w[f"{name}{i}.bias"]
            v = v if i == cfg.decoder_layers - 1 else act(v)
        return v

    h = x.features.astype(np.float64)
    for i in range(cfg.point_layers):
        h = act(h @ w[f"encoder0.point{i}.weight"] + w[f"encoder0.point{i}.bias"])
    h = h.max(axis=1)
    pooled = np.zeros((r**3, h.shape[1]))
    np.add.at(pooled, x.cube, h)
    g = (pooled * x.inverse_count[:, None]).reshape(r, r, r, -1)
    for i in range(cfg.conv_layers):
        W, b = w[f"encoder0.conv{i}.weight"], w[f"encoder0.conv{i}.bias"]
        pad = np.pad(g, ((1, 1), (1, 1), (1, 1), (0, 0)))
        out = np.zeros((r, r, r, W.shape[-1]))
        for di in range(3):
            for dj in range(3):
                for dk in range(3):
                    out += pad[di : di + r, dj : dj + r, dk : dk + r] @ W[di, dj, dk]
        g = act(out + b)
    f = g.reshape(r**3, -1)
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    occ = np.zeros(r**3)
    occ[x.mask_o.ravel()] = sig(mlp(f[x.mask_o.ravel()], "occupancy"))[:, 0]
    fz = np.concatenate([f, np.zeros((1, f.shape[1]))])  # row r^3: the zero feature outside the grid
    ori, pts = np.zeros((r**3, 3)), np.zeros((r**3, 3))
    flat = np.flatnonzero(mask_e)
    ijk = np.stack(np.unravel_index(flat, (r, r, r)), axis=1)
    for a, stride in enumerate((r * r, r, 1)):
        lower = np.where(ijk[:, a] > 0, flat - stride, r**3)
        ori[flat, a] = sig(mlp(np.concatenate([f[flat], fz[lower]], axis=1), "orientation"))[:, 0]
    pts[flat] = np.clip(mlp(f[flat], "point"), -1, 1)
    return occ.reshape(r, r, r), ori.reshape(r, r, r, 3), pts.reshape(r, r, r, 3)


def test_forward_matches_a_numpy_reference():
    """Torch computes exactly the documented network (what a JAX backend must match too)."""
    model = tiny(resolution=6, width=8, seed=7)
    model.fit([box_shape(400, seed=3)] * 2)  # non-trivial biases
    x = prepare_inputs(box_shape(400, seed=4).points, model.config)
    mask_e = x.mask_o.copy()
    out = model.predict_inputs(x, mask_e)
    occ, ori, pts = numpy_forward(model.get_weights(), model.config, x, mask_e)
    assert np.allclose(out.occupancy_prob, occ, atol=1e-5)
    assert np.allclose(out.orientation_prob, ori, atol=1e-5)
    assert np.allclose(out.points, pts, atol=1e-5)


def test_to_device_keeps_predictions():
    shape = box_shape(800)
    model = tiny()
    model.fit([shape])
    before = model.predict(shape.points)
    assert model.to("cpu") is model and model.device.type == "cpu"
    after = model.predict(shape.points)
    assert np.array_equal(before.occupancy_prob, after.occupancy_prob)
    assert np.isfinite(model.fit([shape])[0])
