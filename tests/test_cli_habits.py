"""Command-line habits (the CLI contract): default names that keep the input's extension,
results on stdout and everything else on stderr, -q / -v on every command, --version, meshes
in, scale-free outputs and a one-line error for scales no float grid can represent."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

import nervecore
from nervecore.cli import build_parser, main
from nervecore.commands.extract import output_path
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    pytest.importorskip("torch")
    path = tmp_path_factory.mktemp("w") / "tiny.npz"
    nervecore.create_model("torch", resolution=16, width=8, seed=0).save(path)
    return path


@pytest.fixture(scope="module")
def part():
    return plate_with_hole(n_points=3000, seed=2)


def _subparsers(parser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield path + (name,), child
                yield from _subparsers(child, path + (name,))


def test_every_command_has_quiet_and_verbose():
    commands = list(_subparsers(build_parser()))
    assert {c[0] for c, _ in commands} >= {"demo", "dataset", "train", "extract", "eval"}
    for name, parser in commands:
        opts = parser._option_string_actions
        if any(isinstance(a, argparse._SubParsersAction) for a in parser._actions):
            continue  # a group of actions (dataset): each action has them
        assert {"-q", "--quiet", "-v", "--verbose"} <= set(opts), name


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"nervecore {nervecore.__version__}"


def test_default_output_names_keep_the_input_extension():
    names = {output_path(Path(f"d/part.{ext}"), None, None)[0] for ext in ("ply", "xyz", "npy", "obj")}
    assert names == {Path(f"d/part.{ext}.curves.json") for ext in ("ply", "xyz", "npy", "obj")}
    assert output_path(Path("part.ply"), None, "step") == (Path("part.ply.curves.step"), "step")
    assert output_path(Path("part.ply"), Path("x.stp"), None) == (Path("x.stp"), "step")
    assert output_path(Path("part.ply"), Path("x.igs"), None)[1] == "iges"
    from nervecore.cli import UsageError

    with pytest.raises(UsageError, match="does not end in .step or .stp"):
        output_path(Path("part.ply"), Path("x.json"), "step")


def test_results_on_stdout_the_rest_on_stderr(tmp_path, part, tiny_weights, capsys):
    src = tmp_path / "part.xyz"
    np.savetxt(src, part.points)
    args = ["extract", str(src), "--weights", str(tiny_weights)]
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert out.count("\n") == 1 and out.startswith(f"{src}: 3000 points -> ")  # the result, one line
    assert "wrote" in err and "wrote" not in out
    if "0 curves" in out:  # an untrained network: the warning goes to stderr
        assert "warning: " in err and "no curves found" in err
    assert main(args + ["--force", "-q"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and out.startswith(str(src))
    assert main(args + ["--force", "-v"]) == 0
    err = capsys.readouterr().err
    assert "seconds: import" in err and "load model" in err and "predict" in err
    assert (tmp_path / "part.xyz.curves.json").is_file()


def test_eval_progress_on_stderr_and_quiet(tmp_path, part, capsys):
    from nervecore.data import Shape, save_sample

    d = tmp_path / "shapes"
    save_sample(d / "a.npz", Shape(points=part.points, curves=part.curves, kinds=part.kinds, name="a"))
    assert main(["eval", str(d), "--gt", "--worst", "0"]) == 0
    out, err = capsys.readouterr()
    assert "[1/1]" in err and "[1/1]" not in out and "GT grid 32^3" in out
    assert main(["eval", str(d), "--gt", "--worst", "0", "-q"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "GT grid 32^3" in out


def _box_ply(path, binary=False):
    v = np.array([[x, y, z] for x in (0, 2.0) for y in (0, 1.0) for z in (0, 0.5)])
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "element vertex 8",
            "property float x", "property float y", "property float z", "element face 6",
            "property list uchar int vertex_indices", "end_header"]
    if binary:
        body = v.astype("<f4").tobytes() + b"".join(bytes([4]) + np.array(q, "<i4").tobytes() for q in quads)
    else:
        body = ("\n".join(" ".join(map(str, r)) for r in v.tolist()) + "\n"
                + "\n".join("4 " + " ".join(map(str, q)) for q in quads) + "\n").encode()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)
    return path


@pytest.mark.parametrize("binary", [False, True])
def test_a_mesh_is_sampled_and_said_so(tmp_path, tiny_weights, capsys, binary):
    src = _box_ply(tmp_path / "box.ply", binary)
    assert main(["extract", str(src), "--weights", str(tiny_weights), "--mesh-points", "4000"]) == 0
    out, err = capsys.readouterr()
    assert "a mesh of 8 vertices and 12 triangles; sampled 4000 points of its surface (area-weighted)" in err
    assert "4000 points" in out
    from nervecore.data import read_points

    pts = read_points(src, n_points=5000)
    assert len(pts) == 5000 and pts.min(0).tolist() == pytest.approx([0, 0, 0], abs=0.02)
    on_face = np.isclose(pts, 0, atol=1e-6) | np.isclose(pts, [2.0, 1.0, 0.5], atol=1e-6)
    assert on_face.any(axis=1).all()  # every sample on the box's surface
    # area-weighted: the two 2 x 1 faces hold 2 / 7 of the area each
    top = np.isclose(pts[:, 2], 0.5, atol=1e-6).mean()
    assert abs(top - 2 / 7) < 0.03
    assert len(read_points(src, mesh="vertices", min_points=1)) == 8


def test_stl_and_off_through_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    from nervecore.data import read_points

    box = trimesh.creation.box(extents=(2, 1, 0.5))
    for ext in ("stl", "off"):
        box.export(tmp_path / f"b.{ext}")
        msgs = []
        pts = read_points(tmp_path / f"b.{ext}", n_points=3000, report=msgs.append)
        assert pts.shape == (3000, 3) and np.abs(pts).max(0) == pytest.approx([1, 0.5, 0.25])
        assert "12 triangles" in msgs[0]
    (tmp_path / "bad.stl").write_bytes(b"\x00" * 10)
    with pytest.raises(ValueError, match="bad.stl"):
        read_points(tmp_path / "bad.stl")


@pytest.mark.parametrize("scale, offset, match", [
    (1e300, 0.0, "beyond what the grid"), (1e-300, 0.0, "below what the grid"),
    (1e-6, 1e9, "too small for float64"), (0.0, 1.0, "the same point"),
])
def test_scales_no_grid_can_represent_get_one_line(tmp_path, part, tiny_weights, capsys, scale, offset, match):
    src = tmp_path / "p.npy"
    np.save(src, part.points.astype(np.float64) * scale + offset)
    assert main(["extract", str(src), "--weights", str(tiny_weights)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err and str(src) in err
    assert not list(tmp_path.glob("*.curves.*"))


def test_options_that_do_not_fit_the_format(tmp_path, part, tiny_weights, capsys):
    src = tmp_path / "p.xyz"
    np.savetxt(src, part.points)
    base = ["extract", str(src), "--weights", str(tiny_weights)]
    for extra, msg in ((["--units", "mm"], "--units labels STEP"), (["--binary"], "--binary is for PLY"),
                       (["--format", "obj", "--no-samples"], "--no-samples"), (["--spacing", "0"], "--spacing")):
        assert main(base + extra) == 2 and msg in capsys.readouterr().err
    assert main(base + ["--format", "ply", "--binary"]) == 0
    assert b"binary_little_endian" in (tmp_path / "p.xyz.curves.ply").read_bytes()[:60]
    assert main(base + ["--no-samples", "--spacing", "0.01"]) == 0
    doc = json.loads((tmp_path / "p.xyz.curves.json").read_text())
    assert doc["spacing"] is None and all("points" not in c for c in doc["curves"])


def test_step_from_the_command_line(tmp_path, part, capsys):
    pytest.importorskip("OCP")
    src = tmp_path / "p.xyz"
    np.savetxt(src, part.points)
    pytest.importorskip("torch")
    assert main(["extract", str(src), "-o", str(tmp_path / "p.step"), "--units", "m"]) == 0  # the packaged model
    text = (tmp_path / "p.step").read_text()
    assert text.startswith("ISO-10303-21") and "SI_UNIT($,.METRE.)" in text
    assert capsys.readouterr().out.count("\n") == 1  # OpenCascade's chatter stays off stdout


@pytest.mark.parametrize("fmt", ["json", "ply"])
def test_a_32768_point_part_gives_small_outputs_in_any_unit(tmp_path, fmt):
    """The packaged model on the 32768-point example part in micrometres to kilometres-in-mm:
    the same curves, and files of the same size under 1 MB."""
    pytest.importorskip("torch")
    from nervecore.data import write_points

    part = plate_with_hole(n_points=32768)
    sizes, kinds = [], []
    for s in (1e-6, 1.0, 1e3, 1e6):
        src = write_points(tmp_path / f"p{s:g}.npy", part.points.astype(np.float64) * s)
        out = tmp_path / f"p{s:g}.{fmt}"
        assert main(["extract", str(src), "-o", str(out), "-q"]) == 0
        curves, _ = nervecore.io.load_curves(out)
        sizes.append(out.stat().st_size)
        kinds.append(len(curves))
    assert max(sizes) < 1_000_000
    assert len(set(kinds)) == 1 and kinds[0] >= 10
    assert max(sizes) / min(sizes) < 1.3
