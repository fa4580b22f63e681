"""Real ABC shapes (the dev set, when ../shared is present): every shape encodes into a valid
grid whose decoded PWL stays within the representation's error bound."""

from __future__ import annotations

import numpy as np
import pytest

import nervecore
from nervecore.metrics import curve_distances, resample_curves


@pytest.mark.parametrize("resolution", [32, 64])
def test_every_dev_shape_round_trips(abc_dev_dir, resolution):
    for f in sorted(abc_dev_dir.glob("*.npz")):
        with np.load(f) as d:
            points, curves = d["points"], d["curves"]
        norm = nervecore.normalization_for(points)
        grid = nervecore.encode([norm.to_grid(c) for c in curves], resolution).validate()
        pwl = nervecore.to_pwl(grid)
        assert pwl.num_vertices == grid.num_occupied > 0, f.name
        _, hd = curve_distances(norm.to_input(pwl.sample(0.01 * norm.scale)), resample_curves(curves, 0.01))
        l_input = grid.cube_size / norm.scale  # cube edge in the data frame
        assert hd <= np.sqrt(3) * l_input, f"{f.name}: HD {hd:.4f} above the cube diagonal"
