"""torch <-> JAX parity: one weights file, the same predictions and the same training steps.

Runs when both frameworks are installed (CI installs both), skips otherwise.
"""

from __future__ import annotations


import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("jax")
pytest.importorskip("optax")

from nervecore.network import create_model, load_model, prepare_inputs  # noqa: E402
from .shapes import box_shape  # noqa: E402

ATOL = 1e-4  # the tolerance on probabilities and cube-local points (float32)

CONFIGS = {
    "default": dict(resolution=16, width=16),
    "separate": dict(resolution=8, width=8, separate_encoders=True, input_features="point", k=4,
                     point_layers=2, conv_layers=2, decoder_layers=3),
    "crease": dict(resolution=8, width=8, crease_features=True, point_layers=2, conv_layers=2, decoder_layers=3),
}




def max_differences(a, b, x) -> dict:
    """Max |a - b| of the dense outputs of two models on prepared inputs ``x``.

    Orientation and points are compared on every M_o cube (mask_e = M_o), not only on the
    few cubes an untrained network predicts occupied.
    """
    oa, ob = a.predict_inputs(x, x.mask_o), b.predict_inputs(x, x.mask_o)
    return {f: float(np.abs(getattr(oa, f) - getattr(ob, f)).max()) for f in ("occupancy_prob", "orientation_prob", "points")}


def assert_same_grid(ga, gb) -> None:
    assert np.array_equal(ga.occupancy, gb.occupancy)
    assert np.abs(ga.occupancy_prob - gb.occupancy_prob).max() < ATOL
    assert np.abs(ga.orientation_prob - gb.orientation_prob).max() < ATOL
    # Grid-frame points: cube-local error times half a cube (l / 2 = 1 / r).
    assert np.abs(ga.points - gb.points).max() < ATOL
    assert np.array_equal(ga.orientation, gb.orientation)


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def pair(request, tmp_path_factory):
    """A torch model trained 4 steps on one shape (so biases are non-zero) and its weights file."""
    shape = box_shape(2500, seed=3)
    torch_model = create_model("torch", seed=1, **CONFIGS[request.param])
    torch_model.fit([shape] * 4)
    path = tmp_path_factory.mktemp("parity") / f"{request.param}.npz"
    torch_model.save(path, optimizer=True)
    return torch_model, path, shape


def test_torch_weights_load_in_jax_and_predict_the_same(pair):
    torch_model, path, shape = pair
    jax_model = load_model("jax", weights=path)
    assert jax_model.config == torch_model.config and jax_model.steps_trained == 4
    x = prepare_inputs(shape.points, torch_model.config)
    diff = max_differences(torch_model, jax_model, x)
    assert all(d < ATOL for d in diff.values()), diff
    # End to end from the raw cloud (in another frame): the same occupied cubes and faces.
    cloud = box_shape(3000, seed=8).points * 3.0 + 5.0
    gt, gj = torch_model.predict(cloud), jax_model.predict(cloud)
    assert gt.occupancy.any()
    assert_same_grid(gt, gj)


def test_jax_weights_load_in_torch_and_back(pair, tmp_path):
    torch_model, path, shape = pair
    jax_model = load_model("jax", weights=path)
    jax_model.fit([shape] * 2)
    jax_path = tmp_path / "from-jax.npz"
    jax_model.save(jax_path)
    back = load_model("torch", weights=jax_path)
    wj, wt = jax_model.get_weights(), back.get_weights()
    assert all(np.array_equal(wj[n], wt[n]) for n in wj)  # bit-identical through the file
    x = prepare_inputs(shape.points, back.config)
    diff = max_differences(jax_model, back, x)
    assert all(d < ATOL for d in diff.values()), diff
    assert_same_grid(jax_model.predict(shape.points), back.predict(shape.points))


def test_training_steps_agree(pair):
    """Resumed from one checkpoint (weights and Adam state), both take the same steps."""
    _, path, shape = pair
    t, j = load_model("torch", weights=path), load_model("jax", weights=path)
    lt, lj = [], []
    t.fit([shape] * 3, progress=lambda i, n, parts: lt.append(parts))
    j.fit([shape] * 3, progress=lambda i, n, parts: lj.append(parts))
    for a, b in zip(lt, lj):
        for key in ("loss", "occupancy", "orientation", "point"):
            assert abs(a[key] - b[key]) <= 1e-4 * max(1.0, abs(a[key])), (key, a[key], b[key])
    wt, wj = t.get_weights(), j.get_weights()
    worst = max(float(np.abs(wt[n] - wj[n]).max()) for n in wt)
    assert worst < 1e-5, worst
    # The Adam moments are in the same names and agree up to float32 summation order
    # (gradients sum over thousands of points; ~1e-4 of each array's largest entry).
    ot, oj = t._get_optimizer_state(), j._get_optimizer_state()
    assert set(ot) == set(oj) and float(ot["step"]) == float(oj["step"]) == 7
    for k in ot:
        assert np.abs(ot[k] - oj[k]).max() <= 1e-3 * np.abs(ot[k]).max() + 1e-12, k
