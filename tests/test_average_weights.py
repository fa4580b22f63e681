"""average_weights: the uniform mean of weights files of one architecture, written whole."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.network import ModelConfig, average_weights, init_weights, read_weights, write_weights

CONFIG = ModelConfig(resolution=8, width=8, k=4, point_layers=2, conv_layers=1, decoder_layers=2)


def _file(tmp_path, name, seed, config=CONFIG, steps=0):
    w = init_weights(config, seed)
    rng = np.random.default_rng(seed)
    w = {n: (v + rng.normal(0, 0.1, v.shape)).astype(np.float32) for n, v in w.items()}
    return write_weights(tmp_path / name, config, w, extra={"steps_trained": steps}), w


@settings(max_examples=5, deadline=None)
@given(count=st.integers(1, 4), seed=st.integers(0, 50))
def test_the_average_is_the_mean_of_every_array(tmp_path_factory, count, seed):
    tmp = tmp_path_factory.mktemp("avg")
    files, arrays = zip(*(_file(tmp, f"w{i}.npz", seed + i, steps=100 * i) for i in range(count)))
    out = average_weights(files, tmp / "mean.npz")
    config, weights, optimizer, extra = read_weights(out)
    assert config == CONFIG and optimizer is None
    assert set(weights) == set(arrays[0])
    for name in weights:
        expect = np.mean([a[name].astype(np.float64) for a in arrays], axis=0)
        assert weights[name].dtype == np.float32
        assert np.allclose(weights[name], expect, atol=1e-6)
    assert extra["average_of"] == [{"file": f"w{i}.npz", "steps_trained": 100 * i} for i in range(count)]


def test_one_file_averages_to_itself(tmp_path):
    f, w = _file(tmp_path, "a.npz", 3)
    _, got, _, _ = read_weights(average_weights([f], tmp_path / "b.npz"))
    assert all(np.array_equal(got[n], w[n]) for n in w)


def test_errors_name_the_problem(tmp_path):
    a, _ = _file(tmp_path, "a.npz", 1)
    wide, _ = _file(tmp_path, "wide.npz", 2, config=dataclasses.replace(CONFIG, width=12))
    other, _ = _file(tmp_path, "slope.npz", 2, config=dataclasses.replace(CONFIG, negative_slope=0.2))
    with pytest.raises(ValueError, match="wide.npz: its config differs"):
        average_weights([a, wide], tmp_path / "x.npz")
    with pytest.raises(ValueError, match="slope.npz: its config differs"):
        average_weights([a, other], tmp_path / "x.npz")
    with pytest.raises(ValueError, match="no weights files"):
        average_weights([], tmp_path / "x.npz")
    with pytest.raises(ValueError, match="is one of the inputs"):
        average_weights([a], a)
    with pytest.raises(FileNotFoundError):
        average_weights([a, tmp_path / "missing.npz"], tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()  # nothing half-written
