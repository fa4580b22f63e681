"""Batch extraction (#13): several inputs, folders and globs with --out-dir, the model loaded once,
bad files reported and skipped (exit 1), colliding or existing outputs refused before any work,
and the same curves as one run per file - here and on a Dask ``local:2`` cluster."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import nervecore
from nervecore.cli import main
from nervecore.samples import plate_with_hole


def cli(args, capsys):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert rc != 70, f"internal error (a bug): {err}"
    return rc, out, err


@pytest.fixture(scope="module")
def clouds(tmp_path_factory):
    """Three small clouds (.npy, .xyz, .ply) and their curves from one CLI run each."""
    from nervecore.data import write_points

    d = tmp_path_factory.mktemp("clouds")
    files = []
    for i, ext in enumerate(("npy", "xyz", "ply")):
        pts = plate_with_hole(n_points=2000, seed=i, hole_radius=0.2 + 0.05 * i).points.astype(np.float64)
        files.append(write_points(d / f"part{i}.{ext}", pts))
    single = {}
    for f in files:
        assert main(["extract", str(f), "-o", str(d / f"{f.name}.single.json"), "-q"]) == 0
        single[f.name] = json.loads((d / f"{f.name}.single.json").read_text())
        (d / f"{f.name}.single.json").unlink()
    return d, files, single


def _docs(folder: Path):
    return {p.name[: -len(".curves.json")]: json.loads(p.read_text()) for p in folder.glob("*.curves.json")}


def test_batch_gives_the_curves_of_one_run_per_file(clouds, tmp_path, capsys, monkeypatch):
    d, files, single = clouds
    loads = []
    real = nervecore.load_model
    monkeypatch.setattr(nervecore, "load_model", lambda *a, **k: loads.append(a) or real(*a, **k))
    rc, out, err = cli(["extract", *files, "--out-dir", tmp_path / "out"], capsys)
    assert rc == 0, err
    assert len(loads) == 1  # the model is loaded once for the whole batch
    assert out.count("\n") == 3 and all(f"{f}: 2000 points ->" in out for f in files)
    assert _docs(tmp_path / "out") == single


def test_folders_and_globs(clouds, tmp_path, capsys):
    d, files, single = clouds
    rc, _, err = cli(["extract", d, "--out-dir", tmp_path / "a", "-q"], capsys)
    assert rc == 0 and err == "" and _docs(tmp_path / "a") == single  # -q: no progress bar either
    rc, _, err = cli(["extract", str(d / "part*.[np]*"), "--out-dir", tmp_path / "b", "-q"], capsys)
    assert rc == 0 and set(_docs(tmp_path / "b")) == {"part0.npy", "part2.ply"}


def test_one_bad_file_is_reported_and_skipped(clouds, tmp_path, capsys):
    d, files, single = clouds
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex\nend_header\n")
    rc, out, err = cli(["extract", files[0], bad, tmp_path / "missing.xyz", files[1], "--out-dir", tmp_path / "o"],
                       capsys)
    assert rc == 1
    assert f"{bad}: malformed PLY header line" in err and "missing.xyz: no such file" in err
    assert "2 of 4 inputs failed" in err
    assert set(_docs(tmp_path / "o")) == {files[0].name, files[1].name}


def test_batch_usage_errors_come_before_any_work(clouds, tmp_path, capsys, monkeypatch):
    d, files, single = clouds

    def no_work(*a, **k):
        raise AssertionError("work started before the usage checks")

    monkeypatch.setattr(nervecore, "load_model", no_work)
    twin = tmp_path / "other"
    twin.mkdir()
    (twin / files[0].name).write_bytes(files[0].read_bytes())
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / f"{files[1].name}.curves.json").write_text("mine")
    cases = [
        ([files[0], twin / files[0].name, "--out-dir", tmp_path / "x"], "would both write"),
        ([*files, "-o", tmp_path / "x.json"], "with several inputs use --out-dir"),
        ([*files, "--plot", tmp_path / "x.html"], "names one picture"),
        (["--plot", *files, "--out-dir", tmp_path / "x"], "not a picture name"),  # --plot took files[0]
        ([*files, "--out-dir", tmp_path / "taken", "--plot", tmp_path / "y"], "exists; pass --force"),
        ([*files, "--out-dir", tmp_path / "taken"], "exists; pass --force"),
        ([str(tmp_path / "nothing*.ply")], "no point-cloud files found"),
    ]
    for args, fragment in cases:
        rc, _, err = cli(["extract", *args], capsys)
        assert rc == 2 and err.count("\n") == 1 and fragment in err, err
    assert (tmp_path / "taken" / f"{files[1].name}.curves.json").read_text() == "mine"
    assert not (tmp_path / "x").exists()


def test_a_dask_cluster_gives_the_same_curves(clouds, tmp_path, capsys):
    pytest.importorskip("distributed")
    d, files, single = clouds
    rc, out, err = cli(["extract", *files, "--out-dir", tmp_path / "dask", "--scheduler", "local:2", "-q"], capsys)
    assert rc == 0, err
    assert len(out.splitlines()) == 3 and all(f"{f}: 2000 points ->" in out for f in files)
    assert _docs(tmp_path / "dask") == single  # array-identical: the same JSON text, number for number


def test_a_worker_loads_the_model_once(clouds, tmp_path, monkeypatch):
    from nervecore.commands import extract as ex

    d, files, single = clouds
    loads = []
    real = nervecore.load_model
    monkeypatch.setattr(nervecore, "load_model", lambda *a, **k: loads.append(a) or real(*a, **k))
    ex._worker_model.cache_clear()
    opt = ex.Options(fmt="json", spacing=None, samples=True, binary=False, units=None, mesh_points=32768, tta=1,
                     force=False, backend="numpy", weights=None, threads=None, verbosity=-1)
    answers = [ex.run_remote(ex.Job(f, tmp_path / f"{f.name}.curves.json"), opt) for f in files]
    ex._worker_model.cache_clear()
    assert [a[0] for a in answers] == ["ok"] * 3 and len(loads) == 1
    assert _docs(tmp_path) == single
    status, line, _ = ex.run_remote(ex.Job(files[0], tmp_path / f"{files[0].name}.curves.json"), opt)
    assert status == "failed" and "exists; pass --force" in line  # a publish-time clash, reported, not raised


def _pictures(folder: Path):
    return sorted(p.name for p in folder.glob("*.png"))


def test_batch_plot_writes_a_picture_beside_each_output(clouds, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    d, files, single = clouds
    out = tmp_path / "out"
    rc, _, err = cli(["extract", *files, "--out-dir", out, "-q", "--plot"], capsys)
    assert rc == 0, err
    assert _docs(out) == single
    assert _pictures(out) == sorted(f"{f.name}.curves.png" for f in files)
    assert all((out / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in _pictures(out))
    # again: the pictures exist, nothing is replaced without --force
    before = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    rc, _, err = cli(["extract", *files, "--out-dir", out, "--plot"], capsys)
    assert rc == 2 and "exists" in err and {p: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_batch_plot_into_a_folder(clouds, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    d, files, single = clouds
    rc, _, err = cli(["extract", *files[:2], "--out-dir", tmp_path / "c", "--plot", tmp_path / "pics", "-q"], capsys)
    assert rc == 0, err
    assert _pictures(tmp_path / "pics") == sorted(f"{f.name}.curves.png" for f in files[:2])
    assert _pictures(tmp_path / "c") == [] and len(_docs(tmp_path / "c")) == 2


def test_batch_plot_is_all_or_nothing_per_input(clouds, tmp_path, capsys, monkeypatch):
    """A picture that fails takes its input's curves with it; the other inputs keep both."""
    d, files, single = clouds
    def flaky(self, path, **kw):
        if kw.get("title") == files[1].name:
            Path(path).write_bytes(b"half a picture")
            raise ValueError(f"{path}: the picture failed")
        Path(path).write_bytes(b"\x89PNG\r\n\x1a\n stand-in")
        return Path(path)

    monkeypatch.setattr(nervecore.pipeline.Result, "plot", flaky)
    out = tmp_path / "o"
    rc, _, err = cli(["extract", *files, "--out-dir", out, "--plot", "-q"], capsys)
    assert rc == 1 and "the picture failed" in err
    names = sorted(p.name for p in out.iterdir())
    keep = [f for f in files if f != files[1]]
    assert names == sorted([f"{f.name}.curves.json" for f in keep] + [f"{f.name}.curves.png" for f in keep])


def test_single_input_plot_flag_and_folder(clouds, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    d, files, single = clouds
    o = tmp_path / "one.json"
    rc, _, err = cli(["extract", files[0], "-o", o, "-q", "--plot"], capsys)
    assert rc == 0 and (tmp_path / "one.png").is_file(), err
    rc, _, err = cli(["extract", files[0], "-o", tmp_path / "two.json", "--plot", tmp_path / "p", "-q"], capsys)
    assert rc == 0 and (tmp_path / "p" / "two.png").is_file(), err
    rc, _, err = cli(["extract", files[0], "-o", tmp_path / "three.json", "--plot", tmp_path / "x.svg"], capsys)
    assert rc == 2 and "use a .png or .html" in err
