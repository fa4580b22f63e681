"""Shape validation and the .npz sample format (save/load round trip, dev-set files)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore import Normalization
from nervecore.data import CURVE_KINDS, Shape, load_sample, save_sample
from nervecore.data.shape import kind_code, kind_from_code


def _shape(rng: np.random.Generator, n_curves: int = 3, n_points: int = 100) -> Shape:
    curves = [rng.uniform(-0.9, 0.9, (int(rng.integers(2, 20)), 3)) for _ in range(n_curves)]
    kinds = [CURVE_KINDS[int(rng.integers(0, len(CURVE_KINDS)))] for _ in range(n_curves)]
    pts = rng.uniform(-0.95, 0.95, (n_points, 3))
    nrm = rng.normal(size=(n_points, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return Shape(points=pts, curves=curves, kinds=kinds, normals=nrm,
                 transform=Normalization(center=rng.normal(size=3), scale=float(rng.uniform(0.1, 10))),
                 name="s", meta={"seed": 3, "family": "plate"})


def test_kind_codes_match_dev_set_and_round_trip():
    assert (kind_code("bspline"), kind_code("line"), kind_code("circle"), kind_code("arc")) == (1, 2, 3, 4)
    for k in CURVE_KINDS:
        assert kind_from_code(kind_code(k)) == k
    with pytest.raises(ValueError, match="unknown curve kind"):
        kind_code("spiral")
    with pytest.raises(ValueError, match="unknown curve type code"):
        kind_from_code(9)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"points": np.zeros((5, 2))}, "points must be an"),
        ({"points": np.full((5, 3), np.nan)}, "NaN"),
        ({"curves": [np.zeros((1, 3))], "kinds": ["line"]}, "curve 0"),
        ({"curves": [np.array([[0, 0, 0], [np.inf, 0, 0]])], "kinds": ["line"]}, "NaN or inf"),
        ({"kinds": ["line"]}, "3 curves but 1 kinds"),
        ({"kinds": ["line", "line", "helix"]}, "unknown curve kind"),
        ({"normals": np.zeros((7, 3))}, "normals shape"),
        ({"rotation": np.ones((3, 3))}, "orthonormal"),
    ],
)
def test_shape_rejects_bad_fields(change, message):
    base = _shape(np.random.default_rng(0))
    with pytest.raises(ValueError, match=message):
        base.replace(**change)


@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), n_curves=st.integers(0, 6), rotated=st.booleans())
def test_sample_round_trip(tmp_path_factory, seed, n_curves, rotated):
    rng = np.random.default_rng(seed)
    shape = _shape(rng, n_curves)
    if rotated:
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        shape = shape.replace(rotation=q)
    path = tmp_path_factory.mktemp("s") / "x.npz"
    save_sample(path, shape)
    back = load_sample(path)
    np.testing.assert_array_equal(back.points, shape.points)
    np.testing.assert_array_equal(back.normals, shape.normals)
    assert back.kinds == shape.kinds and back.name == shape.name and back.meta == shape.meta
    assert len(back.curves) == len(shape.curves)
    for a, b in zip(back.curves, shape.curves):
        np.testing.assert_allclose(a, b, atol=1e-6)  # curves are stored as float32
    assert back.transform == shape.transform
    if rotated:
        np.testing.assert_allclose(back.rotation, shape.rotation)
    x = rng.normal(size=(10, 3))
    np.testing.assert_allclose(back.shape_to_source(back.source_to_shape(x)), x, atol=1e-9)


def test_load_sample_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_sample(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable .npz"):
        load_sample(bad)
    np.savez(tmp_path / "nopts.npz", curves=np.zeros((1, 4, 3)))
    with pytest.raises(ValueError, match="no 'points' array"):
        load_sample(tmp_path / "nopts.npz")
    np.savez(tmp_path / "nan.npz", points=np.full((100, 3), np.nan))
    with pytest.raises(ValueError, match="nan.npz.*NaN"):
        load_sample(tmp_path / "nan.npz")
    np.savez(tmp_path / "code.npz", points=np.zeros((100, 3)), curves=np.zeros((1, 4, 3)), curve_type=[7])
    with pytest.raises(ValueError, match="code.npz.*unknown curve type code"):
        load_sample(tmp_path / "code.npz")


def test_load_points_only_npz(tmp_path):
    np.savez(tmp_path / "p.npz", points=np.zeros((100, 3)))
    s = load_sample(tmp_path / "p.npz")
    assert s.num_points == 100 and s.curves == [] and s.name == "p"


def test_load_dev_set_files(abc_dev_dir):
    for path in sorted(abc_dev_dir.glob("*.npz"))[:3]:
        s = load_sample(path)
        with np.load(path) as raw:
            assert len(s.curves) == len(raw["curves"])
            assert s.points.shape == raw["points"].shape
        assert set(s.kinds) <= {"line", "circle", "arc", "bspline"}


def test_import_data_without_ocp_and_clear_error():
    """nervecore.data imports without OpenCascade; functions needing it name the [cad] extra."""
    code = (
        "import sys\n"
        "sys.modules['OCP'] = None\n"  # makes 'import OCP' fail as if it were not installed
        "import nervecore, nervecore.data\n"
        "assert not [m for m in sys.modules if m.startswith('OCP.')]\n"
        "try:\n"
        "    nervecore.data.synthetic_shape(0)\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "nervecore[cad]" in out.stdout
