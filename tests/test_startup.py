"""Start-up: prediction builds and imports no training machinery; Adam is built by training.

The torch backend builds ``torch.optim.Adam`` (which imports ``torch._dynamo``, about as long as
importing torch) only when training starts; a checkpoint's Adam state waits until then, so
``load_model(checkpoint)`` then ``fit`` continues exactly as a straight run.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nervecore.network import create_model, load_model, read_weights  # noqa: E402

from .shapes import box_shape  # noqa: E402


def tiny(**config):
    return create_model("torch", resolution=config.pop("resolution", 16), width=config.pop("width", 8), **config)


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_predict_and_extract_import_no_optimizer_or_compiler(tmp_path):
    model = tiny()
    model.fit([box_shape(500, seed=1)])
    model.save(tmp_path / "ckpt.npz", optimizer=True)
    np.save(tmp_path / "cloud.npy", box_shape(800, seed=2).points)
    code = (
        "import sys, numpy as np, nervecore\n"
        "from nervecore.cli import main\n"
        f"m = nervecore.load_model('torch', {str(tmp_path / 'ckpt.npz')!r})\n"
        f"m.predict(np.load({str(tmp_path / 'cloud.npy')!r}))\n"
        f"assert main(['extract', {str(tmp_path / 'cloud.npy')!r}, '-o', {str(tmp_path / 'out.json')!r},"
        f" '--weights', {str(tmp_path / 'ckpt.npz')!r}]) == 0\n"
        "assert m._optimizer is None\n"
        "print('loaded:' + ','.join(sorted(n for n in sys.modules if n.split('.')[:2] in (['torch', '_dynamo'], "
        "['torch', '_inductor']) or n == 'sympy')))\n"
    )
    assert _run(code).splitlines()[-1] == "loaded:"


def test_checkpoint_then_fit_continues_exactly(tmp_path):
    shapes = [box_shape(600, seed=s) for s in range(2)]
    straight = tiny(seed=4)
    straight.fit(shapes, epochs=2)
    first = tiny(seed=4)
    first.fit(shapes, epochs=1)
    first.save(tmp_path / "ckpt.npz", optimizer=True)
    resumed = load_model("torch", weights=tmp_path / "ckpt.npz")
    assert resumed._optimizer is None  # loading builds no optimizer ...
    resumed.predict(shapes[0].points)
    assert resumed._optimizer is None  # ... nor does predicting
    resumed.fit(shapes, epochs=1)
    eager = load_model("torch", weights=tmp_path / "ckpt.npz")
    eager.optimizer  # noqa: B018  (Adam built, and the state applied, before any step)
    eager.fit(shapes, epochs=1)
    ws, wr, we = straight.get_weights(), resumed.get_weights(), eager.get_weights()
    assert all(np.array_equal(ws[n], wr[n]) and np.array_equal(ws[n], we[n]) for n in ws)
    so, ro = straight._get_optimizer_state(), resumed._get_optimizer_state()
    assert set(so) == set(ro) and all(np.array_equal(so[k], ro[k]) for k in so)


def test_loaded_adam_state_is_saved_back_unchanged(tmp_path):
    model = tiny(seed=1)
    model.fit([box_shape(500, seed=3)] * 2)
    model.save(tmp_path / "a.npz", optimizer=True)
    loaded = load_model("torch", weights=tmp_path / "a.npz")
    loaded.save(tmp_path / "b.npz", optimizer=True)  # never trained: the pending state goes back
    _, _, a, _ = read_weights(tmp_path / "a.npz")
    _, _, b, _ = read_weights(tmp_path / "b.npz")
    assert set(a) == set(b) and all(np.array_equal(a[k], b[k]) for k in a)
    assert tiny()._get_optimizer_state() is None  # a fresh model has none


def test_optimizer_state_shape_is_checked(tmp_path):
    model = tiny()
    model.fit([box_shape(500)])
    state = model._get_optimizer_state()
    name = next(k for k in state if k.startswith("m."))
    state[name] = state[name][..., :1]
    with pytest.raises(ValueError, match="optimizer state m.*shape"):
        tiny()._set_optimizer_state(state)


def test_jax_checkpoint_then_fit_continues_exactly(tmp_path):
    pytest.importorskip("jax")
    pytest.importorskip("optax")
    shapes = [box_shape(600, seed=s) for s in range(2)]

    def jax_tiny():
        return create_model("jax", resolution=16, width=8, seed=4)

    straight = jax_tiny()
    straight.fit(shapes, epochs=2)
    first = jax_tiny()
    first.fit(shapes, epochs=1)
    first.save(tmp_path / "ckpt.npz", optimizer=True)
    resumed = load_model("jax", weights=tmp_path / "ckpt.npz")
    assert resumed._opt_state is None  # no optimizer state made by loading ...
    resumed.predict(shapes[0].points)
    assert resumed._opt_state is None  # ... or predicting
    resumed.save(tmp_path / "again.npz", optimizer=True)  # the loaded state goes back unchanged
    a, b = read_weights(tmp_path / "ckpt.npz")[2], read_weights(tmp_path / "again.npz")[2]
    assert set(a) == set(b) and all(np.array_equal(a[k], b[k]) for k in a)
    resumed.fit(shapes, epochs=1)
    ws, wr = straight.get_weights(), resumed.get_weights()
    assert all(np.array_equal(ws[n], wr[n]) for n in ws)
