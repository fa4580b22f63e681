"""`nervecore eval` reporting: instance P/R/F1, medians, --by (meta groups), --worst, stderr progress."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nervecore.cli import main
from nervecore.data import Shape, save_sample
from nervecore.evaluation import ShapeScore, format_worst, group_scores, summarise, worst_shapes
from nervecore.samples import plate_with_hole


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """Three small parts: two built-sample files with a generator family, one dev-layout file without."""
    d = tmp_path_factory.mktemp("shapes")
    for name, family, seed, radius in (("p1", "plate", 3, 0.25), ("p2", "plate", 4, 0.2), ("s1", "slab", 5, 0.15)):
        part = plate_with_hole(n_points=4000, hole_radius=radius, seed=seed)
        if family == "slab":
            part = plate_with_hole(n_points=4000, size=(1.2, 1.0, 0.3), hole_radius=radius, seed=seed)
        save_sample(d / f"{name}.npz", Shape(points=part.points, curves=part.curves, kinds=part.kinds, name=name,
                                             meta={"source": "synthetic", "family": family}))
    part = plate_with_hole(n_points=4000, hole_radius=0.3, seed=6)
    curves = np.stack([c[np.linspace(0, len(c) - 1, 64).round().astype(int)] for c in part.curves])
    np.savez(d / "u1.npz", points=part.points, curves=curves.astype(np.float32),
             curve_type=np.array([2 if k == "line" else 3 for k in part.kinds], np.int8))
    return d


def _table_rows(text, title):
    """Label -> cells of the Markdown table headed by ``title``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {title}"))
    head = [c.strip() for c in lines[start].strip("|").split("|")]
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = dict(zip(head, cells))
    return rows


def test_eval_by_family_and_worst(folder, tmp_path, capsys):
    out = tmp_path / "scores.json"
    assert main(["eval", str(folder), "--gt", "--by", "family", "--worst", "2", "--json", str(out)]) == 0
    captured = capsys.readouterr()
    # progress lines on stderr only; stdout holds the tables
    assert "[1/4]" in captured.err and "[4/4]" in captured.err and "[1/4]" not in captured.out
    rows = _table_rows(captured.out, "GT grid 32^3, by family")
    assert list(rows) == ["plate", "slab", "unknown", "all"]
    assert [rows[k]["shapes"] for k in rows] == ["2", "1", "1", "4"]
    for cells in rows.values():
        assert {"PWL CD", "PWL CD med", "param CD", "param CD med", "inst P", "inst R", "inst F1"} <= set(cells)
    # one shape in a group: its median is its mean
    assert rows["slab"]["PWL CD med"] == rows["slab"]["PWL CD"]
    # GT grids of clean plates: every fitted curve is a GT curve
    assert float(rows["all"]["inst P"]) > 0.9 and float(rows["all"]["inst F1"]) > 0.5
    worst = _table_rows(captured.out, "shape")
    assert len(worst) == 2 and set(worst) <= {"p1", "p2", "s1", "u1"}
    assert [w["family"] for w in worst.values()] == [
        {"p1": "plate", "p2": "plate", "s1": "slab", "u1": "unknown"}[n] for n in worst]
    cds = [float(w["PWL CD"]) for w in worst.values()]
    assert cds == sorted(cds, reverse=True) and all(int(w["curves"]) > 0 for w in worst.values())
    assert all(w["GT curves"] == "14" for w in worst.values())  # 12 box edges + 2 hole circles

    doc = json.loads(out.read_text())
    assert doc["by"] == "family" and set(doc["groups"]) == {"plate", "slab", "unknown"}
    assert doc["match_cd"] == 0.005
    assert doc["summary"]["shapes"] == 4 and "pwl_cd_median" in doc["summary"]
    by_name = {s["name"]: s for s in doc["shapes"]}
    assert by_name["s1"]["meta"]["family"] == "slab" and "family" not in by_name["u1"]["meta"]
    for s in doc["shapes"]:
        assert s["gt_curves"] == 14 and 0 <= s["matches"] <= min(s["curves"], 14)
        assert s["inst_p"] == pytest.approx(s["matches"] / s["curves"])
        assert s["inst_r"] == pytest.approx(s["matches"] / 14)


def test_eval_without_groups_and_option_errors(folder, capsys):
    assert main(["eval", str(folder), "--gt", "--worst", "0", "--match-cd", "0.002"]) == 0
    out = capsys.readouterr().out
    rows = _table_rows(out, "")  # one row, labelled with the setting, under an empty title
    assert list(rows) == ["GT grid 32^3"] and rows["GT grid 32^3"]["shapes"] == "4"
    assert "CD < 0.002" in out and "worst" not in out
    assert main(["eval", str(folder), "--gt", "--worst", "-1"]) == 2
    assert main(["eval", str(folder), "--gt", "--match-cd", "0"]) == 2


def test_group_and_worst_helpers():
    scores = [ShapeScore("a", pwl_cd=0.3, meta={"family": "x"}), ShapeScore("b", pwl_cd=0.1, meta={}),
              ShapeScore("c", failed=True, meta={"family": "x"}), ShapeScore("d", pwl_cd=0.2, meta={"family": "y"})]
    groups = group_scores(scores, "family")
    assert {k: [s.name for s in v] for k, v in groups.items()} == {"unknown": ["b"], "x": ["a", "c"], "y": ["d"]}
    assert [s.name for s in worst_shapes(scores, 5)] == ["a", "d", "b"]  # failures are listed apart
    assert [s.name for s in worst_shapes(scores, 1)] == ["a"]
    summary = summarise(scores)
    assert summary["failures"] == ["c"] and summary["pwl_cd_median"] == pytest.approx(0.2)
    assert summary["pwl_cd"] == pytest.approx(0.2)
    assert format_worst(scores, 2, group="family").splitlines()[2].startswith("| a ")


def test_eval_plot_writes_pictures_with_ground_truth_and_an_index(folder, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "report"
    assert main(["eval", str(folder), "--gt", "--worst", "0", "--plot", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["index.html"] + [f"{n}.{e}" for n in ("p1", "p2", "s1", "u1") for e in ("png", "html")])
    index = (out / "index.html").read_text()
    assert "GT grid 32^3" in index and 'href="p1.html"' in index and 'src="s1.png"' in index
    page = (out / "u1.html").read_text()
    data = json.loads(page.split("const DATA = ", 1)[1].split(";\n", 1)[0])
    assert len(data["gt"]) == 14 and all("distance" in c for c in data["curves"])
    assert "wrote" in capsys.readouterr().err
    # an earlier report is not replaced without --force; a file is no folder
    assert main(["eval", str(folder), "--gt", "--plot", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["eval", str(folder), "--gt", "--plot", str(out), "--force", "-q"]) == 0
    (tmp_path / "f").write_text("x")
    assert main(["eval", str(folder), "--gt", "--plot", str(tmp_path / "f")]) == 2
