"""``nervecore train`` end to end on a tiny data set (torch backend)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from nervecore.cli import main  # noqa: E402
from nervecore.model import load_model, read_weights  # noqa: E402


def _box(n, seed, size):
    rng = np.random.default_rng(seed)
    hi = np.asarray(size, dtype=float)
    p = rng.uniform(0, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.where(rng.integers(0, 2, n), hi[axis], 0.0)
    corners = np.array([[x, y, z] for x in (0, hi[0]) for y in (0, hi[1]) for z in (0, hi[2])])
    edges = [np.linspace(corners[i], corners[j], 64) for i in range(8) for j in range(i + 1, 8)
             if np.count_nonzero(corners[i] != corners[j]) == 1]
    return p.astype(np.float32), np.stack(edges).astype(np.float32)


@pytest.fixture
def data(tmp_path):
    """Three shapes in the dev-set .npz layout (points (N, 3), curves (C, 64, 3)), plus one to validate on."""
    d, v = tmp_path / "data", tmp_path / "val"
    d.mkdir()
    v.mkdir()
    for s in range(3):
        pts, curves = _box(1500, s, (1.0 + 0.3 * s, 1.0, 0.6))
        np.savez(d / f"box{s}.npz", points=pts, curves=curves)
    pts, curves = _box(1500, 9, (1.2, 0.8, 0.8))
    np.savez(v / "val0.npz", points=pts, curves=curves)
    return d, v


ARGS = ["--resolution", "16", "--width", "8", "--quiet"]


def _log(run):
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def test_train_writes_checkpoints_logs_and_resumes(data, tmp_path, capsys):
    d, v = data
    run = tmp_path / "run"
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "1", "--val", str(v)] + ARGS) == 0
    assert capsys.readouterr().out.strip() == str(run / "model.npz")
    assert {p.name for p in run.iterdir()} == {"config.json", "checkpoint.npz", "model.npz", "log.jsonl"}
    (row,) = _log(run)
    assert row["epoch"] == 1 and row["steps"] == 3 and np.isfinite(row["loss"])
    assert {"occupancy", "orientation", "point"} <= set(row)
    assert {"R_o", "P_o", "C_e", "D_p", "CD", "HD", "failures"} <= set(row["val"]) and row["val"]["shapes"] == 1
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model"]["width"] == 8 and cfg["backend"] == "torch"
    # Not overwritten without --resume; --resume continues to --epochs.
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2", "--val", "none"] + ARGS) == 2
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2", "--val", "none", "--resume"] + ARGS) == 0
    assert [r["epoch"] for r in _log(run)] == [1, 2]
    _, _, opt, extra = read_weights(run / "checkpoint.npz")
    assert opt is not None and extra["epochs_trained"] == 2
    # The same two epochs in one go give the same weights (fixed seeds, deterministic shuffling).
    straight = tmp_path / "straight"
    assert main(["train", "--data", str(d), "--out", str(straight), "--epochs", "2", "--val", "none"] + ARGS) == 0
    a = load_model("torch", run / "model.npz").get_weights()
    b = load_model("torch", straight / "model.npz").get_weights()
    assert all(np.allclose(a[n], b[n], atol=1e-6) for n in a)
    # Resuming with a different architecture is refused.
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "3", "--resume", "--width", "4", "--quiet"]) == 2
    assert "options differ" in capsys.readouterr().err


def test_train_validates_the_whole_pipeline_on_request(data, tmp_path):
    d, v = data
    run = tmp_path / "run"
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "1", "--val", str(v), "--val-pipeline"] + ARGS) == 0
    val = _log(run)[0]["val"]
    assert val["shapes"] == 1 and {"R_o", "pwl_cd", "param_cd", "failures"} <= set(val)


def test_train_user_errors(data, tmp_path, capsys):
    d, _ = data
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "--data", str(empty), "--out", str(tmp_path / "r")] + ARGS) == 2
    assert "no training shapes" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "r")] + ARGS) == 2
    assert main(["train", "--data", str(d), "--out", str(tmp_path / "r"), "--resume"] + ARGS) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["train", "--data", str(d), "--out", str(tmp_path / "r"), "--epochs", "0"] + ARGS) == 2
    assert main(["train", "--data", str(d), "--out", str(tmp_path / "r"), "--backend", "caffe"] + ARGS) == 2
    assert "unknown backend" in capsys.readouterr().err


def test_train_refuses_the_dev_set_as_training_data(abc_dev_dir, tmp_path, capsys):
    assert main(["train", "--data", str(abc_dev_dir), "--out", str(tmp_path / "r"), "--val", "none"] + ARGS) == 2
    assert "validation only" in capsys.readouterr().err
