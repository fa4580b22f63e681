"""The packaged default model: loads offline in both backends and finds the built-in part's
edges (12 lines and 2 circles of a plate with a hole)."""

from __future__ import annotations

import numpy as np
import pytest

import nervecore
from nervecore.evaluation import curve_points
from nervecore.metrics import curve_distances, resample_curves
from nervecore.network import default_weights_path
from nervecore.samples import plate_with_hole

pytestmark = pytest.mark.skipif(not default_weights_path(32).is_file(), reason="no packaged weights")


@pytest.fixture(scope="module")
def part():
    return plate_with_hole(n_points=32768, seed=11)


def test_torch_default_finds_the_plate(part):
    pytest.importorskip("torch")
    result = nervecore.extract(part.points, backend="torch")
    l_input = result.grid.cube_size / result.grid.transform.scale
    _, hd = curve_distances(curve_points(result.curves), resample_curves(part.curves, 0.01))
    assert hd < 2 * l_input
    kinds = sorted(c.kind for c in result.curves)
    assert kinds.count("circle") == 2 and kinds.count("line") >= 12


def test_backends_agree_on_the_default(part):
    pytest.importorskip("torch")
    pytest.importorskip("jax")
    a = nervecore.load_model("torch").predict(part.points)
    b = nervecore.load_model("jax").predict(part.points)
    assert np.array_equal(a.occupancy, b.occupancy)
    assert np.abs(a.occupancy_prob - b.occupancy_prob).max() < 1e-4


@pytest.mark.skipif(not default_weights_path(64).is_file(), reason="no packaged 64^3 weights")
def test_the_64_cube_model_finds_the_plate_more_closely(part):
    """The second packaged file (`--resolution 64`): a 64^3 grid, the plate's edges, and a
    Hausdorff distance within two of its (half-size) cubes."""
    model = nervecore.load_model("numpy", weights=default_weights_path(64))
    result = nervecore.extract(part.points, model=model)
    assert result.grid.resolution == 64
    l_input = result.grid.cube_size / result.grid.transform.scale
    _, hd = curve_distances(curve_points(result.curves), resample_curves(part.curves, 0.01))
    assert hd < 2 * l_input
    kinds = sorted(c.kind for c in result.curves)
    assert kinds.count("circle") == 2 and kinds.count("line") >= 12


def test_extract_resolution_picks_the_packaged_file(tmp_path, capsys):
    from nervecore.cli import main

    pts = plate_with_hole(n_points=4096, seed=3).points
    src = tmp_path / "plate.npy"
    np.save(src, pts)
    assert main(["extract", str(src), "-o", str(tmp_path / "a.json"), "--resolution", "64", "-q"]) == 0
    assert main(["extract", str(src), "-o", str(tmp_path / "c.json"), "--weights", str(default_weights_path(64)), "-q"]) == 0
    assert main(["extract", str(src), "-o", str(tmp_path / "d.json"), "-q"]) == 0
    a, c, d = ((tmp_path / n).read_text() for n in ("a.json", "c.json", "d.json"))
    assert a == c and a != d  # the 64^3 file, not the default one
    assert main(["extract", str(src), "-o", str(tmp_path / "b.json"), "--resolution", "48", "-q"]) == 2
    err = capsys.readouterr().err
    assert "no packaged model at that resolution" in err and "32, 64" in err


@pytest.mark.skipif(not default_weights_path(64).is_file(), reason="no packaged 64^3 weights")
def test_a_sparse_cloud_on_the_64_cube_model_is_warned_about(tmp_path, capsys):
    """Below SPARSE_BELOW[64] points the 32^3 default scored better on the held-out split: the
    64^3 model still runs (exit 0, the file written) but says so; -q silences it, and the
    default model or a dense cloud gets no such warning."""
    from nervecore.cli import main
    from nervecore.commands.extract import SPARSE_BELOW

    pts = plate_with_hole(n_points=SPARSE_BELOW[64] + 4096, seed=3).points
    sparse, dense = tmp_path / "sparse.npy", tmp_path / "dense.npy"
    np.save(sparse, pts[:4096])
    np.save(dense, pts)
    capsys.readouterr()
    assert main(["extract", str(sparse), "-o", str(tmp_path / "a.json"), "--resolution", "64"]) == 0
    err = capsys.readouterr().err
    assert (tmp_path / "a.json").is_file()
    assert "4096 points is sparse for a 64^3 model" in err and "--resolution 32" in err
    for argv in (["--resolution", "64", "-q"], []):
        assert main(["extract", str(sparse), "-o", str(tmp_path / "b.json"), "--force", *argv]) == 0
        assert "is sparse for" not in capsys.readouterr().err
    assert main(["extract", str(dense), "-o", str(tmp_path / "c.json"), "--resolution", "64"]) == 0
    assert "is sparse for" not in capsys.readouterr().err
