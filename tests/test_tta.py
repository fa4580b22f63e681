"""Test-time symmetry averaging: ``Model.predict(points, tta=K)`` and ``--tta K`` on the CLI.

K = 1 is the plain prediction bit for bit; K = 48 (the whole group of signed axis permutations)
makes the prediction equivariant; K = 2 is the hand-computed mean of the original and the flipped
copy mapped back.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

import nervecore  # noqa: E402
from nervecore.cli import main  # noqa: E402
from nervecore.evaluation import network_predictor  # noqa: E402
from nervecore.grid import lower_neighbour_occupied  # noqa: E402
from nervecore.network import prepare_inputs  # noqa: E402
from nervecore.symmetry import apply_to_cubes, apply_to_grid_arrays, invert, signed_permutations  # noqa: E402
from nervecore.grid import Normalization  # noqa: E402

from .shapes import box_shape  # noqa: E402

R = 16
MATS = signed_permutations()


@pytest.fixture(scope="module")
def model():
    """A small torch network trained a few steps (so its outputs are not all below threshold)."""
    m = nervecore.create_model("torch", resolution=R, width=8, seed=1)
    m.fit([box_shape(2000, seed=3)] * 6)
    return m


@pytest.fixture(scope="module")
def cloud():
    return box_shape(2000, seed=1, offset=(0.1, -0.3, 0.2)).points * 3.0 + np.array([4.0, -1.0, 2.0])


def _fields(grid):
    return grid.occupancy, grid.orientation, grid.points, grid.occupancy_prob, grid.orientation_prob


def test_tta_1_is_the_plain_prediction_bit_for_bit(model, cloud):
    plain = model.predict(cloud)
    for a, b in zip(_fields(plain), _fields(model.predict(cloud, tta=1))):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert plain.transform == model.predict(cloud, tta=1).transform
    c, d = network_predictor(model)(cloud, []), network_predictor(model, tta=1)(cloud, [])
    for a, b in zip(_fields(c), _fields(d)):
        assert np.array_equal(a, b)


def _dense(grid):
    """(occupancy prob, orientation prob, cube-local points) of a predicted grid."""
    local = np.zeros((R, R, R, 3))
    occ = grid.occupancy
    local[occ] = grid.grid_to_local(grid.points[occ], np.argwhere(occ))
    return grid.occupancy_prob, grid.orientation_prob, local


@pytest.mark.parametrize("index", [1, 4, 7, 20, 33])  # a flip, the all-flip, rest: swaps, 3-cycles, signs
def test_tta_48_is_equivariant(model, cloud, index):
    P = MATS[index]
    base = model.predict(cloud, tta=48)
    moved = model.predict(cloud @ P.T, tta=48)
    assert base.occupancy.sum() > 50
    occ, ori, local = apply_to_grid_arrays(*_dense(base), P)
    got_occ, got_ori, got_local = _dense(moved)
    assert np.abs(got_occ - occ).max() < 1e-5
    assert np.array_equal(moved.occupancy, apply_to_cubes(base.occupancy, P))
    # A face's probability is stored on its upper cube and kept where that cube is occupied;
    # after a flip the upper cube is the other one, so compare the faces between two occupied cubes.
    faces = moved.occupancy[..., None] & lower_neighbour_occupied(moved.occupancy)
    assert faces.sum() > 50
    assert np.abs(got_ori - ori)[faces].max() < 1e-5
    assert np.abs(got_local - local).max() < 1e-5
    flags = apply_to_grid_arrays(base.occupancy, base.orientation, np.zeros((R, R, R, 3)), P)[1]
    assert np.array_equal(moved.orientation, flags)


def test_tta_48_beats_no_single_copy_asymmetry(model, cloud):
    # Sanity of the test above: without averaging the network is not equivariant.
    P = MATS[20]
    occ = apply_to_cubes(model.predict(cloud).occupancy_prob, P)
    assert np.abs(model.predict(cloud @ P.T).occupancy_prob - occ).max() > 1e-3


def test_tta_2_is_the_mean_of_the_original_and_the_flipped_copy(model, cloud):
    P = MATS[1]
    assert np.allclose(np.abs(P), np.eye(3)) and np.linalg.det(P) < 0  # a single flip
    x0 = prepare_inputs(cloud, model.config)
    # the flipped copy prepared from scratch (new KD-tree; thinning a thinned cloud keeps it)
    x1 = prepare_inputs(x0.points @ P.T, model.config, transform=Normalization())
    assert len(x1.points) == len(x0.points)
    assert np.array_equal(x1.mask_o, apply_to_cubes(x0.mask_o, P))
    o0 = model.predict_inputs(x0, x0.mask_o)
    o1 = model.predict_inputs(x1, x1.mask_o)
    back = apply_to_grid_arrays(np.asarray(o1.occupancy_prob, np.float64), np.asarray(o1.orientation_prob, np.float64),
                                np.asarray(o1.points, np.float64), invert(P))
    occ = np.where(x0.mask_o, (o0.occupancy_prob + back[0]) / 2, 0.0)
    mask_e = occ >= model.config.threshold
    ori = np.where(mask_e[..., None], (o0.orientation_prob + back[1]) / 2, 0.0)
    local = np.where(mask_e[..., None], (o0.points + back[2]) / 2, 0.0)

    grid = model.predict(cloud, tta=2, recover={"enabled": False})  # the plain threshold (recovery: below)
    assert mask_e.sum() > 50 and np.array_equal(grid.occupancy, mask_e)
    got_occ, got_ori, got_local = _dense(grid)
    assert np.abs(got_occ - occ).max() < 1e-6
    assert np.abs(got_ori - ori).max() < 1e-6
    assert np.abs(got_local - local).max() < 1e-6
    assert grid.transform == x0.transform
    # and it differs from the plain prediction (the flip is not a symmetry of the network)
    assert np.abs(grid.occupancy_prob - model.predict(cloud).occupancy_prob).max() > 1e-4


@pytest.mark.parametrize("bad", [0, -1, 49, 2.0, "4", True, None])
def test_bad_tta_values_raise(model, cloud, bad):
    with pytest.raises(ValueError, match="tta"):
        model.predict(cloud, tta=bad)
    with pytest.raises(ValueError, match="tta"):
        network_predictor(model, tta=bad)
    with pytest.raises(ValueError, match="tta"):
        nervecore.extract(cloud, model=model, tta=bad)


def test_tta_in_jax_matches_torch(model, cloud, tmp_path):
    pytest.importorskip("jax")
    pytest.importorskip("optax")
    path = model.save(tmp_path / "w.npz")
    jax_model = nervecore.load_model("jax", path)
    gt, gj = model.predict(cloud, tta=4), jax_model.predict(cloud, tta=4)
    assert np.array_equal(gt.occupancy, gj.occupancy)
    assert np.abs(gt.occupancy_prob - gj.occupancy_prob).max() < 1e-4
    assert np.abs(gt.orientation_prob - gj.orientation_prob).max() < 1e-4
    assert np.abs(gt.points - gj.points).max() < 1e-4


@pytest.fixture(scope="module")
def weights(model, tmp_path_factory):
    return model.save(tmp_path_factory.mktemp("w") / "tiny.npz")


def test_extract_command_with_tta(tmp_path, cloud, weights, capsys):
    src = tmp_path / "part.xyz"
    np.savetxt(src, cloud)
    out = tmp_path / "part.json"
    assert main(["extract", str(src), "-o", str(out), "--weights", str(weights), "--tta", "4"]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "nervecore.curves"
    assert "wrote" in capsys.readouterr().err  # progress goes to stderr, the result line to stdout
    for bad in ("0", "49"):
        assert main(["extract", str(src), "-o", str(tmp_path / "b.json"), "--weights", str(weights),
                     "--tta", bad]) == 2
        assert "--tta" in capsys.readouterr().err
    assert not (tmp_path / "b.json").exists()


def test_eval_command_with_tta(tmp_path, weights, capsys):
    shape = box_shape(3000, seed=2)
    data = tmp_path / "shapes"
    data.mkdir()
    curves = np.stack([c[np.linspace(0, len(c) - 1, 64).round().astype(int)] for c in shape.curves])
    np.savez(data / "box.npz", points=shape.points, curves=curves.astype(np.float32),
             curve_type=np.full(len(curves), 2, np.int8))
    assert main(["eval", str(data), "--weights", str(weights), "--tta", "2"]) == 0
    assert "tta2" in capsys.readouterr().out
    assert main(["eval", str(data), "--weights", str(weights), "--tta", "0"]) == 2
    assert main(["eval", str(data), "--gt", "--tta", "2"]) == 2
    assert "--gt" in capsys.readouterr().err


def test_pipeline_extract_uses_the_averaged_grid(model, cloud):
    result = nervecore.extract(cloud, model=model, tta=2)
    assert {"predict", "load_model"} <= set(result.timings)
    grid = model.predict(cloud, tta=2)
    assert np.array_equal(result.grid.occupancy, grid.occupancy)
    assert np.array_equal(result.grid.occupancy_prob, grid.occupancy_prob)
