"""The NerVE grid: per-cube edge occupancy, face orientations and edge points (paper Sec. 3.1.1).

The grid spans [-1, 1]^3 with ``r`` cubes per axis of edge ``l = 2 / r``; cube ``(i, j, k)``
holds the points with ``floor((p + 1) / l) == (i, j, k)`` (the upper boundary ``p = 1`` is
clamped into the last cube). ``orientation[i, j, k, a]`` says the curve crosses the face
between cube ``(i, j, k)`` and its lower neighbour along axis ``a``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..atomic import atomic_write
from .normalization import Normalization

__all__ = ["NerveGrid", "cube_size", "cube_index", "cube_centers", "lower_neighbour_occupied"]

_FORMAT = "nervecore.grid"
_VERSION = 1


def cube_size(resolution: int) -> float:
    """Cube edge length ``l = 2 / r`` of a grid spanning [-1, 1]^3."""
    return 2.0 / resolution


def cube_index(points: np.ndarray, resolution: int) -> np.ndarray:
    """Integer cube index (..., 3) of grid-frame points, ``floor((p + 1) / l)`` clamped to the grid."""
    g = (np.asarray(points, dtype=np.float64) + 1.0) * (resolution / 2.0)
    return np.clip(np.floor(g), 0, resolution - 1).astype(np.int64)


def cube_centers(indices: np.ndarray, resolution: int) -> np.ndarray:
    """Grid-frame centres (..., 3) of the cubes with integer ``indices`` (..., 3)."""
    return (np.asarray(indices, dtype=np.float64) + 0.5) * cube_size(resolution) - 1.0


def lower_neighbour_occupied(occupancy: np.ndarray) -> np.ndarray:
    """(r, r, r, 3) bool: along each axis, is the cube's lower neighbour occupied (False on the
    grid's lower boundary)? A face flag is valid only where this and the cube itself are."""
    occ = np.asarray(occupancy, dtype=bool)
    out = np.zeros(occ.shape + (3,), dtype=bool)
    out[1:, :, :, 0] = occ[:-1, :, :]
    out[:, 1:, :, 1] = occ[:, :-1, :]
    out[:, :, 1:, 2] = occ[:, :, :-1]
    return out


def _check_array(name: str, value, shape: tuple, kind: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"NerveGrid.{name} must have shape {shape}, got {arr.shape}")
    if kind == "bool" and arr.dtype != np.bool_:
        raise ValueError(f"NerveGrid.{name} must be a bool array, got dtype {arr.dtype}")
    if kind == "float" and not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"NerveGrid.{name} must be a float array, got dtype {arr.dtype}")
    return arr


@dataclass
class NerveGrid:
    """Dense NerVE attributes of an ``r^3`` grid (see the module docstring for conventions).

    ``points`` are grid-frame edge points; cubes without an edge conventionally hold zeros
    (their value is never read). ``occupancy_prob`` / ``orientation_prob`` are filled by networks. ``transform``
    maps the user's input frame to the grid frame (identity for ground truth built in it).
    """

    resolution: int
    occupancy: np.ndarray
    orientation: np.ndarray
    points: np.ndarray
    occupancy_prob: Optional[np.ndarray] = None
    orientation_prob: Optional[np.ndarray] = None
    transform: Normalization = field(default_factory=Normalization)

    def __post_init__(self) -> None:
        r = self.resolution
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
            raise ValueError(f"NerveGrid.resolution must be a positive int, got {r!r}")
        self.resolution = r = int(r)
        self.occupancy = _check_array("occupancy", self.occupancy, (r, r, r), "bool")
        self.orientation = _check_array("orientation", self.orientation, (r, r, r, 3), "bool")
        self.points = _check_array("points", self.points, (r, r, r, 3), "float")
        if self.occupancy_prob is not None:
            self.occupancy_prob = _check_array("occupancy_prob", self.occupancy_prob, (r, r, r), "float")
        if self.orientation_prob is not None:
            self.orientation_prob = _check_array(
                "orientation_prob", self.orientation_prob, (r, r, r, 3), "float"
            )
        if not isinstance(self.transform, Normalization):
            raise ValueError(f"NerveGrid.transform must be a Normalization, got {type(self.transform).__name__}")

    def __repr__(self) -> str:
        probs = "yes" if self.occupancy_prob is not None else "no"
        t = self.transform
        frame = "identity" if t.is_identity else f"scale={t.scale:.4g}, center={np.round(t.center, 4).tolist()}"
        return (f"NerveGrid(resolution={self.resolution}, occupied={int(np.count_nonzero(self.occupancy))}, "
                f"probabilities={probs}, transform={frame})")

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, resolution: int) -> "NerveGrid":
        """A grid with no edges (all points zero)."""
        r = int(resolution)
        return cls(
            resolution=r,
            occupancy=np.zeros((r, r, r), dtype=bool),
            orientation=np.zeros((r, r, r, 3), dtype=bool),
            points=np.zeros((r, r, r, 3)),
        )

    # ------------------------------------------------------------------ coordinates
    @property
    def cube_size(self) -> float:
        """Cube edge ``l = 2 / r``."""
        return cube_size(self.resolution)

    def cube_centers(self) -> np.ndarray:
        """Grid-frame centres of every cube, (r, r, r, 3)."""
        r = self.resolution
        return cube_centers(np.indices((r, r, r)).transpose(1, 2, 3, 0), r)

    def local_to_grid(self, local: np.ndarray, indices: Optional[np.ndarray] = None) -> np.ndarray:
        """Cube-local [-1, 1]^3 coordinates -> grid frame (the network predicts local ones).

        ``local`` is (r, r, r, 3) when ``indices`` is None, else (N, 3) for cubes ``indices`` (N, 3).
        """
        local = np.asarray(local, dtype=np.float64)
        if indices is None:
            centres = self.cube_centers()
        else:
            centres = cube_centers(indices, self.resolution)
        return centres + local * (self.cube_size / 2.0)

    def grid_to_local(self, points: np.ndarray, indices: Optional[np.ndarray] = None) -> np.ndarray:
        """Grid-frame points -> cube-local [-1, 1]^3 coordinates of their cubes (inverse of :meth:`local_to_grid`)."""
        points = np.asarray(points, dtype=np.float64)
        centres = self.cube_centers() if indices is None else cube_centers(indices, self.resolution)
        return (points - centres) / (self.cube_size / 2.0)

    # ------------------------------------------------------------------ sparse views
    def occupied_indices(self) -> np.ndarray:
        """Indices (N, 3) of occupied cubes, in C order."""
        return np.argwhere(self.occupancy)

    def occupied_points(self) -> np.ndarray:
        """Edge points (N, 3) of the occupied cubes, in the order of :meth:`occupied_indices`."""
        return self.points[self.occupancy]

    def occupied_orientation(self) -> np.ndarray:
        """Face flags (N, 3) of the occupied cubes, in the order of :meth:`occupied_indices`."""
        return self.orientation[self.occupancy]

    @property
    def num_occupied(self) -> int:
        return int(np.count_nonzero(self.occupancy))

    # ------------------------------------------------------------------ geometry checks
    def validate(self, atol: float = 1e-9) -> "NerveGrid":
        """Check the geometry: face flags only between occupied cubes, points inside their cubes.

        Returns ``self`` so it chains; raises ``ValueError`` describing the first problem found.
        ``atol`` is in units of the cube edge.
        """
        occ = self.occupancy
        lower = lower_neighbour_occupied(occ)
        for axis in range(3):
            flags = self.orientation[..., axis]
            if np.take(flags, 0, axis=axis).any():
                raise ValueError(f"orientation flag on axis {axis} at the grid boundary (no lower neighbour)")
            bad = flags & ~(occ & lower[..., axis])
            if bad.any():
                where = tuple(int(v) for v in np.argwhere(bad)[0])
                raise ValueError(f"orientation flag on axis {axis} at cube {where} joins an unoccupied cube")
        if not np.all(np.isfinite(self.points[occ])):
            raise ValueError("occupied cubes have NaN/inf points")
        local = self.grid_to_local(self.occupied_points(), self.occupied_indices())
        outside = np.abs(local).max(axis=1) > 1.0 + 2.0 * atol
        if outside.any():
            where = tuple(int(v) for v in self.occupied_indices()[np.argmax(outside)])
            raise ValueError(f"the point of cube {where} lies outside its cube")
        return self

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write a compressed sparse .npz (occupied cubes and set flags only, unless dense data is needed).

        Written to a temporary file first and then renamed, so an existing file is never half-written.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        r = self.resolution
        occ_idx = self.occupied_indices().astype(np.int32)
        flag_idx = np.argwhere(self.orientation).astype(np.int32)
        data = {
            "format": np.array(_FORMAT),
            "version": np.array(_VERSION),
            "resolution": np.array(r),
            "occupied": occ_idx,
            "occupied_points": self.occupied_points().astype(np.float64),
            "flags": flag_idx,
            "transform_center": self.transform.center,
            "transform_scale": np.array(self.transform.scale),
        }
        if np.any(self.points[~self.occupancy]):
            data["points_dense"] = self.points
        if self.occupancy_prob is not None:
            data["occupancy_prob"] = self.occupancy_prob
        if self.orientation_prob is not None:
            data["orientation_prob"] = self.orientation_prob
        with atomic_write(path, "wb") as fh:
            np.savez_compressed(fh, **data)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "NerveGrid":
        """Read a grid written by :meth:`save`; sizes are checked from the file's headers before
        anything is decompressed, and a ``ValueError`` naming the file is raised for anything
        :meth:`validate` (or the constructor) would reject: indices off the grid, NaN points,
        wrong-shaped probabilities, a truncated or corrupt file."""
        from ..safe_npz import inspect_npz, load_npz

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no grid file at {path}")
        try:
            heads = inspect_npz(path, max_bytes=_MAX_BYTES)
            if "format" not in heads or heads["format"][1].kind != "U" or heads["format"][0] != ():
                raise ValueError(f"{path} is not a nervecore grid file")
            d = load_npz(path, max_bytes=_MAX_BYTES)
            if str(d["format"]) != _FORMAT:
                raise ValueError(f"{path} is not a nervecore grid file")
            r = d["resolution"]
            if r.shape != () or r.dtype.kind not in "iu" or not 1 <= int(r) <= _MAX_RESOLUTION:
                raise ValueError(f"resolution must be an int in 1..{_MAX_RESOLUTION}, got {r!r}")
            r = int(r)
            occ_idx = _indices(d["occupied"], (r, r, r), "occupied")
            flag_idx = _indices(d["flags"], (r, r, r, 3), "flags")
            occupancy = np.zeros((r, r, r), dtype=bool)
            occupancy[tuple(occ_idx.T)] = True
            if "points_dense" in d:
                points = d["points_dense"]
            else:
                points = np.zeros((r, r, r, 3))
                pts = d["occupied_points"]
                if pts.shape != (len(occ_idx), 3) or pts.dtype.kind != "f":
                    raise ValueError(f"occupied_points must be ({len(occ_idx)}, 3) floats, got {pts.dtype} {pts.shape}")
                points[tuple(occ_idx.T)] = pts
            orientation = np.zeros((r, r, r, 3), dtype=bool)
            orientation[tuple(flag_idx.T)] = True
            center, scale = d["transform_center"], d["transform_scale"]
            if center.shape != (3,) or scale.shape != () or center.dtype.kind != "f" or scale.dtype.kind not in "fiu":
                raise ValueError("transform_center must be 3 floats and transform_scale one number")
            grid = cls(r, occupancy, orientation, points, d.get("occupancy_prob"), d.get("orientation_prob"),
                       Normalization(center, float(scale)))
            grid.validate()
        except KeyError as exc:
            raise ValueError(f"cannot read grid file {path}: no {exc} array") from None
        except (ValueError, TypeError, IndexError, MemoryError) as exc:
            if isinstance(exc, ValueError) and "nervecore grid" in str(exc):
                raise
            msg = str(exc).removeprefix(f"{path}: ")
            raise ValueError(f"cannot read grid file {path}: {msg}") from None
        return grid


_MAX_RESOLUTION = 256  # the largest model resolution; the dense arrays of 256^3 take 0.5 GB
_MAX_BYTES = 4 << 30


def _indices(a: np.ndarray, shape: tuple, name: str) -> np.ndarray:
    """(N, len(shape)) int64 indices, each inside ``shape``, or a ValueError naming ``name``."""
    if a.dtype.kind not in "iu" or a.ndim != 2 or a.shape[1] != len(shape):
        raise ValueError(f"{name} must be (N, {len(shape)}) integer indices, got {a.dtype} {a.shape}")
    a = a.astype(np.int64)
    if len(a) and ((a < 0).any() or (a >= np.asarray(shape)).any()):
        raise ValueError(f"{name} holds indices outside the {'x'.join(map(str, shape))} grid")
    return a
