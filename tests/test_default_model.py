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
