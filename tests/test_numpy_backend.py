"""The plain-NumPy forward pass (backend "numpy") against the torch backend, to 1e-5."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from nervecore.network import available_backends, create_model, default_weights_path, load_model, prepare_inputs

from .shapes import box_shape

torch = pytest.importorskip("torch")

CONFIGS = [
    dict(resolution=16, width=8),
    dict(resolution=16, width=8, input_features="point", k=4, point_layers=2, conv_layers=1, decoder_layers=2),
    dict(resolution=12, width=6, separate_encoders=True, decoder_layers=1),
    dict(resolution=10, width=5, input_voxel=0.0, negative_slope=0.2),
]


def _trained(cfg, tmp_path):
    model = create_model("torch", seed=2, **cfg)
    model.fit([box_shape(900, seed=s) for s in range(2)] * 2)
    return model.save(tmp_path / "w.npz")


def _assert_outputs_close(a, b, tol=1e-5):
    assert np.abs(a.occupancy_prob - b.occupancy_prob).max() <= tol
    assert np.abs(a.orientation_prob - b.orientation_prob).max() <= tol
    assert np.abs(a.points - b.points).max() <= tol
    assert np.array_equal(a.mask_e, b.mask_e)


@pytest.mark.parametrize("cfg", CONFIGS, ids=["both", "point-features", "separate", "slope-0.2"])
def test_numpy_forward_matches_torch(cfg, tmp_path):
    path = _trained(cfg, tmp_path)
    t, n = load_model("torch", path), load_model("numpy", path)
    assert n.backend == "numpy" and n.config == t.config
    x = prepare_inputs(box_shape(1200, seed=7).points, t.config)
    _assert_outputs_close(t.predict_inputs(x, x.mask_o), n.predict_inputs(x, x.mask_o))  # every M_o cube
    _assert_outputs_close(t.predict_inputs(x), n.predict_inputs(x))  # predicted M_e
    gt, gn = t.predict(box_shape(700, seed=8).points, tta=3), n.predict(box_shape(700, seed=8).points, tta=3)
    assert np.abs(gt.occupancy_prob - gn.occupancy_prob).max() <= 1e-5
    w = n.get_weights()
    assert all(np.array_equal(w[k], v) for k, v in t.get_weights().items())


def test_packaged_model_in_numpy_matches_torch():
    if not default_weights_path(32).is_file():
        pytest.skip("no packaged weights")
    t, n = load_model("torch"), load_model("numpy")
    pts = box_shape(20000, seed=3).points
    a, b = t.predict(pts), n.predict(pts)
    assert np.abs(a.occupancy_prob - b.occupancy_prob).max() <= 1e-5
    assert np.abs(a.orientation_prob - b.orientation_prob).max() <= 1e-5
    assert np.array_equal(a.occupancy, b.occupancy) and np.abs(a.points - b.points).max() <= 1e-5


def test_numpy_backend_does_not_train():
    model = create_model("numpy", resolution=8, width=4)
    assert "numpy" in available_backends()
    with pytest.raises(NotImplementedError, match="only predicts"):
        model.fit([box_shape(300)])


def test_numpy_backend_and_the_extract_command_import_no_framework(tmp_path):
    if not default_weights_path(32).is_file():
        pytest.skip("no packaged weights")
    np.save(tmp_path / "cloud.npy", box_shape(3000, seed=1).points)
    code = (
        "import sys, numpy as np, nervecore\n"
        "from nervecore.cli import main\n"
        f"nervecore.load_model('numpy').predict(np.load({str(tmp_path / 'cloud.npy')!r}))\n"
        f"assert main(['extract', {str(tmp_path / 'cloud.npy')!r}, '-o', {str(tmp_path / 'out.json')!r}]) == 0\n"
        "print('loaded:' + ','.join(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'jax', 'jaxlib'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "loaded:"
    assert (tmp_path / "out.json").is_file()
