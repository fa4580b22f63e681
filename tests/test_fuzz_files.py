"""Mutated files (#17): truncation, bit flips and header edits of valid PLY, .npy, .npz, weights
and grid files give a clear ``ValueError`` naming the file, or a correct result - never any
other exception (and from the CLI: exit 0 or one line with exit 2, never 70)."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervecore.cli import main
from nervecore.data import read_points
from nervecore.grid import NerveGrid
from nervecore.network import ModelConfig, init_weights, read_weights, write_weights

PTS = np.random.default_rng(0).uniform(-1, 1, (120, 3)).astype(np.float32)
TINY = ModelConfig(resolution=8, width=4, k=4, point_layers=1, conv_layers=1, decoder_layers=2)
HEADER_EDITS = [(b"vertex 120", b"vertex 1200"), (b"vertex 120", b"vertex -1"), (b"float x", b"list x"),
                (b"float y", b"float"), (b"ascii", b"binary_big_endian"), (b"binary_little_endian", b"ascii"),
                (b"end_header", b"end"), (b"element", b"elem"), (b"float z", b"uchar z"),
                (b"'descr': '<f4'", b"'descr': '|O'"), (b"(120, 3)", b"(120000000000, 3)"),
                (b"(120, 3)", b"(3,)"), (b"'fortran_order': False", b"'fortran_order': 7")]


def _ply(binary: bool) -> bytes:
    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\nelement vertex {len(PTS)}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n").encode()
    body = PTS.astype("<f4").tobytes() if binary else "".join(f"{x} {y} {z}\n" for x, y, z in PTS).encode()
    return head + body


def _npy() -> bytes:
    buf = io.BytesIO()
    np.save(buf, PTS)
    return buf.getvalue()


def _npz(compressed: bool) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED) as zf:
        zf.writestr("points.npy", _npy())
    return buf.getvalue()


VALID = {"a.ply": _ply(False), "b.ply": _ply(True), "c.npy": _npy(), "d.npz": _npz(False), "e.npz": _npz(True)}


@st.composite
def mutations(draw, data: bytes):
    """(kind, mutated bytes): a truncation, 1-3 bit flips, or one header edit."""
    kind = draw(st.sampled_from(["truncate", "flip", "edit"]))
    raw = bytearray(data)
    if kind == "truncate":
        return kind, bytes(raw[: draw(st.integers(0, len(raw) - 1))])
    if kind == "flip":
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << draw(st.integers(0, 7))
        return kind, bytes(raw)
    old, new = draw(st.sampled_from(HEADER_EDITS))
    return kind, bytes(raw).replace(old, new, 1)


def _check_points_or_error(path):
    try:
        pts = read_points(path, min_points=1)
    except ValueError as exc:
        assert str(path) in str(exc), str(exc)
        return None
    assert pts.ndim == 2 and pts.shape[1] == 3 and np.isfinite(pts).all()
    return pts


@pytest.mark.parametrize("name", sorted(VALID))
@given(data=st.data())
@settings(max_examples=40)
def test_mutated_point_files(tmp_path_factory, name, data):
    kind, raw = data.draw(mutations(VALID[name]))
    path = tmp_path_factory.mktemp("m") / name
    path.write_bytes(raw)
    pts = _check_points_or_error(path)
    if pts is not None and raw == VALID[name]:
        assert np.allclose(pts, PTS, atol=1e-6)
    if name.endswith(".npz"):  # eval's and training's reader of the same files
        from nervecore.data import load_sample

        try:
            load_sample(path)
        except ValueError as exc:
            assert str(path) in str(exc), str(exc)


@pytest.fixture(scope="module")
def weights_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "w.npz"
    write_weights(path, TINY, init_weights(TINY), optimizer=None, extra={"epochs_trained": 1})
    return path.read_bytes()


WEIGHT_EDITS = [(b'"resolution": 8', b'"resolution": 1024'), (b'"k": 4', b'"k": 1e9'), (b'{"', b'["'),
                (b'"width": 4', b'"width": "4"'), (b"<f4", b"<U1"), (b"<f4", b"|O"), (b"(4,)", b"(400000000000,)")]


@given(data=st.data())
@settings(max_examples=60)
def test_mutated_weights(tmp_path_factory, weights_bytes, data):
    kind = data.draw(st.sampled_from(["truncate", "flip", "edit"]))
    raw = bytearray(weights_bytes)
    if kind == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] ^= 1 << data.draw(st.integers(0, 7))
    else:
        old, new = data.draw(st.sampled_from(WEIGHT_EDITS))
        raw = bytearray(bytes(raw).replace(old, new, 1))
    path = tmp_path_factory.mktemp("w") / "m.npz"
    path.write_bytes(bytes(raw))
    try:
        config, w, _, _ = read_weights(path)
    except ValueError as exc:
        assert str(path) in str(exc), str(exc)
    else:  # read fine: then it is the same model (a flip in an unchecked zip field, e.g. a timestamp)
        assert config == TINY and all(np.isfinite(v).all() for v in w.values())


@given(data=st.data())
@settings(max_examples=40)
def test_mutated_grids(tmp_path_factory, data):
    from nervecore.grid import encode

    folder = tmp_path_factory.mktemp("g")
    grid = encode([np.linspace([-0.5, -0.5, 0.1], [0.5, 0.4, 0.1], 50)], resolution=8)
    raw = bytearray(grid.save(folder / "g.npz").read_bytes())
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] ^= 1 << data.draw(st.integers(0, 7))
    path = folder / "m.npz"
    path.write_bytes(bytes(raw))
    try:
        NerveGrid.load(path).validate()
    except ValueError as exc:
        assert str(path) in str(exc)


@given(data=st.data())
@settings(max_examples=15)
def test_mutated_files_from_the_cli(tmp_path_factory, data):
    """The whole command: exit 0 with an output, or exit 2 with one line naming the file."""
    import contextlib

    name = data.draw(st.sampled_from(sorted(VALID)))
    _, raw = data.draw(mutations(VALID[name]))
    folder = tmp_path_factory.mktemp("cli")
    src, out = folder / name, folder / "o.json"
    src.write_bytes(raw)
    wpath = folder / "w.npz"
    write_weights(wpath, TINY, init_weights(TINY))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["extract", str(src), "-o", str(out), "--weights", str(wpath), "-q"])
    assert rc in (0, 2), err.getvalue()
    if rc == 2:
        assert err.getvalue().count("\n") == 1 and str(src) in err.getvalue() and not out.exists()
    else:
        assert out.is_file()
