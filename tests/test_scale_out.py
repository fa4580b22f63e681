"""Scaling out training (#13): batches, torch DDP ranks (gloo, 2 processes), JAX data parallelism
over forced host devices, input preparation in workers, and the options' usage errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nervecore.cli import main  # noqa: E402
from nervecore.network import create_model, read_weights  # noqa: E402
from nervecore.sampler import epoch_order, num_steps, step_indices  # noqa: E402

from .shapes import box_shape  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--resolution", "8", "--width", "4", "--val", "none", "--quiet"]


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "backends"), env.get("PYTHONPATH", "")])
    return env


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Five tiny boxes (an odd count: the last global batch of 4 is short, rank 1 gets nothing)."""
    d = tmp_path_factory.mktemp("boxes")
    for s in range(5):
        b = box_shape(900, s, size=(1.0 + 0.3 * s, 1.0, 0.6))
        np.savez(d / f"box{s}.npz", points=b.points.astype(np.float32), curves=np.stack(b.curves).astype(np.float32))
    return d


def _weights(run: Path) -> dict:
    return read_weights(run / "model.npz")[1]


def _max_diff(a: dict, b: dict) -> float:
    return max(float(np.abs(a[k] - b[k]).max()) for k in a)


def test_sampler_splits_global_batches_among_ranks():
    order = epoch_order(10, seed=3, epoch=1)
    assert np.array_equal(order, np.random.default_rng([3, 1]).permutation(10))  # the batch-1 order
    assert num_steps(10, 2, 2) == 3
    for step in range(3):
        glob, count = step_indices(order, step, 4, 0, 1)
        parts = [step_indices(order, step, 2, r, 2) for r in range(2)]
        assert np.array_equal(np.concatenate([p[0] for p in parts]), glob) and all(p[1] == count for p in parts)
    assert step_indices(order, 2, 2, 1, 2)[0].size == 0  # the short last batch leaves rank 1 nothing


def test_torch_batch_gradient_is_the_mean_of_per_sample_gradients():
    from nervecore_torch.model import batch_losses, losses

    model = create_model("torch", resolution=8, width=4, seed=1)
    items = [model.prepare(box_shape(500 + 150 * s, s, size=(1 + 0.3 * s, 1, 0.7))) for s in range(3)]

    def grad(fn):
        model.net.zero_grad()
        fn().backward()
        return torch.cat([p.grad.reshape(-1).clone() for p in model.net.parameters() if p.grad is not None])

    g1 = grad(lambda: sum(losses(model.net, *it)["loss"] for it in items) / 3)
    g2 = grad(lambda: batch_losses(model.net, items, 3)["loss"])
    assert float((g1 - g2).abs().max()) < 1e-5


@pytest.mark.parametrize("backend", ["torch", "jax"])
def test_fit_batch_one_is_the_batch_one_step(backend):
    pytest.importorskip(backend)
    shapes = [box_shape(400, s) for s in range(3)]
    a, b = create_model(backend, resolution=8, width=4, seed=2), create_model(backend, resolution=8, width=4, seed=2)
    a.fit(shapes, epochs=1)
    b.fit(shapes, epochs=1, batch_size=1)
    assert all(np.array_equal(x, a.get_weights()[n]) for n, x in b.get_weights().items())
    c = create_model(backend, resolution=8, width=4, seed=2)
    losses = c.fit(shapes, epochs=2, batch_size=2)
    assert c.steps_trained == 4 and all(np.isfinite(losses))


def test_ddp_two_ranks_equal_one_process_and_resume_continues(data, tmp_path):
    """2 gloo ranks x batch 2 (torchrun, then resumed through --devices 2) = one process at batch 4."""
    one, ddp = tmp_path / "one", tmp_path / "ddp"
    assert main(["train", "--data", str(data), "--out", str(one), "--epochs", "2", "--batch-size", "4"] + ARGS) == 0
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "nervecore"]
    cmd = ["train", "--data", str(data), "--out", str(ddp), "--batch-size", "2"] + ARGS
    subprocess.run(torchrun + cmd + ["--epochs", "1"], check=True, env=_env(), capture_output=True, timeout=300)
    assert [json.loads(r)["steps"] for r in (ddp / "log.jsonl").read_text().splitlines()] == [2]
    cfg = json.loads((ddp / "config.json").read_text())
    assert (cfg["batch_size"], cfg["ranks"]) == (2, 2)
    r = subprocess.run([sys.executable, "-m", "nervecore", "train", "--data", str(data), "--out", str(ddp),
                        "--epochs", "2", "--resume", "--devices", "2"] + ARGS, env=_env(), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == str(ddp / "model.npz")  # rank 0 alone prints
    assert _max_diff(_weights(one), _weights(ddp)) < 1e-5
    rows = [json.loads(x) for x in (ddp / "log.jsonl").read_text().splitlines()]
    ref = [json.loads(x) for x in (one / "log.jsonl").read_text().splitlines()]
    assert [x["steps"] for x in rows] == [2, 4] and abs(rows[1]["loss"] - ref[1]["loss"]) < 1e-5


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_two_node_rendezvous_equals_one_process(data, tmp_path):
    """torchrun's multi-node path on one machine: two launchers (--nnodes 2, one rank each) meet
    through a c10d rendezvous on localhost, as two hosts would, and train the run of one process
    at the same global batch."""
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["train", "--data", str(data), "--out", str(one), "--epochs", "1", "--batch-size", "4"] + ARGS) == 0
    port = _free_port()
    cmd = ["-m", "nervecore", "train", "--data", str(data), "--out", str(two), "--epochs", "1", "--batch-size", "2"] + ARGS
    nodes = [subprocess.Popen([sys.executable, "-m", "torch.distributed.run", "--nnodes", "2", "--node-rank", str(i),
                               "--nproc_per_node", "1", "--rdzv-backend", "c10d", "--rdzv-id", "nervecore-test",
                               "--rdzv-endpoint", f"127.0.0.1:{port}"] + cmd,
                              env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    try:
        outs = [p.communicate(timeout=300) for p in nodes]
    finally:
        for p in nodes:
            p.kill()
    assert [p.returncode for p in nodes] == [0, 0], [o[1][-2000:] for o in outs]
    cfg = json.loads((two / "config.json").read_text())
    assert (cfg["batch_size"], cfg["ranks"]) == (2, 2)
    assert [json.loads(r)["steps"] for r in (two / "log.jsonl").read_text().splitlines()] == [2]
    assert _max_diff(_weights(one), _weights(two)) < 1e-5
    assert sum(o[0].strip() == str(two / "model.npz") for o in outs) == 1  # rank 0 alone prints


_JAX_DEVICES = r"""
import json, sys, numpy as np
sys.path.insert(0, sys.argv[1])
from tests.shapes import box_shape
from nervecore.cli import main
# the CLI asks for 2 forced host devices itself (JAX not imported yet)
assert main(["train", "--backend", "jax", "--devices", "2", "--batch-size", "2", "--data", sys.argv[2], "--out",
             sys.argv[3], "--epochs", "1", "--resolution", "8", "--width", "4", "--val", "none", "--quiet"]) == 0
assert json.loads(open(sys.argv[3] + "/log.jsonl").readline())["steps"] == 2  # 5 shapes, global batch 4
from nervecore.network import create_model
import jax
assert len(jax.devices()) == 2, jax.devices()
shapes = [box_shape(400 + 200 * s, s, size=(1 + 0.3 * s, 1, 0.7)) for s in range(5)]
out = []
for n in (1, 2):
    m = create_model("jax", resolution=8, width=4, seed=1).set_devices(n)
    out.append((m.fit(shapes, epochs=2, batch_size=4), m.get_weights()))
t = create_model("torch", resolution=8, width=4, seed=1)
t.fit(shapes, epochs=2, batch_size=4)
d = max(float(np.abs(out[0][1][k] - out[1][1][k]).max()) for k in out[0][1])
dt = max(float(np.abs(out[0][1][k] - t.get_weights()[k]).max()) for k in out[0][1])
print(d, dt)
assert d < 1e-5 and dt < 1e-5, (d, dt)
"""


def test_jax_two_host_devices_equal_one_device(data, tmp_path):
    """``train --backend jax --devices 2`` runs on 2 forced host devices; the same batches on 1 or 2
    devices (and torch) give the same weights."""
    pytest.importorskip("jax")
    env = {k: v for k, v in _env().items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-c", _JAX_DEVICES, str(ROOT), str(data), str(tmp_path / "run")], env=env,
                       timeout=300, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_workers_give_the_same_run(data):
    """Preparation in 2 spawned workers (with per-epoch augmentation) = in the training process."""
    from nervecore.commands.train import make_augment
    from nervecore.data import Dataset

    runs = []
    for workers in (0, 2):
        ds = Dataset(data, resolution=None, seed=4)
        ds.augment = make_augment("symmetry", 8)
        m = create_model("torch", resolution=8, width=4, seed=3)
        runs.append((m.fit(ds, epochs=2, batch_size=2, workers=workers), m.get_weights()))
    assert runs[0][0] == runs[1][0]
    assert all(np.array_equal(runs[0][1][k], runs[1][1][k]) for k in runs[0][1])


def test_warmup_ramps_the_learning_rate():
    m = create_model("torch", resolution=8, width=4)
    m.warmup = 4
    scales = []
    for _ in range(5):
        scales.append(m.lr_scale())
        m.steps_trained += 1
    assert scales == [0.25, 0.5, 0.75, 1.0, 1.0]


@pytest.mark.parametrize("extra, message", [
    (["--amp"], "--amp needs CUDA"),
    (["--workers", "1", "--cache"], "pick one"),
    (["--batch-size", "0"], "--batch-size must be at least 1"),
    (["--devices", "0"], "--devices must be at least 1"),
    (["--backend", "jax", "--amp", "--device", "cuda"], "--amp is for the torch backend"),
])
def test_usage_errors(data, tmp_path, capsys, extra, message):
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "r"), "--epochs", "1"] + ARGS + extra) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_devices_relaunches_the_same_command_line():
    """--devices N runs torchrun on the command line that parses back into the same options."""
    import argparse

    from nervecore.commands import train
    from nervecore.distributed import argv_of

    sub = argparse.ArgumentParser().add_subparsers()
    train.add_parser(sub)
    parser = sub.choices["train"]
    argv = ["--data", "d", "--out", "o", "--epochs", "3", "--batch-size", "2", "--devices", "2", "--separate-encoders",
            "--augment", "symmetry,scan", "--lr", "0.002", "--resume", "--quiet"]
    args = parser.parse_args(argv)
    again = parser.parse_args(argv_of(parser, args, drop=("devices",)))
    assert again.devices is None
    assert {k: v for k, v in vars(again).items() if k != "devices"} == {k: v for k, v in vars(args).items() if k != "devices"}
