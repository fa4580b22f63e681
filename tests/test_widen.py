"""Widening a trained network (Net2WiderNet): the same function, then room to learn."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.network import ModelConfig, backend_class, init_weights, prepare_inputs
from nervecore.network.widen import widen_weights

from .shapes import box_shape


def _outputs(config, weights, inputs):
    out = backend_class("numpy")(config, weights=weights).predict_inputs(inputs)
    return [np.asarray(getattr(out, k)) for k in ("occupancy_prob", "orientation_prob", "points")]


def _trained_like(config, seed):
    """Random weights with biases set too (init_weights leaves them zero), so a wrong bias copy shows."""
    rng = np.random.default_rng(seed)
    w = init_weights(config, seed)
    return {n: (rng.normal(0, 0.1, v.shape).astype(np.float32) if n.endswith(".bias") else v) for n, v in w.items()}


@settings(max_examples=6, deadline=None)
@given(wide=st.integers(8, 21), separate=st.booleans(), seed=st.integers(0, 3))
def test_widened_network_computes_the_same_function(wide, separate, seed):
    config = ModelConfig(resolution=8, width=8, separate_encoders=separate)
    w = _trained_like(config, seed)
    inputs = prepare_inputs(box_shape(600, seed=seed).points, config)
    wide_config, ww = widen_weights(w, config, wide, seed=seed, noise=0.0)
    assert wide_config == dataclasses.replace(config, width=wide)
    assert all(ww[n].shape[-1] in (wide, 1, 3) for n in ww)
    for a, b in zip(_outputs(config, w, inputs), _outputs(wide_config, ww, inputs)):
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_noise_separates_the_copies_and_keeps_the_outputs_close():
    config = ModelConfig(resolution=8, width=8)
    w = _trained_like(config, 0)
    inputs = prepare_inputs(box_shape(600, seed=0).points, config)
    wide_config, ww = widen_weights(w, config, 12, seed=0, noise=0.01)
    orig = w["encoder0.point0.weight"]
    copies = [widen_weights(w, config, 12, seed=0, noise=n)[1]["encoder0.point0.weight"] for n in (0.0, 0.01)]
    for exact, noisy in zip(copies[0].T[8:], copies[1].T[8:]):  # each new unit copies an old one, plus noise
        assert any(np.array_equal(exact, col) for col in orig.T)
        assert not any(np.array_equal(noisy, col) for col in orig.T) and np.abs(noisy - exact).max() < 0.05 * orig.std()
    assert np.array_equal(copies[1][:, :8], orig)  # the original units are untouched
    diffs = [np.abs(a - b).max() for a, b in zip(_outputs(config, w, inputs), _outputs(wide_config, ww, inputs))]
    assert 0 < max(diffs) < 0.05


def test_widen_refuses_a_narrower_width_and_keeps_an_equal_one():
    config = ModelConfig(resolution=8, width=8)
    w = init_weights(config, 0)
    with pytest.raises(ValueError, match="width must be an int >= the model's width 8"):
        widen_weights(w, config, 6)
    same_config, same = widen_weights(w, config, 8)
    assert same_config == config and all(np.array_equal(same[n], w[n]) for n in w)
