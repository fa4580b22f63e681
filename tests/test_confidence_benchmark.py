"""The helpers of benchmarks/confidence.py (per-path confidence vs spurious paths)."""

import numpy as np
from scipy.spatial import cKDTree

import nervecore
from nervecore.metrics import resample_curves
from nervecore.grid import to_pwl

from .benchmark_module import load_benchmark

R = 16


def _bench():
    return load_benchmark("confidence")


def _grid_with_branch():
    """A GT line along x through cube row (., 8, 8) with probability 0.95, plus a 6-cube branch
    along y from cube (8, 8, 8) with probability 0.55 (not on any GT curve)."""
    l = 2.0 / R
    y = z = (8 + 0.5) * l - 1.0
    line = np.array([[-0.95, y, z], [0.95, y, z]])
    grid = nervecore.encode([line], resolution=R)
    grid.occupancy_prob = np.where(grid.occupancy, 0.95, 0.0)
    grid.orientation_prob = np.where(grid.orientation, 0.95, 0.0)
    for j in range(9, 15):
        c = (8, j, 8)
        grid.occupancy[c] = True
        grid.occupancy_prob[c] = 0.55
        grid.points[c] = (np.array(c) + 0.5) * l - 1.0
        grid.orientation[c + (1,)] = True
        grid.orientation_prob[c + (1,)] = 0.55
    return grid.validate(), line


def test_auc_matches_brute_force():
    bench = _bench()
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = rng.integers(0, 5, 60).astype(float)
        pos = rng.random(60) < 0.4
        w = rng.random(60)
        p, n = s[pos][:, None], s[~pos][None, :]
        win = (p > n) + 0.5 * (p == n)
        ww = w[pos][:, None] * w[~pos][None, :]
        assert np.isclose(bench.auc(s, pos), win.mean())
        assert np.isclose(bench.auc(s, pos, w), (win * ww).sum() / ww.sum())


def test_removable_respects_the_budget_and_the_length_cap():
    bench = _bench()
    score = np.array([0.1, 0.2, 0.3, 0.4, 0.9])
    length = np.array([1.0, 1.0, 1.0, 1.0, 100.0])
    spurious = np.array([True, True, False, True, False])
    assert bench.removable(score, length, spurious, 0.01) == (1.0, 0.9)  # the true 1 l is < 1% of 101 l
    share, t = bench.removable(score, length, spurious, 0.0)
    assert np.isclose(share, 2 / 3) and t == 0.3
    assert bench.removable(score, length, spurious, 0.01, max_length=1.0)[0] == 0.0


def test_a_low_probability_branch_is_spurious_and_pruned():
    bench = _bench()
    grid, line = _grid_with_branch()
    raw = to_pwl(grid)
    recs = bench.path_records(grid, raw, raw, cKDTree(resample_curves([line], 0.01)))
    spurious = [r for r in recs if r["spurious"]]
    assert len(spurious) == 1
    branch = spurious[0]
    assert np.isclose(branch["length"], 6.0)
    assert branch["occ_mean"] < 0.65 and np.isclose(branch["face_mean"], 0.55)
    assert all(r["occ_mean"] > 0.9 for r in recs if not r["spurious"])
    probs = bench.vertex_probs(grid, raw, raw)
    pruned = bench.prune(raw, probs, R, 0.7, 20.0)
    assert pruned.num_edges == raw.num_edges - 6
    # high-probability paths stay; a threshold below every path changes nothing
    assert bench.prune(raw, probs, R, 0.5, 20.0) is raw
    assert bench.prune(raw, probs, R, 0.7, 5.0) is raw  # the branch is 6 l long
