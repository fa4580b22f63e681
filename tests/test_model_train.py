"""``nervecore train`` end to end on a tiny data set (torch backend)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from nervecore.cli import main  # noqa: E402
from nervecore.network import load_model, read_weights  # noqa: E402
from .shapes import box_shape  # noqa: E402


def _box(n, seed, size):
    """(n, 3) float32 box surface points and its 12 edges, (12, 64, 3) float32."""
    box = box_shape(n, seed, size, samples=64)
    return box.points.astype(np.float32), np.stack(box.curves).astype(np.float32)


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
    assert {p.name for p in run.iterdir()} == {"config.json", "checkpoint.npz", "model.npz", "log.jsonl", "curves.png"}
    assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # losses and validation per epoch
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


def test_resume_keeps_the_runs_validation_choice(data, tmp_path, capsys):
    d, v = data
    quiet = tmp_path / "quiet"  # started with --val none: a resume without --val does not validate
    assert main(["train", "--data", str(d), "--out", str(quiet), "--epochs", "1", "--val", "none"] + ARGS) == 0
    assert main(["train", "--data", str(d), "--out", str(quiet), "--epochs", "2", "--resume"] + ARGS) == 0
    assert ["val" in r for r in _log(quiet)] == [False, False]
    own = tmp_path / "own"  # started with --val DIR: a resume without --val validates on DIR again
    assert main(["train", "--data", str(d), "--out", str(own), "--epochs", "1", "--val", str(v)] + ARGS) == 0
    assert main(["train", "--data", str(d), "--out", str(own), "--epochs", "2", "--resume"] + ARGS) == 0
    assert [r["val"]["shapes"] for r in _log(own)] == [1, 1]
    # An explicit --val wins over the run's choice.
    assert main(["train", "--data", str(d), "--out", str(own), "--epochs", "3", "--resume", "--val", "none"] + ARGS) == 0
    assert "val" not in _log(own)[-1]
    # The run's directory is gone (another machine): the resume says so and goes on without validation.
    capsys.readouterr()
    for f in v.iterdir():
        f.unlink()
    v.rmdir()
    assert main(["train", "--data", str(d), "--out", str(own), "--epochs", "4", "--resume"] + ARGS) == 0
    assert "not here" in capsys.readouterr().err and "val" not in _log(own)[-1]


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


def test_mid_epoch_checkpoints_resume_the_same_run(data, tmp_path, monkeypatch):
    """A run interrupted after a mid-epoch checkpoint and resumed ends with the weights and
    the weight average of the same run done in one go (same shuffled epoch, same draws)."""
    import nervecore.network as model_module

    d, _ = data  # 3 shapes: 3 steps an epoch, a checkpoint after step 2 of each
    opts = ["--val", "none", "--checkpoint-every", "2", "--ema", "0.9", "--augment", "symmetry,scan"] + ARGS
    straight, run = tmp_path / "straight", tmp_path / "run"
    assert main(["train", "--data", str(d), "--out", str(straight), "--epochs", "2"] + opts) == 0

    real_fit, calls = model_module.Model.fit, []

    def interrupted_fit(self, *a, **k):
        progress = k["progress"]

        def wrapped(step, total, parts):
            progress(step, total, parts)  # writes the step-2 checkpoint
            calls.append(step)
            if len(calls) == 5:  # epoch 2, step 2
                raise KeyboardInterrupt

        k["progress"] = wrapped
        return real_fit(self, *a, **k)

    monkeypatch.setattr(model_module.Model, "fit", interrupted_fit)
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2"] + opts) == 130
    monkeypatch.setattr(model_module.Model, "fit", real_fit)
    _, _, opt, extra = read_weights(run / "checkpoint.npz")
    assert extra["epochs_trained"] == 1 and extra["epoch_step"] == 2 and extra["steps_trained"] == 5
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2", "--resume"] + ARGS) == 0
    assert read_weights(run / "checkpoint.npz")[3]["steps_trained"] == 6
    for name in ("model.npz", "ema.npz"):
        a, b = read_weights(run / name)[1], read_weights(straight / name)[1]
        assert all(np.allclose(a[n], b[n], atol=1e-6) for n in a), name
    w, e = read_weights(run / "model.npz")[1], read_weights(run / "ema.npz")[1]
    assert not all(np.allclose(w[n], e[n]) for n in w)  # the average is not the last weights


def test_init_starts_a_new_run_from_weights(data, tmp_path, capsys):
    d, _ = data
    first = tmp_path / "first"
    assert main(["train", "--data", str(d), "--out", str(first), "--epochs", "1", "--val", "none"] + ARGS) == 0
    ft = tmp_path / "ft"
    assert main(["train", "--data", str(d), "--out", str(ft), "--epochs", "1", "--val", "none", "--init",
                 str(first / "model.npz"), "--lr", "1e-4", "--quiet"]) == 0
    cfg, w, _, extra = read_weights(ft / "checkpoint.npz")
    assert cfg.width == 8 and cfg.resolution == 16 and cfg.learning_rate == 1e-4
    assert extra["steps_trained"] == 3 and extra["epochs_trained"] == 1  # counters start again
    assert json.loads((ft / "config.json").read_text())["init"] == str(first / "model.npz")
    w0 = read_weights(first / "model.npz")[1]
    assert not all(np.allclose(w[n], w0[n]) for n in w)  # it trained on from there
    assert main(["train", "--data", str(d), "--out", str(tmp_path / "x"), "--init", str(first / "model.npz"),
                 "--width", "4", "--quiet"]) == 2
    assert "--init: options differ" in capsys.readouterr().err
    # Another resolution is allowed: the same layers on finer (or coarser) cubes.
    fine = tmp_path / "fine"
    assert main(["train", "--data", str(d), "--out", str(fine), "--epochs", "1", "--val", "none", "--init",
                 str(first / "model.npz"), "--resolution", "8", "--quiet"]) == 0
    cfg8, w8, _, _ = read_weights(fine / "checkpoint.npz")
    assert cfg8.resolution == 8 and cfg8.width == 8
    assert {n: w8[n].shape for n in w8} == {n: w0[n].shape for n in w0}
    # A larger width widens the weights (the same function before the first step) and trains on.
    wide = tmp_path / "wide"
    assert main(["train", "--data", str(d), "--out", str(wide), "--epochs", "1", "--val", "none", "--init",
                 str(first / "model.npz"), "--width", "12", "--quiet"]) == 0
    cfg12, w12, _, _ = read_weights(wide / "checkpoint.npz")
    assert cfg12.width == 12 and w12["encoder0.conv0.weight"].shape == (3, 3, 3, 12, 12)
    assert json.loads((wide / "config.json").read_text())["model"]["width"] == 12
    # --crease-features adds the two surface-variation channels as zero rows of the first point
    # layer, then trains them; a resumed run keeps them.
    crease = tmp_path / "crease"
    assert main(["train", "--data", str(d), "--out", str(crease), "--epochs", "1", "--val", "none", "--init",
                 str(first / "model.npz"), "--crease-features", "--quiet"]) == 0
    cfg_c, w_c, _, _ = read_weights(crease / "checkpoint.npz")
    assert cfg_c.crease_features and w_c["encoder0.point0.weight"].shape == (8, 8)
    assert np.abs(w_c["encoder0.point0.weight"][6:]).max() > 0  # the new rows moved from zero
    assert main(["train", "--data", str(d), "--out", str(crease), "--epochs", "2", "--val", "none", "--resume",
                 "--quiet"]) == 0
    assert read_weights(crease / "checkpoint.npz")[0].crease_features


def test_augment_lists(data, tmp_path, capsys):
    d, _ = data
    with pytest.raises(SystemExit) as exc:  # argparse: a usage error, exit code 2
        main(["train", "--data", str(d), "--out", str(tmp_path / "r"), "--augment", "scan,rotate"] + ARGS)
    assert exc.value.code == 2 and "unknown augmentation rotate" in capsys.readouterr().err
    run = tmp_path / "sym"
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "1", "--val", "none",
                 "--augment", "symmetry"] + ARGS) == 0
    assert json.loads((run / "config.json").read_text())["augment"] == "symmetry"


def test_max_minutes_stretches_resume_the_same_run(data, tmp_path, capsys):
    """A run trained in stretches that each stop after their first step (--max-minutes spent at
    once) ends with the weights, weight average and epoch losses of the run done in one go; each
    stop leaves a checkpoint, model.npz and a partial log row, exits 0 and says how to resume."""
    d, _ = data  # 3 shapes, 2 epochs: 6 steps
    opts = ["--val", "none", "--checkpoint-every", "2", "--ema", "0.9", "--augment", "symmetry,scan"] + ARGS
    straight, run = tmp_path / "straight", tmp_path / "run"
    assert main(["train", "--data", str(d), "--out", str(straight), "--epochs", "2"] + opts) == 0
    capsys.readouterr()
    calls = 0
    while calls < 10:
        resume = ["--resume"] if calls else []
        assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2", "--max-minutes", "1e-9"]
                    + resume + opts) == 0
        calls += 1
        io = capsys.readouterr()
        assert io.out.strip() == str(run / "model.npz")
        if read_weights(run / "checkpoint.npz")[3]["steps_trained"] == 6:
            break
        assert "--resume" in io.err and "stopped" in io.err and len(io.err.strip().splitlines()) == 1
        assert {"checkpoint.npz", "model.npz", "ema.npz", "log.jsonl"} <= {p.name for p in run.iterdir()}
    assert calls == 6  # one step per stretch
    for name in ("model.npz", "ema.npz"):
        a, b = read_weights(run / name)[1], read_weights(straight / name)[1]
        assert all(np.allclose(a[n], b[n], atol=1e-6) for n in a), name
    rows, whole = _log(run), _log(straight)
    partial = [r for r in rows if r.get("partial")]
    assert [(r["epoch"], r["epoch_step"], r["mean_steps"]) for r in partial] == [(1, 1, 1), (1, 2, 2), (2, 1, 1), (2, 2, 2)]
    assert all("val" not in r for r in partial)
    done = [r for r in rows if not r.get("partial")]
    assert [r["epoch"] for r in done] == [1, 2] and all(r["mean_steps"] == 3 for r in done)
    for mine, theirs in zip(done, whole):  # the epoch's mean losses over all its stretches
        assert all(np.isclose(mine[k], theirs[k], rtol=1e-5) for k in ("loss", "occupancy", "orientation", "point"))
    assert main(["train", "--data", str(d), "--out", str(run), "--epochs", "2", "--resume", "--max-minutes", "0"]
                + ARGS) == 2


def test_device_option(data, tmp_path, capsys):
    import torch

    d, _ = data
    base = ["train", "--data", str(d), "--epochs", "1", "--val", "none"] + ARGS
    assert main(base + ["--out", str(tmp_path / "cpu"), "--device", "cpu"]) == 0
    assert read_weights(tmp_path / "cpu" / "checkpoint.npz")[3]["steps_trained"] == 3
    capsys.readouterr()
    assert main(base + ["--out", str(tmp_path / "x"), "--device", "tpu"]) == 2
    assert "cpu, cuda or cuda:N" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "x"), "--device", "cuda", "--backend", "jax"]) == 2
    assert "torch backend" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(base + ["--out", str(tmp_path / "x"), "--device", "cuda"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "CUDA is not available" in err
        assert not (tmp_path / "x").exists()  # refused before any work


def test_ema_is_the_exponential_average_of_the_step_weights():
    """``fit(ema_decay=d)``: the average starts at the first step's weights, then
    ema <- d * ema + (1 - d) * weights after every step."""
    from types import SimpleNamespace

    from nervecore.network import create_model

    samples = [SimpleNamespace(points=p, curves=list(c)) for p, c in (_box(800, s, (1.0 + 0.2 * s, 1.0, 0.7)) for s in range(3))]
    model = create_model("torch", resolution=16, width=8, seed=0)
    seen = []
    model.fit(samples, epochs=1, ema_decay=0.5, progress=lambda *a: seen.append(model.get_weights()))
    expect = seen[0]
    for w in seen[1:]:
        expect = {n: 0.5 * expect[n] + 0.5 * w[n] for n in w}
    assert all(np.allclose(model.ema[n], expect[n], atol=1e-6) for n in expect)
    assert not all(np.allclose(model.ema[n], seen[-1][n]) for n in expect)
