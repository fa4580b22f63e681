"""Standard parts from bd_warehouse: valid ground truth, deterministic per seed, the dataset source."""

from __future__ import annotations

import json
import sys
from collections import Counter

import numpy as np
import pytest

from nervecore.cli import main
from nervecore.data import CURVE_KINDS, Dataset, plan

SEEDS = [2, 3, 4, 5]  # a nut, a flanged hex screw, an eccentric bushing, a snap ring: quick to build


@pytest.fixture(scope="module")
def wh():
    pytest.importorskip("OCP")
    pytest.importorskip("bd_warehouse")
    from nervecore.data import warehouse

    return warehouse


@pytest.fixture(scope="module")
def shapes(wh):
    return {s: wh.warehouse_shape(s, n_points=2048) for s in SEEDS}


def test_invariants(shapes, wh):
    for seed, shape in shapes.items():
        assert shape.points.shape == (2048, 3) and shape.points.dtype == np.float32
        assert shape.num_curves >= 3, seed
        assert set(shape.kinds) <= set(CURVE_KINDS)
        allp = np.concatenate([shape.points, shape.curve_points()])
        assert np.abs(allp).max() <= 0.95 + 1e-9
        assert np.isclose(np.abs(allp).max(), 0.95, atol=1e-3), seed
        for c in shape.curves:
            assert np.linalg.norm(np.diff(c, axis=0), axis=1).max() <= 0.005 + 1e-12
        meta = shape.meta
        assert meta["source"] == "warehouse" and meta["seed"] == seed
        assert meta["family"].startswith("warehouse-") and meta["family"][len("warehouse-"):] in wh.CATEGORIES
        assert isinstance(meta["part"], str) and meta["part"]
        assert shape.name == f"warehouse_{seed:07d}"
        json.dumps(meta)  # stored with the sample


def test_deterministic_per_seed(shapes, wh):
    again = wh.warehouse_shape(3, n_points=2048)
    first = shapes[3]
    assert again.meta["part"] == first.meta["part"]
    np.testing.assert_array_equal(again.points, first.points)
    assert again.kinds == first.kinds
    assert all(np.array_equal(a, b) for a, b in zip(again.curves, first.curves))
    assert shapes[2].meta["part"] != shapes[3].meta["part"]


def test_category_forced_and_labels_of_a_washer(wh):
    shape = wh.warehouse_shape(0, n_points=512, category="washer")
    assert shape.meta["family"] == "warehouse-washer"
    with pytest.raises(ValueError, match="unknown category"):
        wh.warehouse_shape(0, category="rivet")
    # The fallback part, a flat washer: its four rims are the only sharp edges.
    from nervecore.data.brep import shape_from_brep

    solid, desc = wh._fallback()
    assert Counter(shape_from_brep(solid, options=wh.BRepOptions(n_points=256)).kinds) == {"circle": 4}, desc


def test_weights_balanced():
    from nervecore.data.warehouse import CATEGORIES

    assert abs(sum(CATEGORIES.values()) - 1.0) < 1e-9 and max(CATEGORIES.values()) <= 0.35


def test_missing_library_says_how_to_install(monkeypatch):
    from nervecore.data.warehouse import require_warehouse

    monkeypatch.setitem(sys.modules, "bd_warehouse", None)  # import bd_warehouse -> ImportError
    with pytest.raises(ImportError, match=r"nervecore\[parts\]"):
        require_warehouse()


def test_plan_and_usage(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert [it.name for it in plan("warehouse", count=2, seed=5)] == ["warehouse_0000005", "warehouse_0000006"]
    with pytest.raises(ValueError, match="count"):
        plan("warehouse")
    assert main(["dataset", "build", "--source", "warehouse", "--out", "x"]) == 2
    assert main(["dataset", "build", "--source", "warehouse", "d", "--count", "1", "--out", "x"]) == 2
    assert not (tmp_path / "x").exists()


def test_cli_build(tmp_path, wh):
    out = tmp_path / "wh"
    assert main(["dataset", "build", "--source", "warehouse", "--count", "2", "--seed", "2", "--out", str(out),
                 "--points", "512", "--quiet"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["failed"] == []
    assert [s["name"] for s in manifest["samples"]] == ["warehouse_0000002", "warehouse_0000003"]
    assert all(s["family"].startswith("warehouse-") and s["part"] for s in manifest["samples"])
    ds = Dataset(out, resolution=32)
    assert len(ds) == 2 and ds[0].points.shape == (512, 3) and ds[0].grid.num_occupied > 0
