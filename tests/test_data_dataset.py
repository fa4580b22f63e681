"""Dataset builds (plain map, resumable, bad inputs listed), the Dataset reader, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nervecore import NerveGrid, Normalization
from nervecore.cli import main
from nervecore.data import Dataset, Noise, Rotate, Compose, Shape, build, load_sample, plan, save_sample
from nervecore.data.dataset import BuildItem, build_one

from .test_data_readers import _write_abc


def _sample_dir(tmp_path, n=3):
    rng = np.random.default_rng(0)
    d = tmp_path / "samples"
    for i in range(n):
        curves = [np.linspace(rng.uniform(-0.9, 0.9, 3), rng.uniform(-0.9, 0.9, 3), 30) for _ in range(4)]
        save_sample(d / f"s{i}.npz", Shape(points=rng.uniform(-0.95, 0.95, (500, 3)), curves=curves,
                                           kinds=["line"] * 4, transform=Normalization(), name=f"s{i}"))
    return d


def test_plan_synthetic_and_errors(tmp_path):
    items = plan("synthetic", count=3, seed=10)
    assert [i.name for i in items] == ["synth_0000010", "synth_0000011", "synth_0000012"]
    assert [i.seed for i in items] == [10, 11, 12]
    with pytest.raises(ValueError, match="unknown source"):
        plan("mesh", count=1)
    with pytest.raises(ValueError, match="needs a count"):
        plan("synthetic")
    with pytest.raises(ValueError, match="needs an input directory"):
        plan("step")
    with pytest.raises(FileNotFoundError):
        plan("abc", input_dir=tmp_path / "none")


def test_plan_pairs_abc_files_across_folders(tmp_path):
    (tmp_path / "obj" / "00000001").mkdir(parents=True)
    (tmp_path / "feat" / "00000001").mkdir(parents=True)
    (tmp_path / "obj" / "00000001" / "00000001_x_trimesh_000.obj").write_text("")
    (tmp_path / "feat" / "00000001" / "00000001_x_features_000.yml").write_text("")
    (tmp_path / "obj" / "00000001" / "00000002_y_trimesh_000.obj").write_text("")
    items = plan("abc", input_dir=tmp_path)
    assert [it.inputs[1].endswith("00000001_x_features_000.yml") for it in items] == [True, False]
    assert items[1].inputs[1] == ""


def test_build_one_lists_bad_input(tmp_path):
    rec = build_one(BuildItem("x", "step", inputs=(str(tmp_path / "none.step"),)), tmp_path)
    assert rec["status"] == "failed" and "FileNotFoundError" in rec["error"]


def test_abc_build_resumable_with_bad_inputs(tmp_path):
    pytest.importorskip("yaml")
    src = tmp_path / "abc"
    src.mkdir()
    _write_abc(src)
    (src / "00000002_bad_trimesh_000.obj").write_text("v 0 0 0\nf 1 2 3\n")  # no features file
    (src / "00000003_bad_trimesh_000.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (src / "00000003_bad_features_000.yml").write_text("curves: [\n")
    out = tmp_path / "out"
    seen = []

    def mapper(fn, items):  # any map works: the build is a plain map over shapes
        for it in items:
            seen.append(it.name)
            yield fn(it)

    report = build("abc", out, input_dir=src, n_points=1000, progress=False, mapper=mapper)
    assert [r["name"] for r in report.built] == ["00000001_abc_000"]
    assert sorted(r["name"] for r in report.failed) == ["00000002_bad_000", "00000003_bad_000"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["num_samples"] == 1 and len(manifest["failed"]) == 2
    assert "no matching" in manifest["failed"][0]["error"]
    assert manifest["samples"][0]["kinds"] == {"circle": 1, "line": 1}
    # resume: the good one is skipped, the bad ones are tried (and listed) again
    seen.clear()
    again = build("abc", out, input_dir=src, n_points=1000, progress=False, mapper=mapper)
    assert again.skipped == ["00000001_abc_000"] and seen == ["00000002_bad_000", "00000003_bad_000"]
    assert json.loads((out / "manifest.json").read_text())["samples"] == manifest["samples"]


def test_dataset_encodes_grids_and_augments_deterministically(tmp_path):
    d = _sample_dir(tmp_path)
    ds = Dataset(d, resolution=16)
    assert len(ds) == 3
    sample = ds[0]
    assert isinstance(sample.grid, NerveGrid) and sample.grid.resolution == 16 and sample.grid.num_occupied > 0
    assert sample.points.shape == (500, 3) and len(sample.curves) == 4
    assert [s.name for s in ds] == ["s0", "s1", "s2"]
    assert ds[-1].name == "s2"
    with pytest.raises(IndexError):
        ds[3]
    aug = Dataset(d, resolution=None, augment=Compose([Rotate(), Noise(0.25, 16)]), seed=1)
    a, b = aug[1], aug[1]
    assert a.grid is None
    np.testing.assert_array_equal(a.points, b.points)
    aug.set_epoch(1)
    assert not np.array_equal(aug[1].points, a.points)
    assert len(Dataset([d / "s0.npz", d / "s2.npz"], resolution=None)) == 2
    with pytest.raises(FileNotFoundError):
        Dataset(tmp_path / "none")


def test_dataset_reads_dev_set(abc_dev_dir):
    with pytest.raises(ValueError, match=r"\.npz: curve \d+: leaves the grid"):
        [s for s in Dataset(abc_dev_dir, resolution=32)]  # some dev curves reach 1.00004
    ds = Dataset(abc_dev_dir, resolution=32, normalize=0.95)
    for i in range(3):
        sample = ds[i]
        assert sample.points.shape == (32768, 3) and sample.grid.num_occupied > 0
        allp = np.concatenate([sample.points] + sample.curves)
        assert np.isclose(np.abs(allp).max(), 0.95)


def test_synthetic_build_two_workers_resume_and_cli(tmp_path):
    pytest.importorskip("OCP")
    out = tmp_path / "synth"
    report = build("synthetic", out, count=2, seed=3, workers=2, n_points=512, progress=False)
    assert sorted(r["name"] for r in report.built) == ["synth_0000003", "synth_0000004"]
    files = sorted(p.name for p in out.glob("*.npz"))
    assert files == ["synth_0000003.npz", "synth_0000004.npz"]
    ds = Dataset(out, resolution=32)
    assert [s.name for s in ds] == ["synth_0000003", "synth_0000004"] and ds[0].points.shape == (512, 3)
    before = (out / "synth_0000003.npz").stat().st_mtime_ns
    assert main(["dataset", "build", "--source", "synthetic", "--count", "3", "--seed", "3", "--out", str(out),
                 "--points", "512", "--quiet"]) == 0
    assert (out / "synth_0000003.npz").stat().st_mtime_ns == before  # resumed, not rebuilt
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["name"] for s in manifest["samples"]] == ["synth_0000003", "synth_0000004", "synth_0000005"]
    assert main(["dataset", "info", str(out)]) == 0


@pytest.mark.parametrize("argv", [
    ["dataset", "build", "--source", "synthetic", "--out", "x"],
    ["dataset", "build", "--source", "abc", "--out", "x"],
    ["dataset", "build", "--source", "mesh", "--out", "x"],
    ["dataset", "build", "--source", "step", "a", "b", "--out", "x"],
    ["dataset", "build", "--source", "synthetic", "d", "--count", "1", "--out", "x"],
    ["dataset", "info", "no/such/dir"],
])
def test_cli_usage_errors(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_step_build_lists_bad_files(tmp_path):
    pytest.importorskip("OCP")
    from nervecore.data import synthetic as syn

    from .test_data_brep import _write_step

    src = tmp_path / "step"
    (src / "sub").mkdir(parents=True)
    _write_step(syn._cut(syn._box(0, 0, 0, 40, 20, 4), syn._cylinder((20, 10, -1), 5, 6)), src / "sub" / "plate.STEP")
    (src / "broken.stp").write_text("ISO-10303-21;\nnonsense\n")
    report = build("step", tmp_path / "out", input_dir=src, n_points=512, progress=False)
    assert [r["name"] for r in report.built] == ["sub__plate"]
    assert [r["name"] for r in report.failed] == ["broken"] and "broken.stp" in report.failed[0]["error"]
    assert report.built[0]["kinds"] == {"circle": 2, "line": 12}
    # the hard negatives reach the manifest and the sample file
    assert report.built[0]["rejected_edges"] == {"seam": 1, "tangent": 0, "degenerate": 0, "other": 0}
    assert report.built[0]["faces"]["cylinder"] == 1 and report.built[0]["faces"]["plane"] == 6
    meta = load_sample(tmp_path / "out" / "sub__plate.npz").meta
    assert meta["rejected_edges"] == report.built[0]["rejected_edges"] and meta["faces"] == report.built[0]["faces"]


def test_cli_abc_build_and_plain_progress(tmp_path, monkeypatch, capsys):
    pytest.importorskip("yaml")
    import sys

    monkeypatch.setitem(sys.modules, "tqdm", None)  # the plain fallback when tqdm is missing
    src = tmp_path / "abc"
    src.mkdir()
    _write_abc(src)
    out = tmp_path / "out"
    assert main(["dataset", "build", "--source", "abc", str(src), "--out", str(out), "--points", "256"]) == 0
    io = capsys.readouterr()
    assert "built 1, already there 0, failed 0" in io.out
    assert "dataset abc: 1/1" in io.err
    assert Dataset(out, resolution=8)[0].points.shape == (256, 3)


def test_sharp_angle_default_is_one_value():
    import inspect

    from nervecore.cli import build_parser
    from nervecore.data import BRepOptions, dataset
    from nervecore.data.brep import DEFAULT_SHARP_ANGLE

    assert BRepOptions().sharp_angle == DEFAULT_SHARP_ANGLE
    for fn in (dataset.build_one, dataset.build):
        assert inspect.signature(fn).parameters["sharp_angle"].default == DEFAULT_SHARP_ANGLE
    args = build_parser().parse_args(["dataset", "build", "--source", "synthetic", "--count", "1", "--out", "x"])
    assert args.sharp_angle == DEFAULT_SHARP_ANGLE
