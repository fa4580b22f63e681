"""Reading .npy / .npz files someone else made, with every size checked before any byte is
decompressed (imports nothing else from nervecore).

:func:`inspect_npz` reads only the zip directory and each member's .npy header: the declared
shapes and dtypes, checked against the member's declared size and a byte budget, so a file that
declares an 8 GB array fails in microseconds instead of exhausting memory. :func:`load_npz` and
:func:`load_npy` then load the arrays, turning every decoding failure (truncation, bit flips, a
bad CRC, random bytes, pickled objects) into a one-line ``ValueError`` naming the file.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path
from typing import Dict, Iterable, Optional, Tuple

import numpy as np

__all__ = ["inspect_npz", "load_npz", "load_npy", "npy_header", "MAX_BYTES"]

#: Default budget: the arrays of one file may declare at most this many bytes in total.
MAX_BYTES = 4 << 30
_DECODE_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError, IndexError,
                  NotImplementedError, UnicodeDecodeError, OverflowError)

Header = Tuple[Tuple[int, ...], np.dtype]


def npy_header(fh) -> Header:
    """``(shape, dtype)`` of the .npy stream ``fh`` (positioned at its start), from its header
    alone; ``ValueError`` for a malformed header, an object dtype or a negative dimension."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh, max_header_size=100_000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh, max_header_size=100_000)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, EOFError, SyntaxError, TypeError, OverflowError) as exc:
        raise ValueError(f"not a valid .npy array header ({exc})") from None
    if dtype.hasobject:
        raise ValueError("holds Python objects (pickled data), which are never loaded")
    if any(int(s) < 0 for s in shape):
        raise ValueError(f"declares a negative dimension {shape}")
    return tuple(int(s) for s in shape), dtype


def _size(n: int) -> str:
    """Bytes for people: 192 KB, 24 GB."""
    for unit, step in (("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if n >= step:
            return f"{n / step:.3g} {unit}"
    return f"{n} bytes"


def _nbytes(shape, dtype: np.dtype) -> int:
    n = dtype.itemsize
    for s in shape:
        n *= int(s)
    return n


def inspect_npz(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> Dict[str, Header]:
    """``{name: (shape, dtype)}`` of every array in the .npz ``path``, read from headers only.

    Raises ``ValueError`` naming the file when it is not a zip archive, a member is not a .npy
    array, a header disagrees with the member's declared size, or the arrays declare more than
    ``max_bytes`` bytes in total.
    """
    path = Path(path)
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not an .npz file (no zip archive directory found)")
    out: Dict[str, Header] = {}
    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if info.file_size > max_bytes:
                    raise ValueError(f"array {name!r} declares {_size(info.file_size)}, over the "
                                     f"{_size(max_bytes)} this file may hold")
                with zf.open(info) as fh:
                    try:
                        shape, dtype = npy_header(fh)
                    except ValueError as exc:
                        raise ValueError(f"member {info.filename!r} {exc}") from None
                    size = _nbytes(shape, dtype)
                    if size + fh.tell() != info.file_size:
                        raise ValueError(f"array {name!r} declares shape {shape} ({size} bytes) but its zip "
                                         f"entry holds {info.file_size - fh.tell()}: the file is corrupt")
                total += size
                if total > max_bytes:
                    raise ValueError(f"the arrays declare {_size(total)}, over the "
                                     f"{_size(max_bytes)} this file may hold")
                out[name] = (shape, dtype)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except _DECODE_ERRORS as exc:
        raise ValueError(f"{path}: corrupt or truncated .npz ({type(exc).__name__}: {exc})") from None
    return out


def load_npz(path: str | os.PathLike, keys: Optional[Iterable[str]] = None,
             max_bytes: int = MAX_BYTES) -> Dict[str, np.ndarray]:
    """The arrays ``keys`` (default: all) of the .npz ``path``, after :func:`inspect_npz`.

    Every decoding failure (bad CRC, truncated stream, flipped bits) is a ``ValueError`` naming
    the file. A missing key raises ``KeyError``.
    """
    path = Path(path)
    headers = inspect_npz(path, max_bytes)
    names = list(headers) if keys is None else list(keys)
    missing = [k for k in names if k not in headers]
    if missing:
        raise KeyError(missing[0])
    try:
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in names}
    except _DECODE_ERRORS as exc:
        raise ValueError(f"{path}: corrupt or truncated .npz ({type(exc).__name__}: {exc})") from None


def load_npy(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> np.ndarray:
    """The array of the .npy ``path``; its header is checked against the file's size and
    ``max_bytes`` first. ``ValueError`` naming the file for anything malformed."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            try:
                shape, dtype = npy_header(fh)
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
            size = _nbytes(shape, dtype)
            if size > max_bytes:
                raise ValueError(f"{path}: declares {_size(size)}, over the {_size(max_bytes)} limit")
            if fh.tell() + size != os.path.getsize(path):
                raise ValueError(f"{path}: declares shape {shape} ({size} bytes of data) but holds "
                                 f"{os.path.getsize(path) - fh.tell()}: truncated or corrupt")
        return np.load(path, allow_pickle=False)
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: corrupt .npy ({exc})") from None
    except _DECODE_ERRORS as exc:
        raise ValueError(f"{path}: corrupt .npy ({type(exc).__name__}: {exc})") from None
