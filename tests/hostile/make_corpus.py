"""Write the hostile-input corpus: small bad point-cloud files, each with the message that
``nervecore extract`` must answer it with (one line, exit code 2, the file named).

    python tests/hostile/make_corpus.py [DIR]     (default: tests/hostile/files)

Writes ``DIR/expected.json`` ({file name: expected message fragment}); the files are tiny and
deterministic, so the committed copy is what this script writes. ``tests/test_hostile.py`` runs
the CLI on every file (and checks that the committed corpus is up to date).
"""

from __future__ import annotations

import io
import json
import sys
import zipfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _cloud(n: int = 200, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)).round(4)


def _ply_ascii(pts: np.ndarray, count: str | None = None, extra_header: str = "") -> bytes:
    head = (f"ply\nformat ascii 1.0\nelement vertex {count if count is not None else len(pts)}\n"
            f"property float x\nproperty float y\nproperty float z\n{extra_header}end_header\n")
    return head.encode() + "".join(f"{x} {y} {z}\n" for x, y, z in pts).encode()


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def _npz_with(members: dict) -> bytes:
    """A zip of raw .npy member bytes (some of them lies)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, data in members.items():
            zf.writestr(zipfile.ZipInfo(name, date_time=(2026, 1, 1, 0, 0, 0)), data)  # fixed: reproducible
    return buf.getvalue()


def _huge_npy_header(shape, dtype="<f8") -> bytes:
    """A valid .npy header that declares ``shape`` (gigabytes), followed by a few bytes only."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + b"\0" * 64


def corpus() -> dict:
    """{file name: (bytes, expected message fragment)}."""
    pts = _cloud()
    rng = np.random.default_rng(1)
    good_ply = _ply_ascii(pts)
    good_npz = _npz_with({"points.npy": _npy_bytes(pts)})
    flipped = bytearray(good_npz)
    flipped[len(flipped) // 2] ^= 0xFF
    xyz = "".join(f"{x} {y} {z}\n" for x, y, z in pts)
    return {
        # PLY
        "no_magic.ply": (b"plx\n" + good_ply[4:], "not a PLY file"),
        "no_end_header.ply": (good_ply.replace(b"end_header", b"end_headr"), "no 'end_header'"),
        "element_no_count.ply": (good_ply.replace(b"element vertex 200", b"element vertex"), "malformed PLY header line"),
        "element_bad_count.ply": (good_ply.replace(b"element vertex 200", b"element vertex 2e2"), "malformed PLY header line"),
        "property_no_name.ply": (good_ply.replace(b"property float z", b"property float"), "malformed PLY header line"),
        "unknown_type.ply": (good_ply.replace(b"property float z", b"property quad z"), "unknown PLY property type"),
        "unknown_format.ply": (good_ply.replace(b"format ascii 1.0", b"format utf8 1.0"), "unknown PLY format"),
        "no_z.ply": (good_ply.replace(b"property float z\n", b""), "lack x, y or z"),
        "huge_count_ascii.ply": (_ply_ascii(pts, count="100000000000000"), "promises 100000000000000 vertex rows"),
        "huge_count_binary.ply": (b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000000000\n"
                                  b"property float x\nproperty float y\nproperty float z\nend_header\n"
                                  + pts.astype("<f4").tobytes(), "promises 100000000000000 vertex rows"),
        "truncated_binary.ply": (b"ply\nformat binary_little_endian 1.0\nelement vertex 200\n"
                                 b"property float x\nproperty float y\nproperty float z\nend_header\n"
                                 + pts.astype("<f4").tobytes()[:1000], "promises 200 vertex rows"),
        "text_rows.ply": (_ply_ascii(pts).replace(b"0.", b"x.", 5), "truncated or malformed"),
        # npz / npy
        "random_bytes.npz": (rng.bytes(400), "not an .npz file"),
        "truncated.npz": (good_npz[: len(good_npz) // 2], "not an .npz file"),
        "bit_flipped.npz": (bytes(flipped), "cannot read points"),
        "no_points.npz": (_npz_with({"xyz.npy": _npy_bytes(pts)}), "no 'points' array"),
        "huge_declared.npz": (_npz_with({"points.npy": _huge_npy_header((1_000_000_000, 3))}), "the file is corrupt"),
        "pickled.npz": (_npz_with({"points.npy": _huge_npy_header((3,), "|O")}), "pickled data"),
        "complex.npz": (_npz_with({"points.npy": _npy_bytes(pts.astype(np.complex128))}), "complex numbers"),
        "strings.npz": (_npz_with({"points.npy": _npy_bytes(pts.astype(str))}), "not numbers"),
        "random_bytes.npy": (rng.bytes(300), "not a valid .npy array header"),
        "truncated.npy": (_npy_bytes(pts)[:-100], "truncated or corrupt"),
        "huge_declared.npy": (_huge_npy_header((1_000_000_000, 3)), "declares 24 GB"),
        "complex.npy": (_npy_bytes(pts.astype(np.complex64)), "complex numbers"),
        "two_columns.npy": (_npy_bytes(pts[:, :2]), "3 columns"),
        "bools.npy": (_npy_bytes(pts > 0), "not numbers"),
        # text
        "words.xyz": (("x y z\n" + xyz).encode(), "line 1 is not numeric"),
        "four_columns.xyz": ("".join(f"{x} {y} {z} 1\n" for x, y, z in pts).encode(), "4 columns"),
        "latin1.xyz": ("# caf\xe9\n".encode("latin-1") + xyz.encode(), "not UTF-8"),
        "nan.xyz": ((xyz + "nan 0 0\n").encode(), "contain NaN or inf"),
        "empty.xyz": (b"", "0 points"),
        "one_point.xyz": (b"1 2 3\n" * 100, "the same point"),
        "subnormal.xyz": ("".join(f"{x * 1e-310} {y * 1e-310} {z * 1e-310}\n" for x, y, z in pts).encode(),
                          "below what the grid"),
        "huge.xyz": ("".join(f"{x * 1e308} {y * 1e308} {z * 1e308}\n" for x, y, z in pts).encode(),
                     "beyond what the grid"),
        "overflow.xyz": ((xyz + "1e309 0 0\n").encode(), "contain NaN or inf"),
        "bad_face.obj": (("".join(f"v {x} {y} {z}\n" for x, y, z in pts) + "f 1 2 999\n").encode(),
                         "refers to a vertex that does not exist"),
        "unknown.foo": (xyz.encode(), "unknown point-cloud format"),
    }


#: Files that are odd but valid: extraction must succeed (exit 0).
def valid_oddities() -> dict:
    pts = _cloud()
    xyz = "".join(f"{x} {y} {z}\n" for x, y, z in pts)
    return {
        "bom.xyz": b"\xef\xbb\xbf" + xyz.encode(),
        "bom.ply": b"\xef\xbb\xbf" + _ply_ascii(pts),
        "crlf.xyz": xyz.replace("\n", "\r\n").encode(),
    }


def write(folder: Path) -> dict:
    """Write the corpus and ``expected.json`` into ``folder``; returns {name: fragment}."""
    folder.mkdir(parents=True, exist_ok=True)
    expected = {}
    for name, (data, fragment) in sorted(corpus().items()):
        (folder / name).write_bytes(data)
        expected[name] = fragment
    for name, data in sorted(valid_oddities().items()):
        (folder / name).write_bytes(data)
    (folder / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")
    return expected


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "files"
    print(f"wrote {len(write(out))} bad files and {len(valid_oddities())} odd valid ones into {out}")
