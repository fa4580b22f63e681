"""Pictures: the PNG figure and the self-contained HTML viewer (rendered in headless Chromium
when it is installed)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import nervecore
from nervecore.metrics import resample
from nervecore.plot import save_plot
from nervecore.samples import plate_with_hole


class _Polyline:
    """A minimal curve: what the plots need is ``kind``, ``length`` and ``sample(n)``."""

    def __init__(self, points, kind):
        self.points, self.kind = points, kind
        self.length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())

    def sample(self, n):
        return resample(self.points, self.length / (n - 1))


@pytest.fixture(scope="module")
def result():
    part = plate_with_hole(n_points=4000)
    norm = nervecore.normalization_for(part.points)
    grid = nervecore.encode([norm.to_grid(c) for c in part.curves], 32)
    pwl = nervecore.to_pwl(grid)
    pwl = nervecore.PWL(norm.to_input(pwl.vertices), pwl.edges)
    return part.points, pwl, [_Polyline(c, k) for c, k in zip(part.curves, part.kinds)]


def test_png(tmp_path, result):
    pytest.importorskip("matplotlib")
    points, pwl, curves = result
    out = save_plot(tmp_path / "r.png", points, pwl, curves)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out.stat().st_mode & 0o777) != 0o600  # normal permissions, not mkstemp's


def test_html_is_self_contained(tmp_path, result):
    points, pwl, curves = result
    out = save_plot(tmp_path / "r.html", points, pwl, curves, title="plate <demo>")
    html = out.read_text()
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", html)  # nothing fetched from a network
    assert "plate &lt;demo&gt;" in html
    data = json.loads(re.search(r"const DATA = (\{.*?\});\n", html).group(1))
    assert len(data["curves"]) == 14 and {c["kind"] for c in data["curves"]} == {"line", "circle"}
    assert len(data["junctions"]) == 8  # the plate's corners
    assert data["pwl"]["edges"] and data["points"]


def test_bad_extension(tmp_path):
    with pytest.raises(ValueError, match="png or .html"):
        save_plot(tmp_path / "r.pdf")


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_html_renders_in_headless_chromium(tmp_path, result):
    points, pwl, curves = result
    page = save_plot(tmp_path / "r.html", points, pwl, curves)
    shot = tmp_path / "shot.png"
    subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600", f"--screenshot={shot}",
         page.as_uri()],
        check=True, capture_output=True, timeout=120,
    )
    from PIL import Image  # matplotlib depends on pillow

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    # the curves were drawn: line blue and circle orange pixels are on the page
    blue = np.all(np.abs(img - [0x1F, 0x77, 0xB4]) < 40, axis=2).sum()
    orange = np.all(np.abs(img - [0xFF, 0x7F, 0x0E]) < 40, axis=2).sum()
    assert blue > 500 and orange > 100


# ---------------------------------------------------------------------- ground truth in the pictures
GT_RGB = (0x00, 0xB8, 0xD4)
PRED_RGB = [(0x1A, 0x96, 0x41), (0xF2, 0x9E, 0x00), (0xC5, 0x1B, 0x8A)]


def _pixels(png, rgb, tol=40):
    from PIL import Image  # matplotlib depends on pillow

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return int(np.all(np.abs(img - list(rgb)) < tol, axis=2).sum())


def _prediction_pixels(png):
    return sum(_pixels(png, c) for c in PRED_RGB)


@pytest.fixture(scope="module")
def with_gt(result):
    """The plate's predicted curves shifted in places, and its true curves as the ground truth."""
    points, pwl, curves = result
    gt = [c.points for c in curves]
    moved = [_Polyline(c.points + (0.05 if i % 5 == 0 else 0.0), c.kind) for i, c in enumerate(curves)]
    return points, pwl, moved, gt


def test_distance_colours(with_gt):
    from nervecore.plot import distance_colors

    _, _, moved, gt = with_gt
    samples = [m.sample(50) for m in moved]
    codes = distance_colors(samples, gt, size=2.0)
    for i, code in enumerate(codes):
        assert len(code) == 49
        assert (code >= 1).all() if i % 5 == 0 else (code == 0).all()  # 0.05 off: beyond 0.5% of 2


def test_html_with_ground_truth(tmp_path, with_gt):
    points, pwl, moved, gt = with_gt
    html = save_plot(tmp_path / "g.html", points, pwl, moved, title="x</script><b>", gt=gt).read_text()
    data = json.loads(re.search(r"const DATA = (\{.*?\});\n", html).group(1))
    assert len(data["gt"]) == 14 and all(len(c["distance"]) == len(c["points"]) - 1 for c in data["curves"])
    assert html.count("</script>") == 1  # the title cannot end the script early
    assert data["title"] == "x</script><b>"


def test_png_shows_points_ground_truth_and_distances(tmp_path, with_gt):
    pytest.importorskip("matplotlib")
    points, pwl, moved, gt = with_gt
    png = save_plot(tmp_path / "g.png", points, pwl, moved, gt=gt)
    assert _pixels(png, GT_RGB) > 2000 and _prediction_pixels(png) > 2000
    assert _pixels(png, (0x8A, 0x8A, 0x8A), tol=30) > 1500  # the points are clearly visible
    plain = save_plot(tmp_path / "p.png", points, pwl, moved)
    assert _pixels(plain, GT_RGB) < 50  # no ground truth, no GT colour


def test_training_curves_png(tmp_path):
    pytest.importorskip("matplotlib")
    from nervecore.plot import plot_training

    log = tmp_path / "log.jsonl"
    rows = [{"epoch": e, "loss": 2.0 / e, "occupancy": 1.0 / e, "point": 0.5 / e,
             "val": {"R_o": 0.5 + 0.1 * e, "P_o": 0.8, "C_e": 0.7, "CD": 0.01 / e, "HD": 0.2 / e}} for e in (1, 2, 3)]
    log.write_text("\n".join(json.dumps(r) for r in rows) + "\n{cut by a kill")
    out = plot_training(log, tmp_path / "curves.png")
    from PIL import Image

    img = Image.open(out)
    assert img.size[0] > 2.5 * img.size[1]  # three panels side by side: losses, rates, distances
    log.write_text(json.dumps({"epoch": 1, "loss": 1.0}) + "\n")  # no validation: one panel
    assert Image.open(plot_training(log, tmp_path / "c1.png")).size[0] < 1.5 * Image.open(out).size[1]


def _screenshot(page, tmp_path, name):
    shot = tmp_path / f"{name}.png"
    subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600", f"--screenshot={shot}",
         page.as_uri()],
        check=True, capture_output=True, timeout=120,
    )
    return shot


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_ground_truth_and_prediction_render_in_headless_chromium(tmp_path, with_gt):
    points, pwl, moved, gt = with_gt
    shot = _screenshot(save_plot(tmp_path / "g.html", points, pwl, moved, gt=gt), tmp_path, "g")
    gt_px, pred_px = _pixels(shot, GT_RGB), _prediction_pixels(shot)
    assert gt_px > 500 and pred_px > 500, (gt_px, pred_px)
    # the same count on a page with nothing drawn fails: the check can tell a blank page
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body></body></html>")
    shot = _screenshot(blank, tmp_path, "blank")
    assert _pixels(shot, GT_RGB) < 500 and _prediction_pixels(shot) < 500
    # and so does a viewer page whose layers are empty (legend swatches only)
    empty = _screenshot(save_plot(tmp_path / "e.html", None, None, [], gt=[]), tmp_path, "e")
    assert _pixels(empty, GT_RGB) < 500 and _prediction_pixels(empty) < 500
