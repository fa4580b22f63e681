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
