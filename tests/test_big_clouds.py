"""Big clouds: inputs built block by block (the same arrays as built whole), kNN in tree order
(the same neighbours), memory per point bounded, and a big cloud's curves match its subsample's
under the input policy."""

from __future__ import annotations

import dataclasses
from collections import Counter
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import nervecore.network.inputs as model_module
from nervecore.grid import cube_index
from nervecore.metrics import surface_mask
from nervecore.network import ModelConfig, default_weights_path, prepare_inputs

from .shapes import box_shape


def _whole(g: np.ndarray, config: ModelConfig):
    """The inputs as built before blocking: one kNN query in input order, whole-array features."""
    r, k = config.resolution, config.k
    k_eff = min(k, len(g))
    _, nn = cKDTree(g).query(g, k=k_eff)
    nn = np.asarray(nn, dtype=np.int64).reshape(len(g), k_eff)
    if k_eff < k:
        nn = np.concatenate([nn, np.repeat(nn[:, :1], k - k_eff, axis=1)], axis=1)
    g32 = g.astype(np.float32)
    nb = g32[nn]
    idx = cube_index(g, r)
    feats = (nb - g32[:, None, :]) * np.float32(r)
    if config.input_features == "both":
        centres = ((idx + 0.5) * (2.0 / r) - 1.0).astype(np.float32)
        feats = np.concatenate([feats, (nb - centres[:, None, :]) * np.float32(r)], axis=2)
    return nn, feats, (idx[:, 0] * r + idx[:, 1]) * r + idx[:, 2], surface_mask(g, r)


@pytest.mark.parametrize("features", ["both", "point"])
@pytest.mark.parametrize("n", [3, 700, 5000])
def test_blocked_inputs_equal_whole_ones(n, features, monkeypatch):
    monkeypatch.setattr(model_module, "_BLOCK", 512)  # many blocks and a ragged last one
    rng = np.random.default_rng(n)
    pts = box_shape(max(n, 10), seed=1).points[:n]
    pts = np.concatenate([pts, pts[: n // 5]])[rng.permutation(n + n // 5)]  # shuffled, exact duplicates
    config = ModelConfig(resolution=16, input_voxel=0.0, input_features=features)
    x, nn = model_module._prepare(pts, config)
    nn_w, feats_w, cube_w, mask_w = _whole(x.points, config)
    # the same neighbours (among exact duplicates, either copy may come first)
    assert np.array_equal(x.points[nn], x.points[nn_w])
    assert x.features.dtype == np.float32 and np.array_equal(x.features, feats_w)
    assert np.array_equal(x.cube, cube_w) and np.array_equal(x.mask_o, mask_w)


def test_prediction_memory_per_point_is_bounded():
    """262144 points (every one seen: the packaged weights predate the input policy) cost well
    under 1 KB per point above the model's own memory (the whole activations would be ~4 KB)."""
    if not default_weights_path(32).is_file():
        pytest.skip("no packaged weights")
    pytest.importorskip("torch")
    code = textwrap.dedent(
        """
        import resource, numpy as np, nervecore
        from tests.shapes import box_shape
        pts = box_shape(262144, seed=2).points
        m = nervecore.load_model("torch")
        m.predict(pts[:4096])
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        m.predict(pts)
        print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024 / len(pts))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                         cwd=str(Path(__file__).resolve().parents[1]))
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.split()[-1]) < 1024


def test_big_cloud_curves_match_its_subsample_under_the_input_policy():
    """At a quarter of the issue's scale (262144 points against a 131072-point subsample): with the
    input policy both thin to about one point per l/4 voxel, and both are big enough for
    ``tta="auto"`` to average 4 symmetric copies. The two grids still differ in a few cubes near
    the occupancy threshold (98-99 % agree), but the curves are the same: the GT's 12 lines and 2
    circles, CD between the two sets 2e-6 to 3e-6 on seeds 1-5. With one copy the same cubes
    decided a junction or a circle (14 against 15 curves, CD up to 1.6e-3, with every packaged
    file since the input policy; benchmarks/big_cloud_match.py)."""
    if not default_weights_path(32).is_file():
        pytest.skip("no packaged weights")
    pytest.importorskip("torch")
    import nervecore
    from nervecore.evaluation import curve_points
    from nervecore.metrics import curve_distances

    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "model_speed.py"
    spec = importlib.util.spec_from_file_location("model_speed_bench", path)
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench  # (its dataclass looks itself up there)
    spec.loader.exec_module(bench)
    synthetic_part = bench.synthetic_part

    model = nervecore.load_model("torch")
    model.config = dataclasses.replace(model.config, input_voxel=0.25)
    pts = synthetic_part(262144, seed=3).points
    sub = pts[np.sort(np.random.default_rng(0).choice(len(pts), 131072, replace=False))]
    big, small = nervecore.extract(pts, model=model), nervecore.extract(sub, model=model)
    # The same grid but for a few cubes and faces
    a, b = big.grid, small.grid
    assert (a.occupancy & b.occupancy).sum() >= 0.95 * (a.occupancy | b.occupancy).sum()
    assert (a.orientation & b.orientation).sum() >= 0.95 * (a.orientation | b.orientation).sum()
    # the same curves: the same count and kinds (here the GT's), CD between them < 1e-4
    kinds = [Counter(c.kind for c in r.curves) for r in (big, small)]
    assert kinds[0] == kinds[1] == Counter(line=12, circle=2)
    cd, _ = curve_distances(curve_points(big.curves), curve_points(small.curves))
    assert cd < 1e-4
    assert len(prepare_inputs(pts, model.config).points) < 1.2 * len(prepare_inputs(sub, model.config).points)


def test_auto_tta_averages_big_clouds_only(monkeypatch):
    """``tta="auto"`` (the default of predict, extract and the CLI) is one pass below
    AUTO_TTA_POINTS points and AUTO_TTA copies from there up; an explicit K always wins."""
    from nervecore.network import AUTO_TTA, AUTO_TTA_POINTS, create_model, resolve_tta

    assert resolve_tta("auto", AUTO_TTA_POINTS - 1) == 1 and resolve_tta("auto", AUTO_TTA_POINTS) == AUTO_TTA == 4
    assert resolve_tta(2, 10) == 2 and resolve_tta(1, 10**7) == 1
    for bad in ("sometimes", 0, 49, True):
        with pytest.raises(ValueError, match="tta must be"):
            resolve_tta(bad, 10)
    model = create_model("numpy", resolution=8, width=4)
    seen = []
    real = type(model)._forward_tta
    monkeypatch.setattr(type(model), "_forward_tta", lambda self, i, nn, k, **kw: seen.append(k) or real(self, i, nn, k, **kw))
    monkeypatch.setattr("nervecore.network.base.AUTO_TTA_POINTS", 3000)  # small clouds stand in for big ones
    pts = box_shape(4000, seed=1).points
    model.predict(pts[:2999])
    model.predict(pts[:3000])
    model.predict(pts[:3000], tta=1)
    assert seen == [4]
    a, b = model.predict(pts), model.predict(pts, tta=4)
    assert np.array_equal(a.occupancy, b.occupancy) and np.array_equal(a.points, b.points)
