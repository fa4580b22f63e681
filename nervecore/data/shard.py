"""Packed shards: many shapes in one compressed .npz, for a machine that can take little data along.

``nervecore dataset pack SRC --out SHARD.npz`` (or :func:`pack` + :func:`write_shard`) keeps, per
shape, ``points`` surface samples drawn without replacement (seeded per shape; a shape with fewer
keeps all of them), its ground-truth curves, kinds, name, frame and meta. :class:`Shard` reads it
back as :class:`~nervecore.data.shape.Shape` objects, and :class:`~nervecore.data.Dataset` (so
``nervecore train --data``, ``nervecore eval`` and ``dataset info``) takes a shard file wherever
it takes a folder.

Points are stored as float16, everything else as in a sample file (curves float32). That is
precise enough because points live in the grid frame: a build normalises every shape so its
largest |coordinate| is 0.95, and a shard refuses points outside [-1, 1]^3. There float16
values are at most 2^-11 ~ 4.9e-4 apart (between 0.5 and 1; closer nearer the origin), about
1/128 of a cube edge (2/32 = 0.0625) at 32^3, so a point moves by at most ~2.4e-4: 1/256 of an
edge at 32^3, 1/128 at 64^3, far below the noise the paper's stress tests add (l/4, l/2), and
far less than drawing another subset of as many points changes. The ground truth does not
move at all: curves stay float32, so the grid encoded from a shard's curves is the one encoded
from the sample files (tests/test_data_pack.py checks this, that the network inputs of the
rounded points differ negligibly, and that the training targets, encoded in the normalisation
of the points, come out the same). Normals are not kept (training does not read them).

Keys of a shard: ``shard`` (JSON: format, version, pack parameters), ``points`` (P, 3) f2 with
``point_offsets`` (M+1,) i8, ``curve_points`` (Q, 3) f4 with ``curve_offsets`` (C+1,) i8,
``shape_curves`` (M+1,) i8 (shape m has curves ``shape_curves[m]:shape_curves[m+1]``),
``curve_type`` (C,) i1 (the sample files' codes), ``names`` (M,), ``center`` (M, 3) f8,
``scale`` (M,) f8, ``rotation`` (M, 3, 3) f8 with ``has_rotation`` (M,) (only when a shape has
one), and ``meta`` (JSON: one object per shape, e.g. its generator ``family``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from ..atomic import atomic_write
from ..grid import Normalization
from .shape import Shape, kind_code, kind_from_code

__all__ = ["SHARD_FORMAT", "SHARD_VERSION", "Shard", "is_shard", "pack", "select", "write_shard"]

SHARD_FORMAT = "nervecore-shard"
SHARD_VERSION = 1
#: Points of a shard must lie inside the grid frame, where float16 is precise enough (see above).
MAX_ABS = 1.0


def select(total: int, count: Optional[int], seed: int = 0) -> np.ndarray:
    """Indices of ``count`` of ``total`` shapes drawn without replacement (seeded), in their
    original order; every index when ``count`` is None or not smaller than ``total``."""
    if count is None or count >= total:
        return np.arange(total)
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    rng = np.random.default_rng([int(seed), 0x5EED])
    return np.sort(rng.choice(total, size=int(count), replace=False))


def _draw(n: int, n_points: int, seed: int, index: int) -> Optional[np.ndarray]:
    """The kept rows of a shape of ``n`` points (None = all), seeded by (seed, source index)."""
    if n <= n_points:
        return None
    return np.sort(np.random.default_rng([int(seed), int(index)]).choice(n, size=n_points, replace=False))


def pack(source, n_points: int = 8192, count: Optional[int] = None, seed: int = 0,
         progress: Optional[Callable[[int, int], None]] = None) -> Dict[str, np.ndarray]:
    """The arrays of a shard of ``count`` shapes of ``source`` (a folder, a shard, a list of sample
    files or a :class:`~nervecore.data.Dataset`), ``n_points`` points each. ``progress(done, total)``
    after every shape. A shape whose points leave [-1, 1]^3 is a ``ValueError`` naming it."""
    from .dataset import Dataset

    if int(n_points) < 1:
        raise ValueError(f"points must be at least 1, got {n_points}")
    ds = source if isinstance(source, Dataset) else Dataset(source, resolution=None)
    if len(ds) == 0:
        raise ValueError(f"{source}: no shapes (*.npz) to pack")
    chosen = select(len(ds), count, seed)
    points: List[np.ndarray] = []
    curves: List[np.ndarray] = []
    n_curves, kinds, names, centers, scales, rotations, metas = [], [], [], [], [], [], []
    for done, i in enumerate(chosen, 1):
        shape = ds.shape(int(i))
        where = ds.where(int(i))
        top = float(np.abs(shape.points).max())
        if top > MAX_ABS:
            raise ValueError(f"{where}: points reach |coordinate| {top:.4g}, outside the grid [-1, 1]^3 where "
                             "float16 is precise enough; pack normalised shapes (as 'dataset build' writes)")
        rows = _draw(len(shape.points), int(n_points), seed, int(i))
        pts = shape.points if rows is None else shape.points[rows]
        points.append(pts.astype(np.float16))
        curves.extend(np.asarray(c, dtype=np.float32) for c in shape.curves)
        n_curves.append(len(shape.curves))
        kinds.extend(kind_code(k) for k in shape.kinds)
        names.append(shape.name or Path(str(where)).stem)
        centers.append(shape.transform.center)
        scales.append(shape.transform.scale)
        rotations.append(shape.rotation)
        metas.append(shape.meta)
        if progress is not None:
            progress(done, len(chosen))
    lengths = [len(c) for c in curves]
    arrays = {
        "shard": np.array(json.dumps({"format": SHARD_FORMAT, "version": SHARD_VERSION, "points": int(n_points),
                                      "seed": int(seed), "count": len(chosen), "of": len(ds)}, sort_keys=True)),
        "points": np.concatenate(points).astype(np.float16),
        "point_offsets": np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int64),
        "curve_points": np.concatenate(curves).astype(np.float32) if curves else np.zeros((0, 3), np.float32),
        "curve_offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        "shape_curves": np.concatenate([[0], np.cumsum(n_curves)]).astype(np.int64),
        "curve_type": np.array(kinds, dtype=np.int8),
        "names": np.array(names, dtype=str),
        "center": np.array(centers, dtype=np.float64).reshape(-1, 3),
        "scale": np.array(scales, dtype=np.float64),
        "meta": np.array(json.dumps(metas, sort_keys=True, default=_json_default)),
    }
    if any(r is not None for r in rotations):
        arrays["rotation"] = np.stack([np.eye(3) if r is None else r for r in rotations]).astype(np.float64)
        arrays["has_rotation"] = np.array([r is not None for r in rotations])
    return arrays


def _json_default(obj):
    from .readers import _json_default as default

    return default(obj)


def write_shard(path, arrays: Dict[str, np.ndarray], max_mb: Optional[float] = None, force: bool = False) -> int:
    """Write a shard's arrays as one compressed .npz at ``path``, whole or not at all; returns its
    size in bytes. Over ``max_mb`` megabytes (10^6 bytes) nothing is written and a ``ValueError``
    says so; an existing ``path`` is replaced only with ``force`` (checked when the file is put in
    place, so a concurrent writer cannot slip in between)."""
    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to replace it")
    # nervecore.atomic: a named temporary sibling (removed on failure, on SIGTERM, and by the next
    # write here once a killed run's process is gone), published without replacing unless force
    with atomic_write(path, "wb", force=force) as fh:
        np.savez_compressed(fh, **arrays)
        fh.flush()
        size = fh.tell()
        if max_mb is not None and size > max_mb * 1e6:
            raise ShardTooBig(size, max_mb)
    return size


class ShardTooBig(ValueError):
    """A shard over its size limit (``size`` bytes, ``max_mb`` megabytes)."""

    def __init__(self, size: int, max_mb: float) -> None:
        super().__init__(f"the shard would be {size / 1e6:.1f} MB, over --max-mb {max_mb:g}")
        self.size, self.max_mb = size, max_mb


def is_shard(path) -> bool:
    """Whether ``path`` is a file written by :func:`write_shard` (reads only the zip directory)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as data:
            return "shard" in data.files and "point_offsets" in data.files
    except Exception:
        return False


class Shard:
    """A shard read into memory: ``len(shard)`` shapes, ``shard.shape(i)`` the i-th as a
    :class:`Shape` (points float32, exactly the stored float16 values; curves float64)."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        try:
            with np.load(self.path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            raise ValueError(f"{self.path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
        try:
            self.header = json.loads(str(arrays["shard"]))
            if self.header.get("format") != SHARD_FORMAT:
                raise ValueError(f"not a {SHARD_FORMAT} file")
            if int(self.header.get("version", 0)) > SHARD_VERSION:
                raise ValueError(f"shard version {self.header['version']} is newer than this nervecore reads "
                                 f"({SHARD_VERSION})")
            self._points = arrays["points"]
            self._point_off = arrays["point_offsets"].astype(np.int64)
            self._curves = arrays["curve_points"]
            self._curve_off = arrays["curve_offsets"].astype(np.int64)
            self._shape_curves = arrays["shape_curves"].astype(np.int64)
            self._types = arrays["curve_type"]
            self.names = [str(n) for n in arrays["names"]]
            self._center, self._scale = arrays["center"], arrays["scale"]
            self._rotation = arrays.get("rotation")
            self._has_rotation = arrays.get("has_rotation")
            self.meta = json.loads(str(arrays["meta"]))
        except (KeyError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{self.path}: malformed shard ({type(exc).__name__}: {exc})") from exc
        except ValueError as exc:
            raise ValueError(f"{self.path}: {exc}") from exc
        m = len(self.names)
        ok = (len(self._point_off) == m + 1 and len(self._shape_curves) == m + 1 and len(self.meta) == m
              and self._point_off[-1] == len(self._points) and self._curve_off[-1] == len(self._curves)
              and self._shape_curves[-1] == len(self._types) == len(self._curve_off) - 1
              and len(self._center) == m and len(self._scale) == m)
        if not ok:
            raise ValueError(f"{self.path}: malformed shard (offsets do not match the arrays)")

    def __len__(self) -> int:
        return len(self.names)

    @property
    def point_counts(self) -> np.ndarray:
        """(M,) points of each shape."""
        return np.diff(self._point_off)

    @property
    def curve_counts(self) -> np.ndarray:
        """(M,) curves of each shape."""
        return np.diff(self._shape_curves)

    @property
    def kinds(self) -> List[str]:
        """The kind of every curve of every shape, in order."""
        return [kind_from_code(t) for t in self._types]

    def where(self, index: int) -> str:
        """How errors name shape ``index``: ``SHARD.npz[name]``."""
        return f"{self.path}[{self.names[index]}]"

    def shape(self, index: int) -> Shape:
        a, b = self._point_off[index], self._point_off[index + 1]
        c0, c1 = self._shape_curves[index], self._shape_curves[index + 1]
        curves = [self._curves[self._curve_off[c]:self._curve_off[c + 1]] for c in range(c0, c1)]
        rotation = None
        if self._rotation is not None and bool(self._has_rotation[index]):
            rotation = self._rotation[index]
        try:
            return Shape(points=self._points[a:b].astype(np.float32), curves=curves,
                         kinds=[kind_from_code(t) for t in self._types[c0:c1]],
                         transform=Normalization(center=self._center[index], scale=float(self._scale[index])),
                         rotation=rotation, name=self.names[index], meta=dict(self.meta[index]))
        except ValueError as exc:
            raise ValueError(f"{self.where(index)}: {exc}") from exc

    def shapes(self, indices: Optional[Sequence[int]] = None) -> List[Shape]:
        return [self.shape(i) for i in (range(len(self)) if indices is None else indices)]
