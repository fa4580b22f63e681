"""Dataset builds on a Dask cluster and builds that survive kills (#13 Builds, #17 Builds)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("OCP")

from nervecore.cli import main  # noqa: E402
from nervecore.data.dataset import JOURNAL, build  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--source", "synthetic", "--count", "4", "--points", "2048", "--quiet"]


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _records(out: Path) -> list:
    doc = json.loads((out / "manifest.json").read_text())
    return [{k: v for k, v in r.items() if k != "seconds"} for r in doc["samples"]], doc["failed"]


def _same_arrays(a: Path, b: Path) -> None:
    with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
        assert sorted(x.files) == sorted(y.files)
        for k in x.files:
            if k == "meta":  # JSON; its build timing differs
                mx, my = (json.loads(str(d[k])) for d in (x, y))
                mx.pop("seconds", None), my.pop("seconds", None)
                assert mx == my, a.name
            else:
                assert np.array_equal(x[k], y[k]), (a.name, k)


@pytest.fixture(scope="module")
def local_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "b"
    assert main(["dataset", "build", "--out", str(out)] + TINY) == 0
    return out


def test_local_cluster_build_equals_the_local_build(local_build, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    assert main(["dataset", "build", "--out", str(out), "--scheduler", "local:2"] + TINY) == 0
    files = sorted(p.name for p in local_build.glob("*.npz"))
    assert files == sorted(p.name for p in out.glob("*.npz")) and len(files) == 4
    for name in files:
        _same_arrays(local_build / name, out / name)  # arrays, not zip bytes (timestamps differ)
    assert _records(out) == _records(local_build)
    assert not (out / JOURNAL).exists()


@pytest.mark.parametrize("option, value, flag", [("--points", "1024", "--points"), ("--sharp-angle", "30", "--sharp-angle"),
                                                 ("--seed", "5", "--seed")])
def test_resume_with_other_options_is_refused(local_build, capsys, option, value, flag):
    args = ["dataset", "build", "--out", str(local_build)] + TINY
    i = args.index(option) if option in args else None
    args = args[:i] + args[i + 2:] if i is not None else args
    assert main(args + [option, value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err and value in err


def test_killed_build_keeps_its_records_and_resume_completes_it(tmp_path, capsys):
    """kill -9 mid-build: the finished shapes' records survive (journal); dataset info and the
    resumed manifest agree with a straight build's."""
    straight = tmp_path / "straight"
    build("synthetic", straight, count=6, n_points=2048, progress=False)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "nervecore", "dataset", "build", "--source", "synthetic", "--count", "6",
           "--points", "2048", "--quiet", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / JOURNAL
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        if journal.is_file() and len(journal.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    records = []
    for line in journal.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by the kill
            pass
    assert 2 <= len(records) < 6, "the build finished before the kill"
    # info before the resume: the finished shapes, with their curve counts
    assert main(["dataset", "info", str(out)]) == 0
    info = capsys.readouterr().out
    mean = sum(r["num_curves"] for r in records) / len(records)
    assert f"{len(records)} samples" in info and f"mean {mean:.1f}," in info
    journal.unlink()  # worst case: the records are lost too; the files' own records are read back
    assert main(["dataset", "build", "--source", "synthetic", "--count", "6", "--points", "2048", "--quiet",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    assert _records(out) == _records(straight)
    main(["dataset", "info", str(out)])
    a = capsys.readouterr().out.splitlines()[1]
    main(["dataset", "info", str(straight)])
    assert capsys.readouterr().out.splitlines()[1] == a  # the same mean curves per shape


@pytest.mark.parametrize("text, what", [
    ("[1, 2]", "not an object"),
    ('{"samples": 3}', "must be lists"),
    ('{"samples": ["x"]}', "sample 0 is not an object"),
    ('{"samples": [{"num_curves": "many"}]}', "num_curves"),
    ('{"samples": [{"num_curves": 2, "kinds": ["line"]}]}', "kinds"),
    ('{"params": 7}', "params"),
    ("{not json", "not valid JSON"),
    ("\xff\xfe", "not valid JSON"),
])
def test_info_on_a_malformed_manifest_is_one_line(tmp_path, capsys, text, what):
    (tmp_path / "manifest.json").write_bytes(text.encode("latin-1"))
    assert main(["dataset", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and what in err and "manifest.json" in err


@pytest.mark.parametrize("spec", ["local:0", "local", ""])
def test_bad_scheduler_is_a_usage_error(tmp_path, capsys, spec):
    assert main(["dataset", "build", "--out", str(tmp_path / "b"), "--scheduler", spec] + TINY) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--scheduler" in err
    assert not (tmp_path / "b").exists()
