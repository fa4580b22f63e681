"""Training-time scan variation: point counts in range, noise bounded, reproducible per seed."""

from __future__ import annotations

import numpy as np
import pytest

from nervecore.data import ScanVariation, Shape, augment
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def shape():
    part = plate_with_hole(n_points=8192)
    return Shape(points=part.points, curves=part.curves, kinds=part.kinds)


def test_point_counts_and_noise_are_bounded(shape):
    step = ScanVariation(min_points=1000, max_points=8192, max_noise=0.5, noise_probability=1.0, resolution=32)
    counts = []
    for seed in range(20):
        out = augment(shape, step, seed)
        counts.append(out.num_points)
        # every kept point is a noisy copy of an input point: within a few sigma (0.5 l)
        from scipy.spatial import cKDTree

        d, _ = cKDTree(shape.points).query(out.points)
        assert d.max() < 6 * 0.5 * (2 / 32)
        assert out.curves is shape.curves or all(np.array_equal(a, b) for a, b in zip(out.curves, shape.curves))
    assert min(counts) >= 1000 and max(counts) <= 8192 and len(set(counts)) > 10


def test_reproducible_per_seed(shape):
    step = ScanVariation()
    a, b = augment(shape, step, [3, 1, 4]), augment(shape, step, [3, 1, 4])
    assert np.array_equal(a.points, b.points)
    assert not np.array_equal(a.points, augment(shape, step, [3, 1, 5]).points)


def test_bad_options():
    with pytest.raises(ValueError, match="min_points"):
        ScanVariation(min_points=5000, max_points=100)
    with pytest.raises(ValueError, match="max_noise"):
        ScanVariation(max_noise=-1)


def test_train_command_with_scan_variation_resumes_with_it(tmp_path):
    pytest.importorskip("torch")
    import json

    from nervecore.cli import main

    data = tmp_path / "data"
    data.mkdir()
    part = plate_with_hole(n_points=3000)
    norm_pts = part.points / np.abs(part.points).max() * 0.9
    scale = 0.9 / np.abs(part.points).max()
    np.savez(data / "a.npz", points=norm_pts, curves=np.stack([c[np.linspace(0, len(c) - 1, 64).astype(int)] * scale
                                                               for c in part.curves]),
             curve_type=np.full(len(part.curves), 2, np.int8))
    run = tmp_path / "run"
    common = ["train", "--data", str(data), "--out", str(run), "--resolution", "16", "--width", "8",
              "--val", "none", "--quiet"]
    assert main(common + ["--epochs", "1", "--augment", "scan"]) == 0
    assert json.loads((run / "config.json").read_text())["augment"] == "scan"
    assert main(common + ["--epochs", "2", "--resume"]) == 0  # keeps the run's augmentation
    assert len((run / "log.jsonl").read_text().splitlines()) == 2
    other = ["train", "--data", str(data), "--out", str(tmp_path / "r2"), "--val", "none", "--quiet"]
    assert main(other + ["--augment", "scan", "--cache"]) == 2  # new points every epoch: no cache
