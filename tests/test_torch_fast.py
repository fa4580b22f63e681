"""The torch encoder's fast CPU form (blocked fused point MLP + max, channels-last convs) computes
the same forward pass and the same gradients as the plain autograd form, to 1e-5."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import nervecore_torch.network as network  # noqa: E402
from nervecore.network import ModelConfig, create_model, prepare_inputs, prepare_targets  # noqa: E402
from nervecore_torch.model import losses  # noqa: E402
from nervecore_torch.network import NerveNet  # noqa: E402

from .shapes import box_shape  # noqa: E402


def _pair(config: ModelConfig, seed: int = 0):
    """(reference net, fast net) with the same, trained-looking weights (non-zero biases)."""
    model = create_model("torch", seed=seed, **config.to_dict())
    rng = np.random.default_rng(seed)
    weights = {n: (w + rng.normal(0, 0.05, w.shape)).astype(np.float32) for n, w in model.get_weights().items()}
    model.set_weights(weights)
    ref = NerveNet(config, reference=True)
    ref.load_state_dict(model.net.state_dict())
    assert not model.net.encoders[0].reference
    return ref, model.net


def _sample(config: ModelConfig, points=None, seed: int = 1, curves=True):
    shape = box_shape(1500, seed=seed)
    pts = shape.points if points is None else points
    inputs = prepare_inputs(pts, config)
    targets = prepare_targets(shape.curves if curves else [], inputs.transform, config.resolution)
    return inputs, targets


def _grads(net, inputs, targets):
    net.zero_grad(set_to_none=True)
    parts = losses(net, inputs, targets)
    parts["loss"].backward()
    return {k: float(v.detach()) for k, v in parts.items()}, {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}


def _close(a: torch.Tensor, b: torch.Tensor, tol: float = 1e-5) -> bool:
    scale = max(1.0, float(a.abs().max()))
    return float((a - b).abs().max()) <= tol * scale


CONFIGS = [
    dict(resolution=16, width=8),
    dict(resolution=16, width=8, input_features="point", k=4, point_layers=2, conv_layers=1, decoder_layers=2),
    dict(resolution=12, width=6, separate_encoders=True, point_layers=1),
    dict(resolution=16, width=8, input_voxel=0.0),
]


@pytest.mark.parametrize("block", [7, 1024])
@pytest.mark.parametrize("cfg", CONFIGS, ids=["both", "point-features", "separate", "no-thinning"])
def test_fast_forward_and_backward_match_the_reference(cfg, block, monkeypatch):
    monkeypatch.setattr(network, "POINT_BLOCK", block)  # 7: many blocks, a ragged last one
    config = ModelConfig(**cfg)
    ref, fast = _pair(config)
    inputs, targets = _sample(config)
    lr, gr = _grads(ref, inputs, targets)
    lf, gf = _grads(fast, inputs, targets)
    assert lr.keys() == lf.keys() and all(abs(lr[k] - lf[k]) <= 1e-5 * max(1.0, abs(lr[k])) for k in lr)
    assert gr.keys() == gf.keys() and len(gr) == len(list(ref.parameters()))
    bad = [n for n in gr if not _close(gr[n], gf[n])]
    assert not bad, bad
    with torch.no_grad():  # inference: no activations kept, the same features
        args = (torch.from_numpy(inputs.features), torch.from_numpy(inputs.cube), torch.from_numpy(inputs.inverse_count))
        for a, b in zip(ref.encode(*args), fast.encode(*args)):
            assert _close(a, b)


def test_ties_in_the_max_split_the_gradient_like_amax():
    """Duplicated points give neighbours with identical features (ties in the max)."""
    config = ModelConfig(resolution=16, width=8, input_voxel=0.0)
    ref, fast = _pair(config, seed=3)
    pts = box_shape(600, seed=2).points
    pts = np.concatenate([pts, pts, pts[:100]])  # exact duplicates
    inputs, targets = _sample(config, points=pts)
    _, gr = _grads(ref, inputs, targets)
    _, gf = _grads(fast, inputs, targets)
    assert all(_close(gr[n], gf[n]) for n in gr)


def test_tiny_clouds_with_repeated_neighbours():
    config = ModelConfig(resolution=8, width=4)
    ref, fast = _pair(config)
    for n in (1, 3, 9):
        inputs, targets = _sample(config, points=box_shape(50, seed=n).points[:n], curves=False)
        _, gr = _grads(ref, inputs, targets)
        _, gf = _grads(fast, inputs, targets)
        assert all(_close(gr[k], gf[k]) for k in gr)


def test_model_predictions_match_the_reference():
    config = ModelConfig(resolution=16, width=8)
    model = create_model("torch", seed=5, **config.to_dict())
    model.fit([box_shape(800, seed=1)] * 2)
    inputs, _ = _sample(config, seed=4)
    fast_out = model.predict_inputs(inputs, inputs.mask_o)
    weights = model.get_weights()
    model.net = NerveNet(config, reference=True)
    model._layout = model.net.named_layout()
    model.set_weights(weights)
    ref_out = model.predict_inputs(inputs, inputs.mask_o)
    for a, b in ((fast_out.occupancy_prob, ref_out.occupancy_prob), (fast_out.orientation_prob, ref_out.orientation_prob),
                 (fast_out.points, ref_out.points)):
        assert np.allclose(a, b, atol=1e-5)
