"""``--threads`` and the thread defaults (nervecore.threads)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nervecore import threads
from nervecore.cli import build_parser

from .shapes import box_shape


@pytest.fixture(autouse=True)
def _auto_again():
    yield
    threads.set_threads("auto")
    threads._auto_cache["t"] = -1e9


def test_parse_threads():
    assert threads.parse_threads("auto") is None and threads.parse_threads(None) is None
    assert threads.parse_threads("3") == 3 and threads.parse_threads(1) == 1
    for bad in ("0", "-1", "two", 1.5, True, ""):
        with pytest.raises(ValueError, match="threads"):
            threads.parse_threads(bad)


@pytest.mark.parametrize("command", ["extract", "eval", "train", "demo"])
def test_every_network_command_has_threads(command, capsys):
    parser = build_parser()
    base = {"extract": ["x.xyz"], "eval": ["data"], "train": ["--data", "d", "--out", "o"], "demo": []}[command]
    args = parser.parse_args([command, *base, "--threads", "2"])
    assert args.threads == "2"
    assert parser.parse_args([command, *base]).threads == "auto"
    with pytest.raises(SystemExit):
        parser.parse_args([command, *base, "--threads", "0"])
    assert "threads must be" in capsys.readouterr().err


def test_knn_workers():
    assert threads.knn_workers(1000) == 1  # auto: small clouds on one core
    assert threads.knn_workers(threads.KNN_PARALLEL_POINTS) == -1  # big ones on every core
    threads.set_threads(2)
    assert threads.knn_workers(10) == 2 and threads.knn_workers(10**6) == 2


def test_auto_training_threads_follow_the_load(monkeypatch):
    monkeypatch.setattr(threads, "_cpu_count", lambda: 2)
    for load, expected in ((0.0, 2), (0.25, 2), (0.5, 1), (1.0, 1), (5.0, 1)):
        monkeypatch.setattr(os, "getloadavg", lambda load=load: (load, load, load))
        monkeypatch.setattr(threads, "_auto_cache", {"t": -1e9, "n": 1, "cpu": 0.0, "wall": 0.0})
        assert threads.network_threads(training=True) == expected, load
    assert threads.network_threads(training=False) == 1  # inference: one thread
    threads.set_threads(2)
    assert threads.network_threads(training=False) == 2 and threads.network_threads(training=True) == 2


def test_auto_discounts_this_process_own_cpu(monkeypatch):
    """The load average counts this process too: its own CPU use is not 'other processes'."""
    monkeypatch.setattr(threads, "_cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (2.0, 2.0, 2.0))
    clock = {"cpu": 10.0, "wall": 100.0}
    monkeypatch.setattr(threads.time, "process_time", lambda: clock["cpu"])
    monkeypatch.setattr(threads.time, "monotonic", lambda: clock["wall"])
    monkeypatch.setattr(threads, "_auto_cache", {"t": -1e9, "n": 1, "cpu": 0.0, "wall": 60.0})
    # 10 s of CPU in 40 s: this process used 0.25 cores; others 1.75 -> one free core at most
    assert threads.network_threads(training=True) == 1
    clock["cpu"], clock["wall"] = 10.0 + 2.0 * 40, 140.0  # then two full cores: all of the load
    threads._auto_cache["t"] = -1e9
    assert threads.network_threads(training=True) == 2


def test_torch_runs_with_the_set_count_and_restores_it():
    torch = pytest.importorskip("torch")
    from nervecore.network import create_model

    model = create_model("torch", resolution=8, width=4)
    seen = []
    inner = model._encode

    def spy(*a, **k):
        seen.append(torch.get_num_threads())
        return inner(*a, **k)

    model._encode = spy
    before = torch.get_num_threads()
    pts = box_shape(300).points
    model.predict(pts)
    threads.set_threads(2)
    model.predict(pts)
    assert seen == [1, 2]
    assert torch.get_num_threads() == before
    assert np.isfinite(model.fit([box_shape(300)])[0]) and torch.get_num_threads() == before


def test_one_jax_thread_sets_the_xla_flags_before_jax_is_imported(tmp_path):
    pytest.importorskip("jax")
    pytest.importorskip("optax")
    code = textwrap.dedent(
        """
        import os, sys
        from nervecore import threads
        threads.set_threads(1)
        assert "jax" not in sys.modules
        from nervecore.network import create_model
        from tests.shapes import box_shape
        m = create_model("jax", resolution=8, width=4)
        m.predict(box_shape(300).points)
        print(os.environ["XLA_FLAGS"])
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    flags = out.stdout.split()
    assert "--xla_cpu_multi_thread_eigen=false" in flags and "intra_op_parallelism_threads=1" in flags
