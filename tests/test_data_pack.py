"""Packed shards (``nervecore dataset pack``): the round trip, float16 precision, the size limit,
no overwriting, and Dataset / train / eval / info reading a shard where they read a folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nervecore.cli import main
from nervecore.data import Dataset, Shape, load_sample, save_sample
from nervecore.data.shape import normalize_together
from nervecore.data.shard import Shard, _draw, is_shard, pack, select, write_shard
from nervecore.network import ModelConfig, default_weights_path, load_model, prepare_inputs, prepare_targets

from .shapes import box_shape


def _box(n, seed, size):
    """Surface samples of a box and its 12 edges (64 points each), normalised into [-0.95, 0.95]
    as a build writes them (meta with a family, like synthetic parts)."""
    box = box_shape(n, seed, size, samples=64)
    p, edges = box.points, box.curves
    t = normalize_together(p, edges, extent=0.95)
    return Shape(points=t.to_grid(p), curves=[t.to_grid(e).astype(np.float32) for e in edges],
                 kinds=["line"] * len(edges), transform=t, name=f"box{seed}",
                 meta={"family": "box" if seed % 2 else "slab", "seed": seed})


@pytest.fixture
def folder(tmp_path):
    """Four shapes as sample files; box3 has fewer points than the 1500 packed below."""
    d = tmp_path / "data"
    for s, n in enumerate((3000, 2500, 2000, 900)):
        save_sample(d / f"box{s}.npz", _box(n, s, (1.0 + 0.3 * s, 1.0, 0.6)))
    return d


def _pack(folder, out, *extra):
    return main(["dataset", "pack", str(folder), "--out", str(out), "--points", "1500", "--quiet", *extra])


def test_pack_round_trip(folder, tmp_path, capsys):
    shard = tmp_path / "shard.npz"
    assert _pack(folder, shard) == 0
    assert capsys.readouterr().out.startswith(f"{shard}: 4 shapes")
    assert is_shard(shard) and not is_shard(folder / "box0.npz")
    with np.load(shard) as z:
        assert z["points"].dtype == np.float16 and z["curve_points"].dtype == np.float32
        assert json.loads(str(z["shard"]))["points"] == 1500
    packed, stored = Dataset(shard, resolution=32), Dataset(folder, resolution=32)
    assert len(packed) == 4 and packed.shard is not None
    for i in range(4):
        a, b = packed[i], stored[i]
        assert a.name == b.name and a.kinds == b.kinds
        assert a.points.dtype == np.float32
        assert len(a.curves) == len(b.curves) and all(np.array_equal(x, y) for x, y in zip(a.curves, b.curves))
        # the same ground truth: curves are kept float32, as in the sample files
        assert all(np.array_equal(getattr(a.grid, f), getattr(b.grid, f)) for f in ("occupancy", "orientation", "points"))
        assert np.allclose(a.transform.center, b.transform.center) and a.transform.scale == b.transform.scale
        rows = _draw(len(b.points), 1500, 0, i)
        want = b.points if rows is None else b.points[rows]
        assert len(a.points) == min(1500, len(b.points))  # box3 (900 points) keeps all
        assert np.array_equal(a.points, want.astype(np.float16).astype(np.float32))
        assert np.abs(a.points - want).max() <= 2.45e-4  # float16 in [-1, 1]: half of 2^-11
    assert Shard(shard).meta[1] == {"family": "box", "seed": 1}
    assert list(Shard(shard).point_counts) == [1500, 1500, 1500, 900]
    with pytest.raises(ValueError, match="packed shard"):
        load_sample(shard)  # a shard is not one sample


def test_float16_points_change_the_network_inputs_negligibly(folder):
    """The rounded cloud against the float32 cloud (the same drawn rows): the same normalisation
    to 1e-3, nearly every point in the same cube, features (in cube edges) a thousandth apart in
    the median, the training targets' grid the same, and the packaged network's occupancy far
    closer than between two draws of as many points from the same shape."""
    if not default_weights_path(32).is_file():
        pytest.skip("no packaged weights")
    shape = load_sample(folder / "box0.npz")
    pts = shape.points[_draw(len(shape.points), 1500, 0, 0)]
    rounded = pts.astype(np.float16).astype(np.float32)
    cfg = ModelConfig(resolution=32, width=8, input_voxel=0.0)
    full, half = prepare_inputs(pts, cfg), prepare_inputs(rounded, cfg)
    assert abs(half.transform.scale / full.transform.scale - 1) < 1e-3
    assert np.abs(half.transform.center - full.transform.center).max() < 1e-3
    assert np.mean(half.cube == full.cube) > 0.99
    assert np.median(np.abs(half.features - full.features)) < 0.005
    t_full = prepare_targets(shape.curves, full.transform, 32).grid
    t_half = prepare_targets(shape.curves, half.transform, 32).grid
    assert np.mean(t_full.occupancy != t_half.occupancy) < 1e-3
    model = load_model("numpy")  # the packaged weights, no framework
    occ = lambda p: model.predict_inputs(prepare_inputs(p, model.config)).occupancy_prob  # noqa: E731
    a, b = occ(pts), occ(rounded)
    c = occ(shape.points[_draw(len(shape.points), 1500, 1, 0)])  # another draw of 1500 points
    assert np.abs(a - b).mean() < 0.1 * np.abs(a - c).mean()
    assert 5 * np.count_nonzero((a >= 0.5) != (b >= 0.5)) <= np.count_nonzero((a >= 0.5) != (c >= 0.5))


def test_pack_count_seed_and_size_limit(folder, tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert _pack(folder, a, "--count", "2", "--seed", "3") == 0
    assert Shard(a).names == [f"box{i}" for i in select(4, 2, 3)]
    arrays = pack(folder, n_points=1500, count=2, seed=3)
    assert arrays["names"].tolist() == Shard(a).names
    assert np.array_equal(arrays["points"], np.load(a)["points"])  # seeded: the same draw again
    capsys.readouterr()
    assert _pack(folder, b, "--max-mb", "0.01") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "over --max-mb 0.01" in err and "--count" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "data"]  # nothing written, no temp left


def test_pack_never_overwrites_without_force(folder, tmp_path, capsys):
    out = tmp_path / "s.npz"
    assert _pack(folder, out, "--count", "1") == 0
    before = out.read_bytes()
    assert _pack(folder, out) == 2 and "--force" in capsys.readouterr().err
    assert out.read_bytes() == before
    with pytest.raises(FileExistsError):  # checked again when the file is put in place
        write_shard(out, pack(folder, n_points=100, count=1))
    assert _pack(folder, out, "--force") == 0 and len(Shard(out)) == 4


def test_pack_refuses_points_outside_the_grid(folder, tmp_path, capsys):
    s = _box(500, 7, (1, 1, 1))
    save_sample(folder / "big.npz", s.replace(points=s.points * 1.2))
    assert _pack(folder, tmp_path / "s.npz") == 2
    err = capsys.readouterr().err
    assert "big.npz" in err and "[-1, 1]^3" in err and not (tmp_path / "s.npz").exists()


def test_info_eval_and_train_read_a_shard(folder, tmp_path, capsys):
    pytest.importorskip("torch")
    shard = tmp_path / "shard.npz"
    assert _pack(folder, shard, "--count", "3") == 0
    capsys.readouterr()
    assert main(["dataset", "info", str(shard)]) == 0
    out = capsys.readouterr().out
    assert "shard of 3 shapes (of 4)" in out and "line 100.0%" in out
    assert main(["eval", str(shard), "--gt", "--resolution", "16", "--worst", "0", "--by", "family", "-q"]) == 0
    assert "by family" in capsys.readouterr().out
    run = tmp_path / "run"
    assert main(["train", "--data", str(shard), "--out", str(run), "--epochs", "1", "--val", "none",
                 "--resolution", "16", "--width", "8", "--quiet"]) == 0
    (row,) = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert row["epoch"] == 1 and row["steps"] == 3 and np.isfinite(row["loss"])
    assert json.loads((run / "config.json").read_text())["shapes"] == 3


def test_write_shard_leaves_no_temporary_file(tmp_path, monkeypatch):
    """write_shard publishes through nervecore.atomic: a failure mid-write leaves nothing, and a
    killed (kill -9) run's temporary file is removed by the next write into that folder."""
    import os

    import nervecore.data.shard as shard_module
    from nervecore.atomic import TEMP_PREFIX, temp_path

    def half(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(shard_module.np, "savez_compressed", half)
    with pytest.raises(OSError, match="No space left"):
        write_shard(tmp_path / "s.npz", {"a": np.zeros(3)})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    with pytest.raises(ValueError, match="over --max-mb"):
        write_shard(tmp_path / "s.npz", {"a": np.random.default_rng(0).normal(size=50_000)}, max_mb=0.01)
    assert list(tmp_path.iterdir()) == []
    # what a kill -9 leaves: a temporary name whose process is gone (pid 2**22 + 1 is beyond pid_max)
    live = temp_path(tmp_path / "s.npz").name
    dead = live.replace(f"-{os.getpid()}-", f"-{2**22 + 1}-")
    assert dead.startswith(TEMP_PREFIX) and dead != live
    (tmp_path / dead).write_bytes(b"half a shard")
    write_shard(tmp_path / "s.npz", {"a": np.zeros(3)})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]
    assert np.load(tmp_path / "s.npz")["a"].shape == (3,)
