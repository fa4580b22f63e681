"""The sdist carries what its tests need, and the metadata says what the package is."""

from __future__ import annotations

import subprocess
import sys
import tarfile

import pytest

from .conftest import REPO


def test_sdist_carries_the_tests_and_what_they_load(tmp_path):
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("not a source tree")
    code = "import sys; from setuptools import build_meta as b; print(b.build_sdist(sys.argv[1]))"
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=REPO, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    name = out.stdout.strip().splitlines()[-1]
    with tarfile.open(tmp_path / name) as tar:
        members = {m.split("/", 1)[1] for m in tar.getnames() if "/" in m}
        meta = tar.extractfile(f"{name[:-len('.tar.gz')]}/PKG-INFO").read().decode()
    need = {"tests/__init__.py", "tests/conftest.py", "tests/shapes.py", "tests/strategies.py", "constraints.txt",
            "benchmarks/postprocess.py", "benchmarks/confidence.py", "nervecore/curves.schema.json",
            "nervecore/py.typed", "nervecore/weights/default-r32.npz", "LICENSE", "README.md", "docs/result.png"}
    assert need <= members, sorted(need - members)
    tests = {m for m in members if m.startswith("tests/test_") and m.endswith(".py")}
    assert tests == {str(p.relative_to(REPO)) for p in (REPO / "tests").glob("test_*.py")}
    assert "Project-URL: " in meta and "Classifier: Programming Language :: Python :: 3" in meta
    assert "Author: " in meta and "License-Expression: MIT" in meta
