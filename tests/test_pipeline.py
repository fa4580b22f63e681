"""The end-to-end pipeline, the evaluation protocol and the `extract` / `eval` commands."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import nervecore
from nervecore.cli import main
from nervecore.evaluation import evaluate, gt_predictor, perturb, summarise
from nervecore.metrics import curve_distances, resample_curves
from nervecore.pipeline import from_grid
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def part():
    return plate_with_hole(n_points=6000, seed=3)


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    """An untrained small torch network saved to a file (the plumbing, not the accuracy)."""
    pytest.importorskip("torch")
    path = tmp_path_factory.mktemp("w") / "tiny.npz"
    nervecore.create_model("torch", resolution=16, width=8, seed=0).save(path)
    return path


def test_from_grid_maps_everything_back_to_the_input_frame(part):
    # A part far from the origin at a large scale: outputs must come back in that frame.
    points = part.points * 40.0 + np.array([100.0, -20.0, 5.0])
    curves = [c * 40.0 + np.array([100.0, -20.0, 5.0]) for c in part.curves]
    grid = gt_predictor(32)(points, curves)
    assert not grid.transform.is_identity
    result = from_grid(grid)
    gt = resample_curves(curves, 0.01 * 40)
    _, hd_pwl = curve_distances(result.pwl.sample(0.4), gt)
    from nervecore.evaluation import curve_points

    _, hd_curves = curve_distances(curve_points(result.curves, 0.4), gt)
    l_input = grid.cube_size / grid.transform.scale
    assert hd_pwl < l_input and hd_curves < l_input
    assert {c.kind for c in result.curves} <= {"line", "circle", "arc", "bspline"}
    assert set(result.timings) == {"to_pwl", "refine", "extract_curves"}


def test_extract_with_a_model(part, tiny_weights):
    model = nervecore.load_model("torch", tiny_weights)
    result = nervecore.extract(part.points, model=model)
    assert result.grid.resolution == 16 and result.grid.occupancy_prob is not None
    if result.pwl.num_vertices:  # an untrained net may predict nothing; if it does, in the input frame
        lo, hi = part.points.min(0), part.points.max(0)
        pad = 2 * result.grid.cube_size / result.grid.transform.scale
        assert np.all(result.pwl.vertices >= lo - pad) and np.all(result.pwl.vertices <= hi + pad)
    with pytest.raises(ValueError):
        nervecore.extract(np.full((100, 3), np.nan), model=model)


def test_teacher_forced_grid_scores_every_gt_cube(part, tiny_weights):
    from nervecore.evaluation import evaluate_shape, network_predictor, teacher_forced_grid

    model = nervecore.load_model("torch", tiny_weights)
    tf = teacher_forced_grid(model, part.points, part.curves)
    gt = gt_predictor(16)(part.points, part.curves)
    assert np.array_equal(tf.occupancy, gt.occupancy) and tf.transform == gt.transform
    local = tf.grid_to_local(tf.occupied_points(), tf.occupied_indices())
    assert np.abs(local).max() <= 1 + 1e-9
    score = evaluate_shape("plate", part.points, part.curves, network_predictor(model),
                           teacher_forced=lambda p, c: teacher_forced_grid(model, p, c))
    assert np.isfinite(score.C_e) and np.isfinite(score.D_p)


def test_perturb_keeps_counts_and_scales_noise(part):
    pts = perturb(part.points, 32, noise=0.0, n_points=1000, seed=1)
    assert len(pts) == 1000 and np.all(np.isin(pts[:, 0], part.points[:, 0]))
    noisy = perturb(part.points, 32, noise=0.5, seed=1)
    sigma = np.std(noisy - part.points)
    l_input = (2 / 32) / nervecore.normalization_for(part.points).scale
    assert 0.4 * l_input < sigma < 0.6 * l_input


def test_evaluate_on_gt_grids_scores_well(part):
    shape = dataclasses.make_dataclass("S", ["name", "points", "curves"])("plate", part.points, part.curves)
    summary = summarise(evaluate([shape], gt_predictor(32)))
    assert summary["failures"] == []
    assert summary["R_o"] == summary["P_o"] == summary["C_e"] == 1.0
    assert summary["pwl_hd"] < 0.05 and summary["param_hd"] < 0.05


def test_pwl_scores_resample_edges_only(part):
    """The protocol resamples each PWL edge: a stray isolated cube (no edge) is no curve and
    must not move the PWL scores; a grid of isolated cubes alone is a failure."""
    from nervecore.evaluation import evaluate_shape

    clean = gt_predictor(32)
    base = evaluate_shape("plate", part.points, part.curves, clean)

    def with_stray(points, curves):
        grid = clean(points, curves)
        free = np.argwhere(~grid.occupancy & ~np.roll(grid.occupancy, 1, 0) & ~np.roll(grid.occupancy, -1, 0))
        cube = tuple(free[len(free) // 2])
        grid.occupancy[cube] = True
        grid.points[cube] = (np.asarray(cube) + 0.5) * (2.0 / 32) - 1.0
        return grid

    stray = evaluate_shape("plate", part.points, part.curves, with_stray)
    assert not stray.failed
    assert stray.pwl_cd == pytest.approx(base.pwl_cd, rel=1e-12)
    assert stray.pwl_hd == pytest.approx(base.pwl_hd, rel=1e-12)

    def isolated_only(points, curves):
        grid = clean(points, curves)
        grid.orientation[:] = False
        return grid

    lone = evaluate_shape("plate", part.points, part.curves, isolated_only)
    assert lone.failed and lone.error == "no output"


def _write_dev_layout(path, part):
    """A shape file in the ABC dev set's layout (points, curves (C, 64, 3), curve_type)."""
    curves = np.stack([c[np.linspace(0, len(c) - 1, 64).round().astype(int)] for c in part.curves])
    codes = np.array([2 if k == "line" else 3 for k in part.kinds], np.int8)
    np.savez(path, points=part.points, curves=curves.astype(np.float32), curve_type=codes)


def test_eval_command_on_gt_grids(tmp_path, part, capsys):
    data = tmp_path / "shapes"
    data.mkdir()
    _write_dev_layout(data / "a.npz", part)
    _write_dev_layout(data / "b.npz", plate_with_hole(n_points=5000, hole_radius=0.2, seed=5))
    out = tmp_path / "scores.json"
    assert main(["eval", str(data), "--gt", "--resolution", "32", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "GT grid 32^3" in text and "PWL HD" in text
    doc = json.loads(out.read_text())
    assert doc["summary"]["shapes"] == 2 and not doc["summary"]["failures"]
    assert main(["eval", str(data), "--gt", "--points", "2000", "--noise", "0.25"]) == 0
    assert main(["eval", str(tmp_path / "missing")]) == 2
    assert main(["eval", str(data), "--noise", "-1"]) == 2


def test_extract_command(tmp_path, part, tiny_weights, capsys):
    pytest.importorskip("matplotlib")
    src = tmp_path / "part.xyz"
    np.savetxt(src, part.points)
    before = src.read_bytes()
    out = tmp_path / "part.json"
    args = ["extract", str(src), "-o", str(out), "--weights", str(tiny_weights)]
    assert main(args + ["--plot", str(tmp_path / "part.html")]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "nervecore.curves" and "curves" in doc
    assert (tmp_path / "part.html").is_file()
    assert src.read_bytes() == before  # the input is never touched
    err = capsys.readouterr().err
    # errors: one line, exit code 2
    assert main(args) == 2 and "exists" in capsys.readouterr().err  # no silent overwrite
    assert main(args + ["--force"]) == 0
    assert main(["extract", str(src), "-o", str(src), "--weights", str(tiny_weights)]) == 2
    assert "refusing to overwrite the input" in capsys.readouterr().err
    assert main(["extract", str(src), "-o", str(tmp_path / "x.json"), "--format", "obj"]) == 2
    assert main(["extract", str(tmp_path / "nope.ply"), "-o", str(tmp_path / "y.json")]) == 2
    assert main(["extract", str(src), "-o", str(tmp_path / "r.json"), "--weights", str(tiny_weights),
                 "--resolution", "32"]) == 2
    assert "resolution 16" in capsys.readouterr().err
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3\n4 5 nan\n" * 50)
    assert main(["extract", str(bad), "-o", str(tmp_path / "z.json"), "--weights", str(tiny_weights)]) == 2
    few = tmp_path / "few.xyz"
    np.savetxt(few, part.points[:10])
    assert main(["extract", str(few), "-o", str(tmp_path / "f.json"), "--weights", str(tiny_weights)]) == 2
    assert "need at least 64" in capsys.readouterr().err
    junk = tmp_path / "junk.ply"
    junk.write_text("garbage")
    assert main(["extract", str(junk), "-o", str(tmp_path / "g.json"), "--weights", str(tiny_weights)]) == 2
    assert "not a PLY file" in capsys.readouterr().err
    assert main(["extract", str(src), "-o", str(tmp_path / "h.json"), "--backend", "nope"]) == 2
    assert "unknown backend" in capsys.readouterr().err
    assert main(["extract", str(src), "--weights", str(tiny_weights), "--format", "obj"]) == 0
    assert (tmp_path / "part.xyz.curves.obj").is_file()  # the default name keeps the input's extension
    del err
