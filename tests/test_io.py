"""Atomic writes: an existing file survives a failed write; permissions are normal."""

from __future__ import annotations

import pytest

from nervecore.io import atomic_write


def test_failed_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("original")
    with pytest.raises(RuntimeError):
        with atomic_write(target) as fh:
            fh.write("half")
            raise RuntimeError("crash in the middle")
    assert target.read_text() == "original"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temporary left behind


def test_write_replaces_and_keeps_mode(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("x")
    target.chmod(0o640)
    with atomic_write(target) as fh:
        fh.write("new")
    assert target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o640
    with atomic_write(tmp_path / "sub" / "b.bin", "wb") as fh:
        fh.write(b"\x00")
    assert (tmp_path / "sub" / "b.bin").read_bytes() == b"\x00"
    with pytest.raises(ValueError, match="write mode"):
        with atomic_write(target, "r"):
            pass
