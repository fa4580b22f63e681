"""The hostile-user probe of issue #17, as one table: inputs tried, one-line errors, tracebacks
(exit code 70 or an escaped exception), data lost, debris left.

    python benchmarks/hostile_probe.py [--fuzz 2000] [--races 5]

Every case runs ``nervecore extract`` in-process (a tiny random-weights model, so it is quick):
the bad-file corpus of ``tests/hostile``, the output-location and weight-file cases of
``tests/test_hostile.py``, command misuses, ``--fuzz`` truncated / bit-flipped / header-edited
copies of valid PLY / .npy / .npz files, and ``--races`` pairs of concurrent runs to one new
output plus kill -9 runs mid-write. A case loses data when a file that existed before changed,
and leaves debris when a temporary file (or a failed input's output) stays behind.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "backends")]

import numpy as np  # noqa: E402

from nervecore.atomic import TEMP_PREFIX  # noqa: E402
from nervecore.cli import main  # noqa: E402
from tests import test_hostile as th  # noqa: E402
from tests.hostile import make_corpus  # noqa: E402
from tests.test_fuzz_files import VALID, mutations  # noqa: E402


class Tally:
    def __init__(self) -> None:
        self.rows = {}

    def add(self, group: str, ok_line: bool, traceback: bool, lost: bool, debris: bool) -> None:
        r = self.rows.setdefault(group, [0, 0, 0, 0, 0])
        for i, v in enumerate((True, ok_line, traceback, lost, debris)):
            r[i] += int(v)

    def print(self) -> None:
        print("| cases | inputs tried | one-line errors or correct results | tracebacks | data lost | debris |")
        print("| --- | ---: | ---: | ---: | ---: | ---: |")
        total = [0] * 5
        for g, r in self.rows.items():
            print(f"| {g} | " + " | ".join(map(str, r)) + " |")
            total = [a + b for a, b in zip(total, r)]
        print("| all | " + " | ".join(map(str, total)) + " |")


def _cli(args, expect_ok: bool = False):
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main([str(a) for a in args])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    except BaseException as exc:  # noqa: BLE001 - an escaped exception is a traceback: counted
        return 99, f"{type(exc).__name__}: {exc}"
    return rc, err.getvalue()


def _snapshot(folder: Path) -> dict:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _judge(tally: Tally, group: str, folder: Path, before: dict, rc, err: str, ok_rcs=(0, 2)) -> None:
    lines = err.strip().splitlines()
    one_line = rc == 0 or (rc == 2 and len([ln for ln in lines if "error" in ln]) == 1)
    traceback = rc in (70, 99) or "Traceback" in err
    lost = any(not p.is_file() or p.read_bytes() != b for p, b in before.items())
    junk = [p for p in folder.rglob("*") if p.name.startswith(TEMP_PREFIX)]
    tally.add(group, one_line and rc in ok_rcs, traceback, lost, bool(junk))


def probe(fuzz: int, races: int) -> Tally:
    tally = Tally()
    tmp = Path(tempfile.mkdtemp(prefix="nervecore-probe-"))
    weights = tmp / "tiny.npz"
    th.write_weights(weights, th.TINY, th.init_weights(th.TINY))
    cloud = tmp / "plate.npy"
    np.save(cloud, th.plate_with_hole(n_points=2000, seed=3).points)
    corpus = tmp / "corpus"
    make_corpus.write(corpus)
    for name in sorted(p.name for p in corpus.iterdir() if p.name != "expected.json"):
        work = tmp / "c" / name
        work.mkdir(parents=True)
        before = _snapshot(corpus)
        rc, err = _cli(["extract", corpus / name, "-o", work / "o.json", "--weights", weights])
        _judge(tally, "bad and odd input files", work, before, rc, err)
    out_dir = tmp / "outputs"
    out_dir.mkdir()
    for extra, _ in th._output_cases(out_dir, cloud):
        before = _snapshot(out_dir)
        rc, err = _cli(["extract", cloud, "--weights", weights] + extra)
        _judge(tally, "output locations", out_dir, before, rc, err)
    wdir = tmp / "weights"
    wdir.mkdir()
    for name, _ in th._weights_cases(wdir, weights):
        before = _snapshot(wdir)
        rc, err = _cli(["extract", cloud, "-o", tmp / "w.json", "--weights", wdir / name])
        _judge(tally, "weight files", wdir, before, rc, err)
    misuse = [[], ["--tta", "99"], ["--spacing", "-1"], ["--mesh-points", "0"], ["--backend", "caffe"],
              ["--resolution", "64"], ["--scheduler", "local:0"], ["--format", "exe"], ["--units", "mm"],
              ["--no-samples", "--format", "obj"], ["--binary"], ["--threads", "-3"]]
    for extra in misuse:
        rc, err = _cli(["extract", cloud, "-o", tmp / "m.json", "--weights", weights] + extra)
        _judge(tally, "command misuses", tmp, {}, rc, err, ok_rcs=(0, 2))
    import hypothesis.strategies as st
    from hypothesis import HealthCheck, given, settings

    fdir = tmp / "fuzz"
    fdir.mkdir()

    @settings(max_examples=fuzz, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def one(data):
        name = data.draw(st.sampled_from(sorted(VALID)))
        _, raw = data.draw(mutations(VALID[name]))
        src = fdir / name
        src.write_bytes(raw)
        out = fdir / "o.json"
        rc, err = _cli(["extract", src, "-o", out, "--weights", weights, "-q", "--force"])
        _judge(tally, "fuzzed PLY / npy / npz", fdir, {}, rc, err)

    if fuzz:
        one()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "backends")]))
    for k in range(races):
        rdir = tmp / f"race{k}"
        rdir.mkdir()
        cmd = [sys.executable, "-m", "nervecore", "extract", str(cloud), "-o", str(rdir / "same.json"),
               "--weights", str(weights), "-q"]
        procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
                 for _ in range(2)]
        codes = sorted(p.wait() for p in procs)
        errs = "".join(p.stderr.read() for p in procs)
        lost = codes == [0, 0]
        tally.add("concurrent runs (pairs)", codes == [0, 2] and "exists" in errs, "Traceback" in errs, lost,
                  any(p.name.startswith(TEMP_PREFIX) for p in rdir.iterdir()))
        # kill -9 in the middle of a write (its temporary file stays), then a run into the same folder
        code = ("import time\nfrom nervecore.atomic import atomic_write\n"
                f"with atomic_write({str(rdir / 'same.json')!r}, force=True) as fh:\n"
                "    fh.write('{' * 100000); fh.flush(); print('writing', flush=True); time.sleep(60)\n")
        p = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        p.stdout.readline()
        p.send_signal(signal.SIGKILL)
        p.wait()
        left = [q for q in rdir.iterdir() if q.name.startswith(TEMP_PREFIX)]
        rc = subprocess.run(cmd[:-1] + ["--force", "-q"], env=env, capture_output=True, text=True)
        tally.add("kill -9 mid-write, then a rerun", rc.returncode == 0 and len(left) == 1, "Traceback" in rc.stderr,
                  False, any(q.name.startswith(TEMP_PREFIX) for q in rdir.iterdir()))
    return tally


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fuzz", type=int, default=500)
    ap.add_argument("--races", type=int, default=5)
    a = ap.parse_args()
    probe(a.fuzz, a.races).print()
    import shutil

    for d in Path(tempfile.gettempdir()).glob("nervecore-probe-*"):
        shutil.rmtree(d, ignore_errors=True)
