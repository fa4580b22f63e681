"""`nervecore eval --json FILE --plot DIR` follows the CLI contract: output problems are one line
(exit 2) before any work, nothing is replaced without --force (checked again at publish time),
and the run's files - the JSON, every picture, the index - appear together or not at all."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import nervecore
import nervecore.evaluation
from nervecore.data import Shape, save_sample
from nervecore.samples import plate_with_hole
from tests.test_hostile import cli, debris, one_line_error

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("shapes")
    for name, seed in (("p1", 3), ("p2", 4)):
        part = plate_with_hole(n_points=3000, seed=seed)
        save_sample(d / f"{name}.npz", Shape(points=part.points, curves=part.curves, kinds=part.kinds, name=name))
    return d


def _report(folder, tmp_path, *extra):
    return ["eval", folder, "--gt", "--worst", "0", "-q", *extra]


def _unwritable() -> Path:
    ro = Path("/sys/nervecore-test")
    try:
        os.close(os.open(ro, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except OSError:
        return ro
    ro.unlink()
    pytest.skip("/sys is writable here: no unwritable folder to try")


def _cases(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    (tmp_path / "adir.json").mkdir()
    (tmp_path / "taken.json").write_text("mine")
    old = tmp_path / "old"
    old.mkdir()
    (old / "index.html").write_text("mine")
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "p2.png").write_text("mine")
    ro = _unwritable()
    return [  # (extra args, fragments of the one-line error)
        (["--json", tmp_path / "adir.json"], ["adir.json is a directory"]),
        (["--json", tmp_path / "adir.json", "--force"], ["adir.json is a directory"]),
        (["--json", afile / "s.json"], ["cannot write", "afile is not a folder"]),
        (["--json", tmp_path / "taken.json"], ["taken.json exists; pass --force"]),
        (["--json", ro / "s.json"], ["cannot write", "s.json"]),
        (["--plot", afile], ["--plot", "afile: not a folder"]),
        (["--plot", old], ["already holds a report", "--force"]),
        (["--plot", stray], ["p2.png exists; pass --force"]),
        (["--plot", ro / "report"], ["cannot write", "index.html"]),
        (["--plot", tmp_path / "r", "--json", tmp_path / "r" / "index.html"], ["index page"]),
        (["--plot", tmp_path / "r", "--json", tmp_path / "r" / "p1.html"], ["--json", "pictures"]),
        (["--plot", tmp_path / "r", "--json", tmp_path / "taken.json"], ["taken.json exists"]),
    ]


def test_output_problems_are_one_line_before_any_work(folder, tmp_path, capsys, monkeypatch):
    def no_work(*a, **k):
        raise AssertionError("the evaluation ran before the outputs were checked")

    monkeypatch.setattr(nervecore.evaluation, "evaluate", no_work)
    monkeypatch.setattr(nervecore, "load_model", no_work)
    for extra, fragments in _cases(tmp_path):
        rc, out, err = cli(_report(folder, tmp_path, *extra), capsys)
        one_line_error(rc, err, *fragments)
        assert out == ""
    assert (tmp_path / "taken.json").read_text() == "mine" and (tmp_path / "old" / "index.html").read_text() == "mine"
    assert (tmp_path / "stray" / "p2.png").read_text() == "mine" and not (tmp_path / "r").exists()
    assert not debris(tmp_path)


def test_the_network_is_not_loaded_before_the_checks(folder, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(nervecore, "load_model", lambda *a, **k: pytest.fail("weights loaded first"))
    (tmp_path / "s.json").write_text("mine")
    rc, _, err = cli(["eval", folder, "--json", tmp_path / "s.json"], capsys)
    one_line_error(rc, err, "s.json exists")


def test_nothing_is_replaced_without_force(folder, tmp_path, capsys):
    rep, js = tmp_path / "rep", tmp_path / "s.json"
    rc, _, err = cli(_report(folder, tmp_path, "--plot", rep, "--json", js), capsys)
    assert rc == 0, err
    files = sorted(p.name for p in rep.iterdir())
    assert files == ["index.html", "p1.html", "p1.png", "p2.html", "p2.png"]
    assert json.loads(js.read_text())["summary"]
    before = {p: p.read_bytes() for p in [js, *rep.iterdir()]}
    rc, _, err = cli(_report(folder, tmp_path, "--json", js), capsys)
    one_line_error(rc, err, "s.json exists; pass --force")
    rc, _, err = cli(_report(folder, tmp_path, "--plot", rep), capsys)
    one_line_error(rc, err, "already holds a report")
    assert {p: p.read_bytes() for p in [js, *rep.iterdir()]} == before
    js.write_text("old")
    rc, _, err = cli(_report(folder, tmp_path, "--plot", rep, "--json", js, "--force"), capsys)
    assert rc == 0, err
    assert json.loads(js.read_text())["summary"] and not debris(tmp_path)


def test_a_failure_at_the_end_publishes_nothing(folder, tmp_path, capsys, monkeypatch):
    from nervecore.eval_report import EvalPlots

    def broken(self, *a, **k):
        raise ValueError("index.html: the index failed")

    monkeypatch.setattr(EvalPlots, "write_index", broken)
    rep, js = tmp_path / "new" / "rep", tmp_path / "s.json"
    rc, _, err = cli(_report(folder, tmp_path, "--plot", rep, "--json", js), capsys)
    one_line_error(rc, err, "the index failed")
    assert list(tmp_path.iterdir()) == []  # no JSON, no pictures, not even the folders made for them


def test_a_concurrent_writer_is_not_clobbered(folder, tmp_path, capsys, monkeypatch):
    """The JSON appears while the evaluation runs: the publish fails, no picture is published."""
    real = nervecore.evaluation.evaluate
    rep, js = tmp_path / "rep", tmp_path / "s.json"

    def racing(*a, **k):
        out = real(*a, **k)
        js.write_text("theirs")
        return out

    monkeypatch.setattr(nervecore.evaluation, "evaluate", racing)
    rc, _, err = cli(_report(folder, tmp_path, "--plot", rep, "--json", js), capsys)
    one_line_error(rc, err, "s.json exists; pass --force")
    assert js.read_text() == "theirs" and not rep.exists() and not debris(tmp_path)


def test_one_failed_picture_leaves_the_others(folder, tmp_path, capsys, monkeypatch):
    import nervecore.eval_report as er

    real = er.save_plot

    def flaky(path, *a, **k):
        if "p2." in Path(path).name and Path(path).suffix == ".html":
            Path(path).write_text("half")
            raise ValueError("no room")
        return real(path, *a, **k)

    monkeypatch.setattr(er, "save_plot", flaky)
    rep = tmp_path / "rep"
    rc = nervecore.cli.main([str(a) for a in ["eval", folder, "--gt", "--worst", "0", "--plot", rep]])
    err = capsys.readouterr().err
    assert rc == 0 and "no pictures of p2" in err
    assert sorted(p.name for p in rep.iterdir()) == ["index.html", "p1.html", "p1.png"]  # p2: neither
