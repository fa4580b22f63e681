"""The helpers of benchmarks/refine_sweep.py (post-processing variants on cached grids)."""

from types import SimpleNamespace

import numpy as np
import pytest

import nervecore

from .benchmark_module import load_benchmark


def _bench():
    return load_benchmark("refine_sweep")


def test_variants_split_refine_and_fit_options():
    b = _bench()
    assert b.parse_variant("default") == ("default", {}, {}, {})
    name, refine, fit, check = b.parse_variant(
        "x:delta_r=3,hooks=True,fit.split_turn=30,restore_min_vertices=2,check.enabled=False")
    assert name == "x" and refine == {"delta_r": 3, "hooks": True, "restore_min_vertices": 2}
    assert fit == {"split_turn": 30} and check == {"enabled": False}
    with pytest.raises(SystemExit, match="not opt=value"):
        b.parse_variant("x:delta_r")


def test_rows_are_point_counts_or_noise():
    b = _bench()
    assert b.parse_row("4096") == (4096, 0.0)
    assert b.parse_row("noise0.5") == (None, 0.5)


def test_grids_are_predicted_once_and_read_back_from_the_cache(tmp_path):
    b = _bench()
    line = np.array([[-0.5, 0.1, 0.1], [0.5, 0.1, 0.1]])
    grid = nervecore.encode([line], resolution=16)
    calls = []

    class Model:
        resolution = 16

        def predict(self, points, recover=None):
            calls.append(len(points))
            return grid

    shapes = [SimpleNamespace(name=f"s{i}", points=np.random.default_rng(i).uniform(-1, 1, (300, 3)),
                              curves=[line]) for i in range(2)]
    first = b.cached_grids(Model(), "tag", shapes, "200", tmp_path)
    assert calls == [200, 200] and sorted(p.name for p in tmp_path.iterdir()) == ["tag-200-s0.npz", "tag-200-s1.npz"]
    again = b.cached_grids(Model(), "tag", shapes, "200", tmp_path)
    assert calls == [200, 200]  # nothing predicted the second time
    for (s, p, g), (s2, p2, g2) in zip(first, again):
        assert s is s2 and np.array_equal(p, p2)  # the same seeded subsample
        assert np.array_equal(g.occupancy, g2.occupancy) and np.array_equal(g.points, g2.points)
