"""Hostile input (#17): every failure one line with exit code 2 naming the file, nothing written,
no debris, and exit code 70 (an internal error) counted as a defect everywhere."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import nervecore
from nervecore.atomic import TEMP_PREFIX, atomic_write, clean_stale, staged, temp_path
from nervecore.cli import main
from nervecore.grid import NerveGrid
from nervecore.network import ModelConfig, init_weights, read_weights, write_weights
from nervecore.samples import plate_with_hole
from tests.hostile import make_corpus

CORPUS = Path(__file__).resolve().parent / "hostile" / "files"
EXPECTED = json.loads((CORPUS / "expected.json").read_text())
TINY = ModelConfig(resolution=8, width=4, k=4, point_layers=1, conv_layers=1, decoder_layers=2)


def cli(args, capsys):
    """``main(args)`` -> (exit code, stdout, stderr); an internal error (70) fails the test."""
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert rc != 70, f"internal error (a bug): {err}"
    return rc, out, err


def one_line_error(rc, err, *fragments):
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("nervecore "), err
    for f in fragments:
        assert str(f) in err, (f, err)


def debris(folder: Path):
    return [p for p in folder.rglob("*") if p.name.startswith((TEMP_PREFIX, "."))]


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "tiny.npz"
    write_weights(path, TINY, init_weights(TINY, seed=0))
    return path


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    path = tmp_path_factory.mktemp("c") / "plate.npy"
    np.save(path, plate_with_hole(n_points=2000, seed=3).points)
    return path


# ---------------------------------------------------------------------- the corpus
def test_the_committed_corpus_is_what_the_script_writes(tmp_path):
    expected = make_corpus.write(tmp_path)
    assert expected == EXPECTED
    for p in tmp_path.iterdir():
        assert p.read_bytes() == (CORPUS / p.name).read_bytes(), p.name
    assert sum(p.stat().st_size for p in CORPUS.iterdir()) < 500_000


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_input_files_get_one_line(name, tmp_path, tiny_weights, capsys):
    out = tmp_path / "out.json"
    rc, stdout, err = cli(["extract", CORPUS / name, "-o", out, "--weights", tiny_weights], capsys)
    one_line_error(rc, err, CORPUS / name, EXPECTED[name])
    assert stdout == "" and not out.exists() and not debris(tmp_path)


@pytest.mark.parametrize("name", sorted(make_corpus.valid_oddities()))
def test_odd_but_valid_files_are_read(name, tmp_path, tiny_weights, capsys):
    out = tmp_path / "out.json"
    rc, stdout, err = cli(["extract", CORPUS / name, "-o", out, "--weights", tiny_weights, "-q"], capsys)
    assert rc == 0 and out.is_file(), err
    assert np.allclose(nervecore.data.read_points(CORPUS / name), make_corpus._cloud())


def test_a_directory_is_named_as_one(tmp_path, capsys):
    d = tmp_path / "cloud.ply"
    d.mkdir()
    with pytest.raises(ValueError, match="cloud.ply: is a directory"):
        nervecore.data.read_points(d)
    rc, _, err = cli(["extract", d, "-o", tmp_path / "o.json"], capsys)  # a folder is a batch ...
    one_line_error(rc, err, "no point-cloud files found")  # ... of no files


# ---------------------------------------------------------------------- output locations
def _output_cases(tmp_path, cloud):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    (tmp_path / "adir.json").mkdir()
    (tmp_path / "taken.json").write_text("mine")
    return [  # (extra args, fragments of the one-line error)
        (["-o", tmp_path / "adir.json", "--force"], ["adir.json is a directory"]),
        (["-o", tmp_path / "adir.json"], ["adir.json is a directory"]),
        (["-o", afile / "out.json"], ["cannot write", "afile is not a folder"]),
        (["-o", tmp_path / "ok.json", "--plot", afile / "p.html"], ["cannot write", "p.html"]),
        (["-o", tmp_path / "ok.json", "--plot", tmp_path / "adir.json"], ["--plot", "adir.json"]),
        (["-o", tmp_path / "taken.json"], ["taken.json exists; pass --force"]),
        (["-o", tmp_path / "ok.json", "--plot", tmp_path / "taken.json"], ["--plot"]),
        (["-o", tmp_path / "ok.json", "--plot", tmp_path / "ok.json"], ["--plot"]),
        (["-o", cloud, "--format", "json", "--force"], ["refusing to overwrite the input"]),
        (["-o", tmp_path / "ok.json", "--plot", cloud.with_suffix(".html"), "--tta", "0"], ["--tta"]),
        (["--out-dir", afile], ["is a file, not a folder"]),
        (["-o", tmp_path / "ok.json", "--out-dir", tmp_path], ["not both"]),
    ]


def test_output_problems_are_found_before_any_network_work(tmp_path, cloud, tiny_weights, capsys, monkeypatch):
    def no_work(*a, **k):
        raise AssertionError("the network ran before the output locations were checked")

    monkeypatch.setattr(nervecore.pipeline, "extract", no_work)
    monkeypatch.setattr(nervecore.network.registry, "read_weights", no_work)
    for extra, fragments in _output_cases(tmp_path, cloud):
        rc, _, err = cli(["extract", cloud, "--weights", tiny_weights] + extra, capsys)
        one_line_error(rc, err, *fragments)
    assert (tmp_path / "taken.json").read_text() == "mine" and not (tmp_path / "ok.json").exists()
    assert not debris(tmp_path) and not debris(cloud.parent)


def test_unwritable_folder(tmp_path, cloud, tiny_weights, capsys):
    ro = Path("/sys/nervecore-test.json")  # not writable, even for root, on Linux
    try:
        os.close(os.open(ro, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except OSError:
        pass
    else:
        ro.unlink()
        pytest.skip("/sys is writable here: no unwritable folder to try")
    rc, _, err = cli(["extract", cloud, "-o", ro, "--weights", tiny_weights], capsys)
    one_line_error(rc, err, "cannot write", ro)


def test_a_failed_plot_leaves_no_json(tmp_path, cloud, tiny_weights, capsys, monkeypatch):
    def broken(self, path, **kw):
        Path(path).write_text("half a picture")
        raise ValueError(f"{path}: the picture failed")

    monkeypatch.setattr(nervecore.pipeline.Result, "plot", broken)
    out, pic = tmp_path / "o.json", tmp_path / "o.html"
    rc, _, err = cli(["extract", cloud, "-o", out, "--plot", pic, "--weights", tiny_weights], capsys)
    one_line_error(rc, err, "the picture failed")
    assert list(tmp_path.iterdir()) == []  # neither file, no temporary file


@pytest.mark.internal_error
def test_an_internal_error_exits_70_with_a_report(tmp_path, cloud, tiny_weights, capsys, monkeypatch):
    def bug(*a, **k):
        raise KeyError("a bug in the pipeline")

    monkeypatch.setattr(nervecore.pipeline, "extract", bug)
    rc = main(["extract", str(cloud), "-o", str(tmp_path / "o.json"), "--weights", str(tiny_weights)])
    err = capsys.readouterr().err
    assert rc == 70 and err.count("\n") == 1 and "internal error (a bug" in err and "Traceback" not in err
    report = Path(err.split("full report in ")[1].strip())
    assert "Traceback" in report.read_text() and "a bug in the pipeline" in report.read_text()
    report.unlink()
    assert not (tmp_path / "o.json").exists()


# ---------------------------------------------------------------------- weights and checkpoints
def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def _weights_cases(tmp_path, good: Path):
    raw = good.read_bytes()
    meta = {"__format__": np.array("nervecore.weights"), "__version__": np.array(1)}
    w = init_weights(TINY)
    cfg = json.dumps(TINY.to_dict())
    flipped = bytearray(raw)
    flipped[raw.find(w["encoder0.conv0.weight"].tobytes()) + 10] ^= 0x10  # inside an array's data
    (tmp_path / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    (tmp_path / "random.npz").write_bytes(np.random.default_rng(0).bytes(2000))
    big = dict(TINY.to_dict(), resolution=1024)
    return [
        ("truncated.npz", "not an .npz file"),
        ("flipped.npz", "cannot read weights file"),
        ("random.npz", "not an .npz file"),
        (_npz(tmp_path / "config_list.npz", __config__=np.array("[1, 2]"), **meta, **w).name, "config must be a JSON object"),
        (_npz(tmp_path / "extra_list.npz", __config__=np.array(cfg), __extra__=np.array("[]"), **meta, **w).name,
         "extra data must be a JSON object"),
        (_npz(tmp_path / "config_junk.npz", __config__=np.array("{oops"), **meta, **w).name, "not valid JSON"),
        (_npz(tmp_path / "strings.npz", __config__=np.array(cfg), **meta,
              **dict(w, **{"point0.bias": np.array(["a", "b"])})).name, "point0.bias has dtype <U1"),
        (_npz(tmp_path / "config_array.npz", __config__=np.array([cfg, cfg]), **meta, **w).name, "must be a scalar"),
        (_npz(tmp_path / "r1024.npz", __config__=np.array(json.dumps(big)), **meta, **w).name,
         "resolution 1024 is over the supported 256"),
        (_npz(tmp_path / "k1e9.npz", __config__=np.array(json.dumps(dict(TINY.to_dict(), k=10**9))), **meta, **w).name,
         "k 1000000000 is over"),
        (_npz(tmp_path / "kfloat.npz", __config__=np.array(json.dumps(dict(TINY.to_dict(), k=1e9))), **meta, **w).name,
         "k must be a positive int"),
        (_npz(tmp_path / "unknown_key.npz", __config__=np.array(json.dumps(dict(TINY.to_dict(), depth=3))), **meta, **w).name,
         "unknown option(s) depth"),
        (_npz(tmp_path / "bad_seed.npz", __config__=np.array(cfg), __extra__=np.array('{"seed": "x"}'), **meta, **w).name,
         "seed must be a non-negative int"),
        (_npz(tmp_path / "other.npz", a=np.zeros(3)).name, "not a nervecore weights file"),
        (_npz(tmp_path / "nan.npz", __config__=np.array(cfg), **meta,
              **dict(w, **{"point0.bias": np.full(w["point0.bias"].shape, np.nan, np.float32)})).name, "NaN or inf"),
        (make_huge(tmp_path / "huge.npz"), "declares 4.29 GB, over the 1.07 GB this file may hold"),
    ]


def make_huge(path: Path) -> str:
    """A weights file whose zip directory declares a 5 GB member (a few bytes of data)."""
    import zipfile

    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("__format__.npy", b"x")
    raw = bytearray(path.read_bytes())
    cd = raw.rfind(b"PK\x01\x02")  # the central directory entry: uncompressed size at +24
    raw[cd + 24: cd + 28] = (0xFFFFFFF0).to_bytes(4, "little")
    path.write_bytes(bytes(raw))
    return path.name


def test_bad_weights_get_one_line(tmp_path, tiny_weights, cloud, capsys):
    for name, fragment in _weights_cases(tmp_path, tiny_weights):
        path = tmp_path / name
        with pytest.raises(ValueError, match=None) as info:
            read_weights(path)
        assert str(path) in str(info.value) and fragment in str(info.value), (name, str(info.value))
        rc, _, err = cli(["extract", cloud, "-o", tmp_path / "o.json", "--weights", path], capsys)
        one_line_error(rc, err, path, fragment)
    assert not (tmp_path / "o.json").exists()


def test_train_resume_on_a_truncated_checkpoint(tmp_path, capsys):
    pytest.importorskip("torch")
    data, run = tmp_path / "data", tmp_path / "run"
    data.mkdir()
    run.mkdir()
    np.savez(data / "s.npz", points=plate_with_hole(n_points=500).points,
             curves=np.stack([np.linspace([0, 0, 0], [1, 0, 0], 64)]).astype(np.float32))
    write_weights(run / "checkpoint.npz", TINY, init_weights(TINY), extra={"epochs_trained": 1})
    raw = (run / "checkpoint.npz").read_bytes()
    (run / "checkpoint.npz").write_bytes(raw[: len(raw) * 2 // 3])
    rc, _, err = cli(["train", "--data", data, "--out", run, "--resume", "--epochs", "2", "--quiet"], capsys)
    one_line_error(rc, err, run / "checkpoint.npz", "cannot read weights file")


# ---------------------------------------------------------------------- grids
def _grid_cases(tmp_path):
    from nervecore.grid import encode

    grid = encode([np.linspace([-0.5, -0.5, 0.1], [0.5, 0.4, 0.1], 50)], resolution=8)
    good = grid.save(tmp_path / "good.npz")
    with np.load(good) as d:
        base = dict(d)
    raw = good.read_bytes()
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0x01
    (tmp_path / "trunc.npz").write_bytes(raw[:-40])
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    cases = {
        "negative.npz": dict(base, occupied=base["occupied"] - 5),
        "outside.npz": dict(base, occupied=base["occupied"] + 8),
        "nan.npz": dict(base, occupied_points=np.full_like(base["occupied_points"], np.nan)),
        "prob_shape.npz": dict(base, occupancy_prob=np.zeros((3, 3))),
        "strings.npz": dict(base, occupied=base["occupied"].astype(str)),
        "flag_alone.npz": dict(base, flags=np.array([[0, 0, 0, 0]], np.int32)),
        "res_huge.npz": dict(base, resolution=np.array(10**6)),
        "no_flags.npz": {k: v for k, v in base.items() if k != "flags"},
    }
    for name, arrays in cases.items():
        np.savez(tmp_path / name, **arrays)
    return good, ["trunc.npz", "flip.npz"] + list(cases)


def test_grid_load_rejects_what_validate_would(tmp_path):
    good, bad = _grid_cases(tmp_path)
    assert NerveGrid.load(good).num_occupied > 0
    for name in bad:
        with pytest.raises(ValueError, match="cannot read grid file") as info:
            NerveGrid.load(tmp_path / name)
        assert str(tmp_path / name) in str(info.value)


# ---------------------------------------------------------------------- publishing
def test_publish_never_clobbers_and_exactly_one_concurrent_writer_wins(tmp_path):
    target = tmp_path / "out.json"
    barrier, results = threading.Barrier(2), []

    def writer(tag):
        try:
            with staged([target], force=False) as tmp:
                tmp[target].write_text(tag)
                barrier.wait()  # both have written; now both publish
            results.append(("ok", tag))
        except FileExistsError as exc:
            results.append(("exists", str(exc)))

    threads = [threading.Thread(target=writer, args=(t,)) for t in "ab"]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert sorted(r[0] for r in results) == ["exists", "ok"]
    winner = next(r[1] for r in results if r[0] == "ok")
    assert target.read_text() == winner
    assert "out.json exists; pass --force" in next(r[1] for r in results if r[0] == "exists")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_two_concurrent_extract_runs_one_wins(tmp_path, cloud, tiny_weights):
    out = tmp_path / "same.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    cmd = [sys.executable, "-m", "nervecore", "extract", str(cloud), "-o", str(out), "--weights", str(tiny_weights), "-q"]
    procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    answers = sorted((p.wait(timeout=120), p.stderr.read()) for p in procs)
    assert [rc for rc, _ in answers] == [0, 2], answers
    assert answers[1][1].count("\n") == 1 and "same.json exists" in answers[1][1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.json"]


def test_stale_temp_files_go_but_a_live_runs_stay(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = temp_path(tmp_path / "x.json").name.replace(f"-{os.getpid()}-", f"-{dead.pid}-")
    live = temp_path(tmp_path / "y.json").name.replace(f"-{os.getpid()}-", "-1-")  # PID 1 is always alive
    other_host = f"{TEMP_PREFIX}elsewhere-{dead.pid}-abcd.z.json"
    for name in (stale, live, other_host, ".user-file.tmp"):
        (tmp_path / name).write_text("x")
    with atomic_write(tmp_path / "new.json") as fh:
        fh.write("{}")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert stale not in left and {live, other_host, ".user-file.tmp", "new.json"} <= set(left)
    assert clean_stale(tmp_path) == []


def test_sigterm_during_a_write_removes_the_temp_file(tmp_path):
    code = (
        "import sys, time\n"
        "from nervecore.atomic import atomic_write, cleanup_on_sigterm\n"
        "with cleanup_on_sigterm():\n"
        f"    with atomic_write({str(tmp_path / 'big.bin')!r}, 'wb') as fh:\n"
        "        fh.write(b'x' * 100000); fh.flush(); print('writing', flush=True); time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout.readline().strip() == "writing"
    assert any(q.name.startswith(TEMP_PREFIX) for q in tmp_path.iterdir())
    p.terminate()
    assert p.wait(timeout=30) == 143
    assert list(tmp_path.iterdir()) == []


def test_the_umask_is_never_changed(tmp_path, monkeypatch):
    def forbidden(*a):
        raise AssertionError("os.umask called: a race for other threads")

    old = os.umask(0o027)
    os.umask(old)
    monkeypatch.setattr(os, "umask", forbidden)
    with atomic_write(tmp_path / "a.txt") as fh:
        fh.write("x")
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~old
    from nervecore.data.shard import write_shard

    write_shard(tmp_path / "s.npz", {"a": np.zeros(3)})
    assert (tmp_path / "s.npz").stat().st_mode & 0o777 == 0o666 & ~old


# ---------------------------------------------------------------------- points and pictures
def test_repeated_points_give_the_curves_of_the_unique_points(tmp_path, capsys):
    pts = plate_with_hole(n_points=2048, seed=5).points.astype(np.float64)
    np.save(tmp_path / "unique.npy", pts)
    np.save(tmp_path / "repeated.npy", np.repeat(pts, 16, axis=0))
    np.save(tmp_path / "tiled.npy", np.tile(pts, (16, 1)))
    docs = {}
    for name in ("unique", "repeated", "tiled"):
        rc, out, err = cli(["extract", tmp_path / f"{name}.npy", "-v"], capsys)
        assert rc == 0, err
        docs[name] = json.loads((tmp_path / f"{name}.npy.curves.json").read_text())
        if name != "unique":
            assert f"{16 * 2048} points" in err and "repeated or near-repeated merged" in err
            assert f"{15 * 2048} exact duplicates" in err
    assert len(docs["unique"]["curves"]) >= 10
    assert docs["repeated"]["curves"] == docs["unique"]["curves"] == docs["tiled"]["curves"]


@pytest.mark.parametrize("title", ["</script><script>alert(1)</script>", "<!-- x", "a & b \u2028 </SCRIPT>",
                                   "__DATA__", '"><img src=x onerror=alert(1)>'])
def test_html_viewer_escapes_what_it_embeds(tmp_path, title):
    from nervecore.plot import plot_html

    sample = plate_with_hole(n_points=300)
    path = plot_html(tmp_path / "v.html", sample.points, None, [], title=title)
    html = path.read_text()
    template = plot_html(tmp_path / "plain.html", sample.points, None, [], title="plain").read_text()
    for tag in ("<script", "</script", "<!--", "<img", "<title", "</title"):
        assert html.lower().count(tag) == template.lower().count(tag), tag
    doc = html.split("const DATA = ", 1)[1].split(";\n", 1)[0]
    assert json.loads(doc)["title"] == title


def test_the_same_cloud_in_any_unit_gives_the_same_curves(tmp_path, capsys):
    pts = plate_with_hole(n_points=4096, seed=1).points.astype(np.float64)
    docs = {}
    for s in (1e-6, 1.0, 1e6):
        src = tmp_path / f"p{s:g}.npy"
        np.save(src, pts * s)
        rc, _, err = cli(["extract", src, "-q"], capsys)
        assert rc == 0, err
        docs[s] = json.loads((tmp_path / f"p{s:g}.npy.curves.json").read_text())
    for s in (1e-6, 1e6):
        assert [c["kind"] for c in docs[s]["curves"]] == [c["kind"] for c in docs[1.0]["curves"]]
        assert [len(c["points"]) for c in docs[s]["curves"]] == [len(c["points"]) for c in docs[1.0]["curves"]]
        for a, b in zip(docs[s]["curves"], docs[1.0]["curves"]):
            assert np.allclose(np.asarray(a["points"]) / s, b["points"], atol=1e-6)


@pytest.mark.parametrize("module", ["atomic", "safe_npz"])
def test_the_file_safety_modules_import_nothing_else_from_nervecore(module):
    import ast

    tree = ast.parse((Path(nervecore.__file__).parent / f"{module}.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0 and not (node.module or "").startswith("nervecore"), ast.dump(node)
        elif isinstance(node, ast.Import):
            assert not any(a.name.startswith("nervecore") for a in node.names)
    assert nervecore.io.atomic_write is atomic_write  # the old name still works


def test_declared_sizes_are_bounded_before_decompressing(tmp_path):
    from nervecore.safe_npz import inspect_npz, load_npz

    np.savez_compressed(tmp_path / "bomb.npz", a=np.zeros((4000, 3)), b=np.zeros((4000, 3)))  # 192 KB, 1 KB zipped
    assert (tmp_path / "bomb.npz").stat().st_size < 5000
    assert inspect_npz(tmp_path / "bomb.npz")["a"] == ((4000, 3), np.dtype("<f8"))
    with pytest.raises(ValueError, match=r"bomb.npz: array 'a' declares 96.1 KB, over the 50 KB"):
        inspect_npz(tmp_path / "bomb.npz", max_bytes=50_000)
    with pytest.raises(ValueError, match=r"bomb.npz: the arrays declare 192 KB, over the 150 KB"):
        load_npz(tmp_path / "bomb.npz", max_bytes=150_000)


def test_publish_without_hard_links_still_never_clobbers(tmp_path, monkeypatch):
    import errno

    from nervecore import atomic

    def no_links(src, dst):
        raise OSError(errno.EPERM, "hard links not supported here")

    monkeypatch.setattr(os, "link", no_links)
    target = tmp_path / "t.json"
    with atomic_write(target, force=False) as fh:
        fh.write("first")
    with pytest.raises(FileExistsError, match="t.json exists"):
        with atomic_write(target, force=False) as fh:
            fh.write("second")
    assert target.read_text() == "first" and sorted(p.name for p in tmp_path.iterdir()) == ["t.json"]
    real_open = open

    def no_proc(path, *a, **k):  # a system without /proc/self/status: the probe file says the mode
        if str(path).startswith("/proc/"):
            raise OSError(errno.ENOENT, "no /proc")
        return real_open(path, *a, **k)

    old = os.umask(0o022)
    os.umask(old)
    monkeypatch.setattr("builtins.open", no_proc)
    assert atomic.default_mode(tmp_path) == 0o666 & ~old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json"]


def test_png_titles_are_text_not_math(tmp_path):
    pytest.importorskip("matplotlib")
    from nervecore.plot import plot_png

    plot_png(tmp_path / "t.png", plate_with_hole(n_points=200).points, None, [], title=r"part$\frac$.ply")  # math: a parse error
    assert (tmp_path / "t.png").stat().st_size > 1000
